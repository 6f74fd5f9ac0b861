"""The full G2P curriculum through the real node graph in lockstep, timed.

Starts sim_driver (lockstep), trajectory_generator, tension_controller and learner as
separate processes on a private ROS domain, calls /g2p/babble then /g2p/refine, and prints a
table: RMSE of each trial (trial 1 runs the maps trained on babbling alone), training time of
each retraining, and the run's wall time, robot time and their ratio, beside the speed of the
plant's physics alone timed just before and after the run (the machine's own speed drifts,
so that is the yardstick for the ratio). With ``--oracle`` it
also runs, in-process and for scale only, the same trial driven open loop by MuJoCo's inverse
dynamics (see g2p_learner.oracle), on the same plant settings.

    python bench/bench_learning.py                      # 5 min babbling, 15 trials of 20 s
    python bench/bench_learning.py --babble 60 --trials 5 --set feedback.enabled:=false
    python bench/bench_learning.py --plant mass_scale:=1.5 --task orbit --oracle
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--babble", type=float, default=300.0, help="babbling duration (s of robot time)")
    p.add_argument("--trials", type=int, default=15)
    p.add_argument("--trial-duration", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", action="append", default=[], metavar="NAME:=VALUE",
                   help="learner parameter, e.g. maps.hidden:=12 or preset:=paper")
    p.add_argument("--plant", action="append", default=[], metavar="NAME:=VALUE", help="sim_driver parameter")
    p.add_argument("--task", default="trot")
    p.add_argument("--task-set", action="append", default=[], metavar="NAME:=VALUE",
                   help="trajectory_generator parameter")
    p.add_argument("--oracle", action="store_true",
                   help="also run the inverse-dynamics oracle trial in-process (for scale)")
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")) or 91)
    p.add_argument("--json", default="", help="write the results here")
    p.add_argument("--keep", default="", help="folder for node logs and the checkpoint (default: a temp folder)")
    p.add_argument("--layout", choices=("nodes", "stack"), default="nodes",
                   help="nodes: the four executables as four processes; stack: the same four nodes in one "
                        "process (g2p_learner g2p_stack)")
    return p.parse_args()


def _start(args: list[str], log: Path, env: dict) -> subprocess.Popen:
    fh = open(log, "wb")
    proc = subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    fh.close()
    return proc


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
        except ProcessLookupError:
            pass


def _call(node, srv_type, name: str, request, timeout_s: float):
    """Call a service and wait for the answer (``request`` None: only wait for the service)."""
    client = node.create_client(srv_type, name)
    deadline = time.monotonic() + 60.0
    while not client.wait_for_service(timeout_sec=1.0):
        _check_alive(node)
        if time.monotonic() > deadline:
            raise SystemExit(f"service {name} did not appear; see the node logs")
    if request is None:
        node.destroy_client(client)
        return None
    future = client.call_async(request)
    deadline = time.monotonic() + timeout_s
    while not future.done():
        _check_alive(node)
        if time.monotonic() > deadline:
            raise SystemExit(f"{name} did not answer within {timeout_s:.0f} s")
        time.sleep(0.05)
    return future.result()


def _check_alive(node) -> None:
    """Stop waiting once Ctrl-C or SIGTERM has shut rclpy down (its handlers take both signals)."""
    if not node.context.ok():
        raise SystemExit("interrupted: stopping the graph")


def _sim_now(node) -> tuple[float, float]:
    """(sim time, wall time) of the next /clock message.

    The bench subscribes to /clock only for this moment, so that it does not wake up at every
    tick of the run it measures.
    """
    from rosgraph_msgs.msg import Clock

    got: list[tuple[float, float]] = []
    sub = node.create_subscription(
        Clock, "/clock", lambda m: got.append((m.clock.sec + m.clock.nanosec * 1e-9, time.monotonic())), 10)
    deadline = time.monotonic() + 30.0
    while not got:
        _check_alive(node)
        if time.monotonic() > deadline:
            raise SystemExit("no /clock within 30 s: is the driver ticking? see the node logs")
        time.sleep(0.002)
    node.destroy_subscription(sub)
    return got[0]


def _stack_params(args, cfg: Path, work: Path) -> list[str]:
    """--params-file arguments for g2p_stack: config/ files plus one file of this run's settings per node."""
    import yaml

    def sets(pairs: list[str]) -> dict:
        return {k: _value(v) for k, _, v in (s.partition(":=") for s in pairs)}

    run = {
        "sim_driver": {"seed": args.seed, "clock_mode": "lockstep", **sets(args.plant)},
        "trajectory_generator": {"task": args.task, **sets(args.task_set)},
        "learner": {"seed": args.seed, "checkpoint_dir": str(work / "maps"), **sets(args.set)},
    }
    path = work / "bench_params.yaml"
    path.write_text(yaml.safe_dump({node: {"ros__parameters": p} for node, p in run.items()}))
    files = [cfg / f"{n}.yaml" for n in ("sim_driver", "trajectory_generator", "tension_controller", "learner")]
    return [a for f in (*files, path) for a in ("--params-file", str(f))]


