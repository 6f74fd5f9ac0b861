"""The recorder under load: throughput, its CPU share in a lockstep run, bag size per robot minute.

Three parts (each can be skipped):

1. writer: the bag writer alone, in-process, on messages of the graph's sizes (docs/interfaces.md): messages/s and MB/s
   it sustains (serialized bytes in, chunks compressed and written).
2. dds: a publisher process sends joint states and tendon states over DDS at increasing rates
   to the recorder process; per rate: messages sent, recorded, lost (the recorder's three
   counters), the recorder's CPU share (of one core) and the bag's MB/s.
3. lockstep: the real graph (sim_driver in lockstep, trajectory_generator, tension_controller,
   learner) babbles for ``--babble`` s of robot time, once without and once with the
   recorder (use_sim_time); prints the robot/wall speed of both, the recorder's CPU share
   (CPU seconds over wall seconds, and over the CPU of the whole graph), its drops, whether
   every tick is in the bag (joint states one control period apart, an activation and a
   motor command for each tick), and the bag size per minute of robot time.

    python bench/bench_recorder.py                       # all three, about 2 minutes
    python bench/bench_recorder.py --parts lockstep --babble 120
"""
from __future__ import annotations

import argparse
import itertools
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
sys.path.insert(0, str(REPO / "tests"))


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (from /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start(args: list[str], log: Path, env: dict) -> subprocess.Popen:
    with open(log, "wb") as fh:
        return subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True)


def _stop(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
        except ProcessLookupError:
            pass
    return proc.returncode


# ----------------------------------------------------------------------------- 1. writer
def bench_writer(work: Path, n: int) -> None:
    import numpy as np
    from bag_helpers import activation_cdr, header, typestore

    from g2p_learner import bag_format
    from g2p_learner.bag_writer import BagWriter

    # Distinct messages with noisy values, so compression sees realistic data.
    ts = typestore()
    rng = np.random.default_rng(0)
    js_type = ts.types["sensor_msgs/msg/JointState"]
    pool = []
    for i in range(2000):
        js = js_type(header=header(ts, i * 10_000_000), name=[f"j{k}" for k in range(8)],
                     position=rng.normal(size=8), velocity=rng.normal(size=8), effort=np.zeros(8))
        pool.append(("/quad/joint_states", bytes(ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))))
        pool.append(("/quad/activation", activation_cdr(i)))
    q = [bag_format.qos_dict(3, 0, 1, 2)]
    w = BagWriter(work / "writer_bag")
    w.add_topic("/quad/joint_states", "sensor_msgs/msg/JointState", q)
    w.add_topic("/quad/activation", "g2p_msgs/msg/Activation", q)
    raw = 0
    t0 = time.perf_counter()
    for i in range(n):
        topic, data = pool[i % len(pool)]
        while w._queue.qsize() > w.config.max_queue // 2:  # keep the producer just ahead of the writer
            time.sleep(0.0005)
        w.write(topic, data, i * 5_000_000)
        raw += len(data)
    s = w.close()
    dt = time.perf_counter() - t0
    print(f"writer: {s.message_count} messages ({raw / 1e6:.1f} MB of CDR) in {dt:.2f} s: "
          f"{s.message_count / dt:,.0f} msg/s, {raw / 1e6 / dt:.1f} MB/s sustained; file {s.bytes / 1e6:.2f} MB "
          f"({s.bytes / raw:.2f} of the CDR size with zstd chunks), {s.chunks} chunks; dropped {s.dropped}")


# ----------------------------------------------------------------------------- 2. dds
_PUBLISHER = textwrap.dedent("""
    import sys, time, rclpy
    from g2p_common import qos
    from g2p_common.names import JOINT_NAMES, TENDON_NAMES
    from sensor_msgs.msg import JointState
    from g2p_msgs.msg import TendonState
    rate, seconds = float(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    n = rclpy.create_node("bench_publisher")
    pj = n.create_publisher(JointState, "/quad/joint_states", qos.CONTROL)
    pt = n.create_publisher(TendonState, "/quad/tendon_state", qos.CONTROL)
    while pj.get_subscription_count() == 0 or pt.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(0.5)
    js = JointState(name=list(JOINT_NAMES), position=[0.1] * 8, velocity=[0.2] * 8, effort=[0.3] * 8)
    ts = TendonState(names=list(TENDON_NAMES), tension=[1.0] * 12, command=[0.5] * 12)
    total = int(rate * seconds)
    t0 = time.monotonic()
    for i in range(total):
        js.header.stamp.sec = ts.header.stamp.sec = i
        pj.publish(js)
        pt.publish(ts)
        d = t0 + (i + 1) / rate - time.monotonic()
        if d > 0:
            time.sleep(d)
    print(f"SENT {2 * total} {time.monotonic() - t0:.3f}", flush=True)
    time.sleep(1.0)
""")


