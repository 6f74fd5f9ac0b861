"""What the markers cost: the lockstep graph with and without the visualizer, recorded.

Each round runs the experiment's graph (recorder, sim_driver in lockstep, tension_controller,
learner idle) twice in fresh ROS domains, once without and once with the ``visualizer`` (and
``/quad/markers`` recorded), for the same wall time, and reports for each: the robot time
reached per wall second (the graph's speed), the bag's bytes per robot minute, and the share
of ``/quad/markers`` in the bag's uncompressed bytes, and the CPU seconds per robot second of
the graph's processes (the recorder and the visualizer apart; less sensitive to a loaded machine
than the speed). Rounds alternate the order, so a machine
whose load changes during the bench weighs on both alike.

    python bench/bench_markers.py [--rounds 2] [--wall-s 40]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from g2p_common.timeutil import stamp_to_ns
from g2p_learner.bag_reader import Bag

REPO = Path(__file__).resolve().parents[1]
CFG = REPO / "config"
TOPICS = "/quad/joint_states,/quad/tendon_state,/quad/activation,/quad/motor_command,/trajectory/cycle," \
         "/g2p/desired,/g2p/trial_result,/clock,/parameter_events"


def _start(args: list[str], log: Path, env: dict) -> subprocess.Popen:
    with open(log, "wb") as fh:
        return subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def _cpu_s(proc: subprocess.Popen) -> float:
    """User plus system CPU seconds a running process has used so far."""
    fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_once(markers: bool, wall_s: float, domain: int, out: Path) -> dict[str, float]:
    """One timed run; returns speed, bytes per robot minute, the markers' share and CPU per robot second."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.pop("ROS_LOCALHOST_ONLY", None)
    py, sim = sys.executable, ["-p", "use_sim_time:=true"]
    topics = TOPICS + (",/quad/markers" if markers else "")
    bag = out / "bag"
    rec = _start([py, "-m", "g2p_learner.recorder_node", "--ros-args", "--params-file", str(CFG / "recorder.yaml"),
                  *sim, "-p", f"output:={bag}", "-p", f"topics:=[{topics.replace(',', ', ')}]"], out / "rec.log", env)
    graph = [
        _start([py, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                str(CFG / "sim_driver.yaml"), "-p", "clock_mode:=lockstep"], out / "sim.log", env),
        _start([py, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
                str(CFG / "tension_controller.yaml"), *sim], out / "tension.log", env),
        _start([py, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file", str(CFG / "learner.yaml"),
                *sim, "-p", f"checkpoint_dir:={out / 'ck'}"], out / "learner.log", env),
    ]
    if markers:
        graph.append(_start([py, "-m", "g2p_learner.visualizer_node", "--ros-args", "--params-file",
                             str(CFG / "visualizer.yaml"), *sim], out / "vis.log", env))
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("bench_clock", context=ctx)
    seen: list[tuple[float, int]] = []
    node.create_subscription(Clock, "/clock", lambda m: seen.append((time.monotonic(), stamp_to_ns(m.clock))), 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()

    def spin_until_stopped() -> None:
        while not stop.is_set():
            ex.spin_once(0.05)

    spin = threading.Thread(target=spin_until_stopped)
    spin.start()
    # Time from the moment the graph answers (robot time past 1 s) for wall_s seconds.
    deadline = time.monotonic() + 180
    while not (seen and seen[-1][1] > 1e9) and time.monotonic() < deadline:
        time.sleep(0.1)
    if not seen:
        raise RuntimeError(f"no /clock within 180 s (logs in {out})")
    w0, r0 = seen[-1]
    procs = [rec, *graph]
    cpu0 = [_cpu_s(p) for p in procs]
    time.sleep(wall_s)
    w1, r1 = seen[-1]
    cpu = [_cpu_s(p) - c for p, c in zip(procs, cpu0, strict=True)]
    robot_s = (r1 - r0) / 1e9
    stop.set()
    spin.join()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    for p in reversed(graph):
        _stop(p)
    _stop(rec)
    b = Bag(bag)
    sizes: dict[str, int] = defaultdict(int)
    first = last = None
    for m in b.messages():
        sizes[m.topic] += len(m.data)
        first = m.log_time_ns if first is None else min(first, m.log_time_ns)
        last = m.log_time_ns if last is None else max(last, m.log_time_ns)
    robot_min = (last - first) / 60e9
    disk = sum(f.stat().st_size for f in bag.glob("*.mcap"))
    return {"speed": robot_s / (w1 - w0), "mb_per_robot_min": disk / 1e6 / robot_min,
            "marker_share": sizes.get("/quad/markers", 0) / sum(sizes.values()), "robot_s": robot_min * 60,
            "cpu_per_robot_s": sum(cpu) / robot_s, "recorder_cpu_per_robot_s": cpu[0] / robot_s,
            "visualizer_cpu_per_robot_s": cpu[-1] / robot_s if markers else 0.0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--wall-s", type=float, default=40.0, help="wall seconds timed per run")
    parser.add_argument("--domain", type=int, default=77, help="first ROS_DOMAIN_ID used (one per run)")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_markers_") as tmp:
        k = 0
        for r in range(args.rounds):
            for markers in ((False, True) if r % 2 == 0 else (True, False)):
                out = Path(tmp) / f"run{k}"
                out.mkdir()
                res = run_once(markers, args.wall_s, args.domain + k, out)
                k += 1
                rows.append((markers, res))
                print(f"round {r + 1} markers={'on ' if markers else 'off'}: {res['speed']:.2f}x real time, "
                      f"{res['mb_per_robot_min']:.2f} MB per robot minute, markers {100 * res['marker_share']:.0f}% "
                      f"of the uncompressed bytes ({res['robot_s']:.0f} s of robot time); CPU s per robot s: "
                      f"graph {res['cpu_per_robot_s']:.2f}, recorder {res['recorder_cpu_per_robot_s']:.3f}, "
                      f"visualizer {res['visualizer_cpu_per_robot_s']:.3f}", flush=True)
    for markers in (False, True):
        sel = [res for m, res in rows if m == markers]
        print(f"mean markers={'on ' if markers else 'off'}: {sum(r['speed'] for r in sel) / len(sel):.2f}x real time, "
              f"{sum(r['mb_per_robot_min'] for r in sel) / len(sel):.2f} MB per robot minute, "
              f"{sum(r['cpu_per_robot_s'] for r in sel) / len(sel):.2f} CPU s per robot s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