def _oracle_rmse(args, plant_sets: dict, task_sets: dict) -> list[float]:
    """One in-process trial on the same plant settings driven open loop by the inverse-dynamics oracle."""
    import dataclasses

    from g2p_learner.pipeline import InProcessRig
    from g2p_learner.session import LearnerConfig
    from quad_sim_driver.plant import PlantConfig
    from trajectory_gen.tasks import make_task

    names = {"mass_scale": "mass_scale", "damping_scale": "damping_scale", "friction_scale": "friction_scale",
             "motor_strength": "motor_strength", "command_delay": "command_delay_s"}
    plant = PlantConfig(seed=args.seed)
    changes = {names[k]: v for k, v in plant_sets.items() if k in names}
    if "motor_strength" in changes:
        changes["motor_strength"] = tuple(float(x) for x in changes["motor_strength"])
    plant = dataclasses.replace(plant, **changes)
    rig = InProcessRig(LearnerConfig(), plant, make_task(args.task, **task_sets), log=lambda s: None)
    return rig.oracle_trial(args.trial_duration).tolist()


def _physics_alone() -> float:
    """Real-time factor of the default plant alone in this process: the median of three runs of
    20 s of robot time at 100 Hz (one run can catch a moment when another job has the CPU)."""
    from bench_sim import bench_plant  # bench/ is this script's folder, first on sys.path

    return float(np.median([bench_plant(20.0, 100.0)[0] for _ in range(3)]))