def bench_dds(work: Path, env: dict, rates: list[float], seconds: float) -> None:
    from g2p_learner import bag_format

    print(f"dds: JointState + TendonState at each rate for {seconds:g} s (messages/s is twice the rate)")
    print("   msg/s sent | recorded | lost (queue/DDS/gaps) | recorder CPU (% of a core) | bag MB/s")
    for rate in rates:
        out = work / f"dds_{int(rate)}"
        rec = _start([PY, "-m", "g2p_learner.recorder_node", "--ros-args", "-p", f"output:={out}", "-p",
                      "topics:=[/quad/joint_states, /quad/tendon_state]", "-p", "status_period:=0.0"],
                     work / f"dds_{int(rate)}_recorder.log", env)
        time.sleep(1.0)
        pub_log = work / f"dds_{int(rate)}_pub.log"
        pub = _start([PY, "-c", _PUBLISHER, str(rate), str(seconds)], pub_log, env)
        # CPU over the publishing window only: sample when the publisher starts sending.
        c0, t0 = _cpu_s(rec.pid), time.monotonic()
        pub.wait(seconds * 4 + 60)
        c1, t1 = _cpu_s(rec.pid), time.monotonic()
        _stop(rec)
        sent_line = next((ln for ln in pub_log.read_text().splitlines() if ln.startswith("SENT")), "SENT 0 0")
        sent, send_s = int(sent_line.split()[1]), float(sent_line.split()[2])
        meta = bag_format.read_metadata(out)
        cd = meta.custom_data
        size = sum(p.stat().st_size for p in out.glob("*.mcap"))
        print(f"   {sent / max(send_s, 1e-9):10,.0f} | {meta.message_count:8d} of {sent:<8d} | "
              f"{cd.get('g2p_recorder_queue_dropped')}/{cd.get('g2p_recorder_dds_lost')}/"
              f"{cd.get('g2p_recorder_sequence_gaps')} | {100 * (c1 - c0) / (t1 - t0):5.1f} "
              f"(over {t1 - t0:.1f} s incl. start) | {size / 1e6 / max(send_s, 1e-9):.2f}")


# ----------------------------------------------------------------------------- 3. lockstep
def _graph(work: Path, env: dict, tag: str, seed: int) -> list[tuple[str, subprocess.Popen]]:
    cfg = REPO / "config"
    sim = ["-p", "use_sim_time:=true"]
    return [
        ("sim_driver", _start([PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                               str(cfg / "sim_driver.yaml"), "-p", f"seed:={seed}", "-p", "clock_mode:=lockstep"],
                              work / f"{tag}_sim_driver.log", env)),
        ("trajectory_generator", _start([PY, "-m", "trajectory_gen.trajectory_node", "--ros-args", "--params-file",
                                         str(cfg / "trajectory_generator.yaml"), *sim],
                                        work / f"{tag}_trajectory_generator.log", env)),
        ("tension_controller", _start([PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args",
                                       "--params-file", str(cfg / "tension_controller.yaml"), *sim],
                                      work / f"{tag}_tension_controller.log", env)),
        ("learner", _start([PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file",
                            str(cfg / "learner.yaml"), *sim, "-p", f"seed:={seed}",
                            "-p", f"checkpoint_dir:={work / (tag + '_maps')}"], work / f"{tag}_learner.log", env)),
    ]