def _cpu_s(procs: list[subprocess.Popen]) -> float:
    """User + system CPU seconds used so far by the graph's processes (all their threads), from /proc."""
    total = 0
    for p in procs:
        try:
            fields = Path(f"/proc/{p.pid}/stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15 of stat)
    return total / os.sysconf("SC_CLK_TCK")


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> int:
    args = _parse()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_learning_"))
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "ROS_DOMAIN_ID": str(args.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONUNBUFFERED": "1"}
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    cfg = REPO / "config"
    # The machine's own speed drifts by tens of per cent within minutes; the plant's physics alone,
    # timed just before and after the run, is the yardstick to read the run's ratio against.
    reference = [_physics_alone()]
    if args.layout == "stack":
        procs = [_start([PY, "-m", "g2p_learner.stack_node", "--ros-args",
                         *_stack_params(args, cfg, work)], work / "g2p_stack.log", env)]
    else:
        sim = ["-p", "use_sim_time:=true"]
        plant = [a for s in args.plant for a in ("-p", s)]
        task = [a for s in args.task_set for a in ("-p", s)]
        learner = [a for s in args.set for a in ("-p", s)]
        procs = [
            _start([PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                    str(cfg / "sim_driver.yaml"), "-p", f"seed:={args.seed}", "-p", "clock_mode:=lockstep", *plant],
                   work / "sim_driver.log", env),
            _start([PY, "-m", "trajectory_gen.trajectory_node", "--ros-args", "--params-file",
                    str(cfg / "trajectory_generator.yaml"), *sim, "-p", f"task:={args.task}", *task],
                   work / "trajectory_generator.log", env),
            _start([PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
                    str(cfg / "tension_controller.yaml"), *sim], work / "tension_controller.log", env),
            _start([PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file", str(cfg / "learner.yaml"),
                    *sim, "-p", f"seed:={args.seed}", "-p", f"checkpoint_dir:={work / 'maps'}", *learner],
                   work / "learner.log", env),
        ]
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from g2p_common.executor import spin_once_guarded
    from g2p_msgs.srv import Babble, Refine

    rclpy.init(args=[])
    node = rclpy.create_node("bench_learning")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    def spin_until_shutdown() -> None:
        # _call() and _sim_now() destroy their entities from the main thread while this one spins.
        with contextlib.suppress(ExternalShutdownException):  # Ctrl-C: the main thread stops the graph
            while rclpy.ok():
                spin_once_guarded(ex, 0.05)

    spin = threading.Thread(target=spin_until_shutdown, daemon=True)
    spin.start()
    try:
        # Wait until the graph ticks (the learner's services are up), then take the start.
        _call(node, Babble, "/g2p/babble", None, timeout_s=0.0)
        sim_start, t_start = _sim_now(node)
        cpu_start = _cpu_s(procs)
        b = _call(node, Babble, "/g2p/babble", Babble.Request(duration=args.babble, seed=args.seed),
                  timeout_s=60 + 20 * args.babble)
        t_babble = time.monotonic()
        if not b.success:
            raise SystemExit(f"babble failed: {b.message}")
        r = _call(node, Refine, "/g2p/refine", Refine.Request(trials=args.trials, trial_duration=args.trial_duration),
                  timeout_s=60 + 20 * args.trials * (args.trial_duration + 5))
        sim_end, t_end = _sim_now(node)
        cpu_end = _cpu_s(procs)
        if not r.success:
            print(f"refine stopped: {r.message}", file=sys.stderr)
    finally:
        for p in reversed(procs):
            _stop(p)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    reference.append(_physics_alone())

    rm = [float(np.degrees(x.rmse_mean)) for x in r.results]
    worst = [float(np.degrees(max(x.rmse))) for x in r.results]
    train = [float(x.train_seconds) for x in r.results]
    wall = t_end - t_start
    sim_s = sim_end - sim_start
    print(f"# G2P curriculum over the graph (lockstep): babble {args.babble:g} s, {args.trials} x "
          f"{args.trial_duration:g} s trials, task {args.task}, seed {args.seed}, learner {args.set or 'defaults'}, "
          f"plant {args.plant or 'default'}, layout {args.layout}")
    print(f"babbling: {b.message}")
    print("trial | RMSE mean (deg) | worst joint (deg) | retrain (s) | data set | feedback | stuck-leg recoveries")
    for x, m, w, t in zip(r.results, rm, worst, train, strict=True):
        print(f"{x.trial:5d} | {m:15.3f} | {w:17.3f} | {t:11.2f} | {x.dataset_size:8d} | {x.feedback!s:8} | "
              f"{x.recoveries} ({x.recovery_seconds:.1f} s)")
    if len(rm) >= 5:
        print(f"median RMSE of the last 5 trials: {np.median(rm[-5:]):.3f} deg; last {rm[-1]:.3f} deg; "
              f"first/median-last-5 ratio {rm[0] / max(np.median(rm[-5:]), 1e-9):.2f}")
    task_s = args.babble + len(r.results) * args.trial_duration
    print(f"wall {wall:.1f} s (babble phase {t_babble - t_start:.1f} s), robot time {sim_s:.1f} s, "
          f"robot/wall {sim_s / wall:.2f}x; retraining {np.mean(train):.2f} s mean, {np.max(train):.2f} s max")
    print(f"babbling + trials alone: {task_s:.1f} s of robot time in {wall:.1f} s wall = {task_s / wall:.2f}x "
          f"(the rest of the robot time: each trial's closing blend, idle ticks between the calls, and "
          f"idle ticks while the maps train unless the learner pauses the driver, pause_while_training)")
    cpu = cpu_end - cpu_start
    babble_train = re.search(r"in ([0-9.]+) s\b", b.message)
    training = sum(train) + (float(babble_train.group(1)) if babble_train else 0.0)
    print(f"CPU of the graph's processes over the run: {cpu:.1f} s (user + system) = "
          f"{1e3 * cpu / (sim_s * 100.0):.3f} ms per 10 ms tick of robot time, training included; training took "
          f"{training:.1f} s of wall, so about {1e3 * max(cpu - training, 0.0) / (sim_s * 100.0):.3f} ms per tick "
          f"besides it (an underestimate when the machine is loaded: waiting counts in the training's wall "
          f"time); load at the end {os.getloadavg()[0]:.2f}")
    print(f"machine: the physics alone (QuadPlant loop, as bench/bench_sim.py) ran at {reference[0]:.1f}x real time "
          f"before the run and {reference[1]:.1f}x after; the run's robot/wall is "
          f"{100.0 * sim_s / wall / np.mean(reference):.0f} % of their mean")
    out = {"rmse_deg": rm, "worst_deg": worst, "train_s": train, "wall_s": wall, "sim_s": sim_s, "task_s": task_s,
           "cpu_s": cpu, "recoveries": [int(x.recoveries) for x in r.results], "physics_alone_rtf": reference,
           "babble": b.message, "args": vars(args)}
    if args.oracle:
        plant_sets = {k: _value(v) for k, _, v in (s.partition(":=") for s in args.plant)}
        task_sets = {k: _value(v) for k, _, v in (s.partition(":=") for s in args.task_set)}
        orc = _oracle_rmse(args, plant_sets, task_sets)
        out["oracle_deg"] = float(np.degrees(np.mean(orc)))
        print(f"oracle (in-process, open loop, MuJoCo inverse dynamics): RMSE {out['oracle_deg']:.3f} deg "
              f"(worst joint {np.degrees(max(orc)):.3f})")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    print(f"logs and maps in {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