def _babble(seconds: float, seed: int) -> tuple[float, float]:
    """Call /g2p/babble; return (wall s, robot s) of the call."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    from g2p_msgs.srv import Babble

    rclpy.init()
    node = rclpy.create_node("bench_recorder")
    clock = {"t": 0.0}
    node.create_subscription(Clock, "/clock",
                             lambda m: clock.__setitem__("t", m.clock.sec + m.clock.nanosec * 1e-9), 10)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()
    spin = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                            daemon=True)
    spin.start()
    try:
        client = node.create_client(Babble, "/g2p/babble")
        if not client.wait_for_service(timeout_sec=120.0):
            raise SystemExit("/g2p/babble did not appear; see the node logs")
        time.sleep(1.0)
        t0, s0 = time.monotonic(), clock["t"]
        fut = client.call_async(Babble.Request(duration=seconds, seed=seed))
        deadline = time.monotonic() + 120 + 30 * seconds
        while not fut.done():
            if time.monotonic() > deadline:
                raise SystemExit("/g2p/babble did not answer")
            time.sleep(0.05)
        res = fut.result()
        if not res.success:
            raise SystemExit(f"babble failed: {res.message}")
        return time.monotonic() - t0, clock["t"] - s0
    finally:
        stop.set()
        spin.join(2)
        node.destroy_node()
        rclpy.try_shutdown()


def _lockstep_run(work: Path, env: dict, babble_s: float, seed: int, record: bool) -> dict:
    tag = "with" if record else "without"
    procs = []
    out = work / f"lockstep_{tag}_bag"
    if record:
        procs.append(("recorder", _start([PY, "-m", "g2p_learner.recorder_node", "--ros-args", "--params-file",
                                          str(REPO / "config" / "recorder.yaml"), "-p", "use_sim_time:=true",
                                          "-p", f"output:={out}"], work / f"{tag}_recorder.log", env)))
        time.sleep(1.0)
    procs += _graph(work, env, tag, seed)
    try:
        cpu0 = {name: _cpu_s(p.pid) for name, p in procs}
        wall_s, robot_s = _babble(babble_s, seed)
        cpu1 = {name: _cpu_s(p.pid) for name, p in procs}
    finally:
        for _, p in reversed(procs):
            _stop(p)
    result = {"wall_s": wall_s, "robot_s": robot_s, "cpu_s": {k: cpu1[k] - cpu0[k] for k in cpu0}, "bag": None}
    if record:
        result["bag"] = out
    return result


def _check_ticks(bag_path: Path) -> str:
    from g2p_learner import bag_format
    from g2p_learner.bag_reader import Bag, decode

    stamps: dict[str, list[int]] = {"/quad/joint_states": [], "/quad/activation": [], "/quad/motor_command": []}
    for m in Bag(bag_path).messages(list(stamps)):
        st = decode(m).header.stamp
        stamps[m.topic].append(st.sec * 1_000_000_000 + st.nanosec)
    js = stamps["/quad/joint_states"]
    steps = {b - a for a, b in itertools.pairwise(js)}
    act, cmd = set(stamps["/quad/activation"]), set(stamps["/quad/motor_command"])
    answered = [s for s in js if s in act and s in cmd]
    inside = [s for s in js if answered and answered[0] <= s <= answered[-1]]  # the graph's start/stop left out
    missing_act = sum(1 for s in inside if s not in act)
    missing_cmd = sum(1 for s in inside if s not in cmd)
    meta = bag_format.read_metadata(bag_path)
    cd = meta.custom_data
    return (f"{len(js)} joint-state ticks, steps between stamps {sorted(steps)[:3]} ns (one period = no tick "
            f"missing), between the first and last answered tick: without activation {missing_act}, without "
            f"motor command {missing_cmd}; recorder "
            f"lost: queue {cd.get('g2p_recorder_queue_dropped')}, DDS {cd.get('g2p_recorder_dds_lost')}, "
            f"sequence gaps {cd.get('g2p_recorder_sequence_gaps')}")


def bench_lockstep(work: Path, env: dict, babble_s: float, seed: int) -> None:
    base = _lockstep_run(work, env, babble_s, seed, record=False)
    rec = _lockstep_run(work, env, babble_s, seed, record=True)
    for name, r in (("without recorder", base), ("with recorder", rec)):
        total = sum(r["cpu_s"].values())
        print(f"lockstep {name}: {r['robot_s']:.1f} s of robot time in {r['wall_s']:.1f} s wall = "
              f"{r['robot_s'] / r['wall_s']:.1f}x real time; graph CPU {total:.1f} s "
              f"({', '.join(f'{k} {v:.1f}' for k, v in r['cpu_s'].items())})")
    c = rec["cpu_s"]["recorder"]
    print(f"recorder CPU share: {c:.1f} s over {rec['wall_s']:.1f} s wall = {100 * c / rec['wall_s']:.0f}% of one "
          f"core, {100 * c / sum(rec['cpu_s'].values()):.0f}% of the graph's CPU; the graph ran at "
          f"{rec['robot_s'] / rec['wall_s'] / (base['robot_s'] / base['wall_s']):.2f} of its speed without it")
    bag = rec["bag"]
    size = sum(p.stat().st_size for p in bag.glob("*.mcap"))
    from g2p_learner import bag_format

    meta = bag_format.read_metadata(bag)
    robot_min = meta.duration_ns / 60e9
    print(f"bag: {meta.message_count} messages, {size / 1e6:.2f} MB over {meta.duration_ns / 1e9:.1f} s of robot "
          f"time = {size / 1e6 / max(robot_min, 1e-9):.2f} MB per minute of robot time "
          f"({meta.message_count / max(meta.duration_ns / 1e9, 1e-9):.0f} messages per robot second)")
    print(f"bag completeness: {_check_ticks(bag)}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--parts", default="writer,dds,lockstep")
    p.add_argument("--writer-messages", type=int, default=200_000)
    p.add_argument("--rates", default="500,1000,2000,4000", help="publisher rates (Hz, two topics each)")
    p.add_argument("--dds-seconds", type=float, default=5.0)
    p.add_argument("--babble", type=float, default=60.0, help="robot seconds of babbling per lockstep run")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")) or 93)
    p.add_argument("--keep", default="", help="folder for logs and bags (default: a temp folder)")
    args = p.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "ROS_DOMAIN_ID": str(args.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONUNBUFFERED": "1"}
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    parts = set(args.parts.split(","))
    print(f"# bench_recorder: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    if "writer" in parts:
        bench_writer(work, args.writer_messages)
    if "dds" in parts:
        bench_dds(work, env, [float(r) for r in args.rates.split(",")], args.dds_seconds)
    if "lockstep" in parts:
        bench_lockstep(work, env, args.babble, args.seed)
    print(f"logs and bags in {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
