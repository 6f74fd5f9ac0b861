"""CPU per control tick of each process of the lockstep graph, split by thread and by code.

Starts sim_driver (lockstep), trajectory_generator, tension_controller, learner and the
recorder as separate processes on a private ROS domain, lets the graph tick (idle, or
babbling), and over a window of N robot seconds reads each process's CPU time from /proc
(user + system, per thread: the Python threads, Fast DDS's receive threads ``dds.shm.*`` and
``dds.udp.*``, its event thread ``dds.ev.*``, ...). It prints microseconds of CPU per control
tick per process, beside the bare plant loop's (QuadPlant write / step / read) in this
process. CPU time, not wall time: the numbers hold on a loaded machine.

With ``--py-spy`` each process is also sampled by py-spy (native frames included) over the
window, and each process's Python-thread CPU is split by where the samples fall: physics,
message building, serialisation, DDS (rclpy take/publish into the rmw), the learner's
per-tick work, the recorder, callbacks and executor. py-spy must be installed
(``pip install py-spy``); it pauses each process briefly at every sample, so the totals of a
``--py-spy`` run are a little higher than without.

    python bench/bench_graph_profile.py                          # 20 s of babbling
    python bench/bench_graph_profile.py --seconds 30 --phase idle
    python bench/bench_graph_profile.py --discovery-range SUBNET --transport UDPv4   # no shared memory
    python bench/bench_graph_profile.py --events-executor trajectory_generator
    python bench/bench_graph_profile.py --py-spy --seconds 20
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
CLK_TCK = os.sysconf("SC_CLK_TCK")
PROCESSES = ("sim_driver", "trajectory_generator", "tension_controller", "learner", "recorder")


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=20.0, help="robot seconds measured")
    p.add_argument("--warmup", type=float, default=3.0, help="robot seconds of the phase before the window")
    p.add_argument("--phase", choices=("babble", "idle"), default="babble")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--physics-rate", type=float, default=0.0, help="sim_driver physics_rate (0: the config file's)")
    p.add_argument("--transport", default="", help="FASTDDS_BUILTIN_TRANSPORTS for the graph (e.g. UDPv4, SHM); "
                                                   "empty: Fast DDS's default (SHM + UDPv4). Only with "
                                                   "--discovery-range SUBNET: under LOCALHOST the rmw sets the "
                                                   "transports itself (shared memory and UDP on loopback)")
    p.add_argument("--discovery-range", default="LOCALHOST", help="ROS_AUTOMATIC_DISCOVERY_RANGE for the graph")
    p.add_argument("--publication-mode", default="", help="RMW_FASTRTPS_PUBLICATION_MODE for the graph")
    p.add_argument("--no-recorder", action="store_true")
    p.add_argument("--events-executor", default="", metavar="NAMES",
                   help="comma-separated trajectory_generator, recorder: start these on "
                        "g2p_common.executor.SlicedEventsExecutor instead of their own executor")
    p.add_argument("--py-spy", action="store_true", help="sample each process with py-spy --native")
    p.add_argument("--rate", type=int, default=50, help="py-spy samples per second")
    p.add_argument("--native", action="store_true",
                   help="with --py-spy: native frames too (splits DDS from serialisation; pauses the processes)")
    p.add_argument("--domain", type=int, default=0, help="ROS_DOMAIN_ID (0: one from the PID)")
    p.add_argument("--json", default="", help="write the numbers here")
    p.add_argument("--keep", default="", help="folder for logs, the bag and the profiles (default: a temp folder)")
    return p.parse_args()


# A node's own class run on the events executor (the node files keep their own main()).
_EVENTS_MAIN = ("import sys; from g2p_common.node_main import run_node; "
                "from g2p_common.executor import SlicedEventsExecutor; from {module} import {cls}; "
                "sys.exit(run_node({cls}, sys.argv, executor_factory=SlicedEventsExecutor))")
EVENTS_ENTRY = {
    "trajectory_generator": _EVENTS_MAIN.format(module="trajectory_gen.trajectory_node", cls="TrajectoryGenerator"),
    "recorder": _EVENTS_MAIN.format(module="g2p_learner.recorder_node", cls="RecorderNode"),
}


def _start(args: list[str], log: Path, env: dict) -> subprocess.Popen:
    with open(log, "wb") as fh:
        return subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True)


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)
    except ProcessLookupError:
        pass


def thread_group(comm: str) -> str:
    """The group a thread's name puts it in: Fast DDS names its threads ``dds.<kind>.<port>``."""
    if comm.startswith("dds.shm"):
        return "dds.shm"
    if comm.startswith("dds.udp"):
        return "dds.udp"
    if comm.startswith("dds.ev"):
        return "dds.ev"
    if comm.startswith("dds."):
        return "dds.other"
    return "python"


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) used so far by each thread group of a process."""
    out: dict[str, float] = collections.defaultdict(float)
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            comm = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue  # a thread that ended meanwhile
        out[thread_group(comm)] += (int(fields[11]) + int(fields[12])) / CLK_TCK
    return dict(out)


# Where a py-spy sample belongs: the first rule, from the innermost frame outwards, that
# matches a frame. A frame is "function (file:line)" for Python, "function (library)" native.
# numpy's own frames match no rule: its work counts for the code that called it.
# Samples whose innermost frame waits (a condition variable, a lock, a wait set) are idle:
# py-spy's --native mode does not leave them out itself.
IDLE = re.compile(r"pthread_cond_(timed)?wait|sem_(timed)?wait|epoll_wait|WaitSet::wait|PyThread_acquire_lock|"
                  r"Condition\.wait|nanosleep|select \(|poll \(|futex|__GI___poll|clock_nanosleep")
CATEGORIES: tuple[tuple[str, re.Pattern], ...] = (
    ("physics", re.compile(r"\bmj_|\bmjd_|\bmju_|\bmjc_|libmujoco|QuadPlant\.step")),
    ("serialisation", re.compile(r"convert_from_py|convert_to_py|__create|__destroy|__fini|serializ|fastcdr|Cdr\b|"
                                 r"TypeSupport|typesupport")),
    ("DDS", re.compile(r"eprosima|fastrtps|fastdds|librmw|\brmw_|\brcl_|librcl\.|sem_post|interprocess|"
                       r"Publisher\.publish|take_message")),
    ("recorder", re.compile(r"bag_writer\.py|recorder_node\.py|mcap|zstd|lz4")),
    ("learner tick", re.compile(r"session\.py|babbling\.py|refinement\.py|inverse_map\.py|dataset\.py|"
                                r"jobs\.py|feedback\.py|torch")),
    ("message building", re.compile(r"messages\.py|timeutil\.py|_msg \(|msg/_|\.tolist|_doubles|"
                                    r"Time\.__init__|Header\.__init__")),
    ("plant io, PI, checks", re.compile(r"plant\.py|tension_pi\.py|kinematics\.py|validate\.py|arrays\.py")),
    ("callbacks", re.compile(r"_node\.py|params\.py|node_main\.py")),
    ("executor", re.compile(r"executor|rclpy/|_rclpy_pybind11|Future|task\.py|threading\.py")),
)


def classify(stack: list[str]) -> str | None:
    """The category of one sample's stack (outermost frame first); None for an idle sample."""
    # The innermost frames may be unnamed addresses inside libc under the waiting call.
    if not stack or any(IDLE.search(frame) for frame in stack[-3:]):
        return None
    for frame in reversed(stack):
        for name, pattern in CATEGORIES:
            if pattern.search(frame):
                return name
    return "other"


def read_pyspy(path: Path) -> collections.Counter:
    """Samples per category from a py-spy ``--format raw`` file (collapsed stacks)."""
    counts: collections.Counter = collections.Counter()
    if not path.exists():
        return counts
    for line in path.read_text(errors="replace").splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or not n.isdigit():
            continue
        frames = stack.split(";")
        category = classify(frames)
        if category is not None:
            counts[category] += int(n)
    return counts


def bare_plant_us(ticks: int) -> tuple[float, float]:
    """(CPU us per control tick of the QuadPlant write / step / read loop, its physics step)."""
    import numpy as np

    from quad_sim_driver.plant import PlantConfig, QuadPlant

    plant = QuadPlant(PlantConfig(seed=0))
    commands = np.random.default_rng(0).uniform(0.0, 6.0, (200, 12))
    period = plant.config.sample_period_s
    for k in range(50):
        plant.write(commands[k % 200])
        plant.step(period)
        plant.read()
    t0 = time.process_time()
    for k in range(ticks):
        plant.write(commands[k % 200])
        plant.step(period)
        plant.read()
    loop = (time.process_time() - t0) / ticks
    t0 = time.process_time()
    for _ in range(ticks):
        plant.step(period)
    step = (time.process_time() - t0) / ticks
    return 1e6 * loop, 1e6 * step


class Probe:
    """The bench's node: the driver's /diagnostics (ticks, sim time, counters) and the babble call."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from g2p_common.qos import EVENTS

        rclpy.init(args=[])
        self.node = rclpy.create_node("bench_graph_profile")
        self.lock = threading.Lock()
        self.diag: dict[str, str] = {}
        self.diag_seq = 0
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, EVENTS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._run = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from g2p_common.executor import spin_once_guarded

        while self._run:
            spin_once_guarded(self.executor, 0.05)

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            if status.name == "sim_driver":
                with self.lock:
                    self.diag = {kv.key: kv.value for kv in status.values}
                    self.diag_seq += 1
                    self.on_diag(self.diag)

    def on_diag(self, values: dict[str, str]) -> None:  # replaced by the caller
        pass

    def ticks(self) -> int:
        with self.lock:
            return int(self.diag.get("ticks", "0"))

    def close(self) -> None:
        import rclpy

        self._run = False
        self._thread.join(5)
        self.node.destroy_node()
        rclpy.try_shutdown()


def main() -> int:
    args = _parse()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_graph_profile_"))
    work.mkdir(parents=True, exist_ok=True)
    domain = args.domain or 100 + os.getpid() % 100
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": args.discovery_range,
           "PYTHONUNBUFFERED": "1"}
    for key, value in (("FASTDDS_BUILTIN_TRANSPORTS", args.transport),
                       ("RMW_FASTRTPS_PUBLICATION_MODE", args.publication_mode)):
        if value:
            env[key] = value
            os.environ[key] = value
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    cfg = REPO / "config"
    sim = ["-p", "use_sim_time:=true"]
    physics = ["-p", f"physics_rate:={args.physics_rate}"] if args.physics_rate else []
    if args.py_spy:  # py-spy slows the processes down: no tick may time out meanwhile
        physics += ["-p", "lockstep_timeout:=10.0"]
    commands = {
        "sim_driver": [PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                       str(cfg / "sim_driver.yaml"), "-p", f"seed:={args.seed}", "-p", "clock_mode:=lockstep",
                       *physics],
        "trajectory_generator": [PY, "-m", "trajectory_gen.trajectory_node", "--ros-args", "--params-file",
                                 str(cfg / "trajectory_generator.yaml"), *sim],
        "tension_controller": [PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
                               str(cfg / "tension_controller.yaml"), *sim],
        "learner": [PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file", str(cfg / "learner.yaml"),
                    *sim, "-p", f"seed:={args.seed}", "-p", f"checkpoint_dir:={work / 'maps'}"],
        "recorder": [PY, "-m", "g2p_learner.recorder_node", "--ros-args", "--params-file",
                     str(cfg / "recorder.yaml"), *sim, "-p", f"output:={work / 'bag'}"],
    }
    for name in filter(None, args.events_executor.split(",")):
        if name not in EVENTS_ENTRY:
            raise SystemExit(f"--events-executor: {name!r} is not one of {', '.join(EVENTS_ENTRY)}")
        ros_args = commands[name][commands[name].index("--ros-args"):]
        commands[name] = [PY, "-c", EVENTS_ENTRY[name], *ros_args]
    names = [n for n in PROCESSES if not (args.no_recorder and n == "recorder")]
    if (work / "bag").exists():
        shutil.rmtree(work / "bag")
    # The recorder first, as the experiment script starts it.
    procs = {n: _start(commands[n], work / f"{n}.log", env) for n in sorted(names, key=lambda n: n != "recorder")}
    probe = Probe()
    spies: list[subprocess.Popen] = []
    try:
        from g2p_msgs.srv import Babble

        deadline = time.monotonic() + 180
        while probe.ticks() < 20:
            if time.monotonic() > deadline:
                raise SystemExit(f"the graph did not tick within 180 s; see the logs in {work}")
            for n, p in procs.items():
                if p.poll() is not None:
                    raise SystemExit(f"{n} exited ({p.returncode}); see {work / (n + '.log')}")
            time.sleep(0.2)
        period_s = 0.01
        window = round(args.seconds / period_s)
        warm = round(args.warmup / period_s)
        if args.phase == "babble":
            client = probe.node.create_client(Babble, "/g2p/babble")
            if not client.wait_for_service(timeout_sec=60):
                raise SystemExit("no /g2p/babble service")
            client.call_async(Babble.Request(duration=args.warmup + args.seconds + 5.0, seed=args.seed))
        start_at = probe.ticks() + warm
        marks: list[tuple[int, dict, float]] = []
        mark_event = threading.Event()

        def on_diag(values: dict[str, str]) -> None:
            ticks = int(values.get("ticks", "0"))
            if (not marks and ticks >= start_at) or (len(marks) == 1 and ticks >= marks[0][0] + window):
                marks.append((ticks, {n: thread_cpu(p.pid) for n, p in procs.items()}, time.monotonic(),
                              dict(values)))
                if len(marks) == 1 and args.py_spy:
                    wall_s = 1.2 * args.seconds / max(float(values.get("real_time_factor", "1")), 0.1) + 5
                    for n, p in procs.items():
                        spies.append(subprocess.Popen(
                            ["py-spy", "record", "--pid", str(p.pid), "--rate", str(args.rate),
                             *(["--native"] if args.native else ["--nonblocking"]),
                             "--duration", str(round(wall_s)), "--format", "raw", "--output",
                             str(work / f"{n}.pyspy.txt")],
                            stdout=subprocess.DEVNULL, stderr=open(work / f"{n}.pyspy.log", "wb")))
                if len(marks) == 2:
                    mark_event.set()

        probe.on_diag = on_diag
        if not mark_event.wait(60 + 100 * args.seconds):
            raise SystemExit(f"the window did not end; see the logs in {work}")
        for spy in spies:
            spy.send_signal(signal.SIGINT)  # py-spy writes what it has on SIGINT
        for spy in spies:
            try:
                spy.wait(60)
            except subprocess.TimeoutExpired:
                spy.kill()
    finally:
        for n in [n for n in names if n != "recorder"] + ["recorder"]:
            if n in procs:
                _end(procs[n])
        probe.close()

    (t0, cpu0, w0, diag0), (t1, cpu1, w1, diag1) = marks
    ticks = t1 - t0
    bare_loop, bare_step = bare_plant_us(2000)
    groups = ("python", "dds.shm", "dds.udp", "dds.ev", "dds.other")
    table: dict[str, dict[str, float]] = {}
    for n in names:
        table[n] = {g: 1e6 * (cpu1[n].get(g, 0.0) - cpu0[n].get(g, 0.0)) / ticks for g in groups}
        table[n]["total"] = sum(table[n][g] for g in groups)
    # The counters over the window (the graph's start-up, before every node is up, is left out).
    counters = {k: int(diag1.get(k, 0)) - int(diag0.get(k, 0))
                for k in ("ticks", "commands", "stale_commands", "future_commands", "rejected_commands",
                          "lockstep_timeouts", "watchdog_trips", "physics_resets")}
    print(f"# lockstep graph, {args.phase}, {ticks} ticks ({ticks * period_s:g} s robot) in {w1 - w0:.1f} s wall; "
          f"discovery {args.discovery_range}, transport {args.transport or 'default'}, "
          f"publication mode {args.publication_mode or 'default'}, physics_rate {args.physics_rate or 'config'}, "
          f"events executor for {args.events_executor or 'none added'}; "
          f"load {os.getloadavg()[0]:.1f}")
    print("CPU us per control tick, by thread group (user + system, /proc/PID/task/*/stat)")
    print(f"{'process':22s} " + " ".join(f"{g:>9s}" for g in (*groups, "total")))
    for n in names:
        print(f"{n:22s} " + " ".join(f"{table[n][g]:9.0f}" for g in (*groups, "total")))
    total = sum(table[n]["total"] for n in names)
    print(f"{'graph':22s} {total:9.0f} us per tick; bare plant loop {bare_loop:.0f} us per tick "
          f"(physics step alone {bare_step:.0f}); bare/graph {bare_loop / total:.2f}")
    print(f"driver counters over the window: {counters}")
    out = {"ticks": ticks, "wall_s": w1 - w0, "us_per_tick": table, "graph_us": total, "bare_loop_us": bare_loop,
           "bare_step_us": bare_step, "counters": counters, "args": vars(args)}
    if args.py_spy:
        print("python-thread CPU split by py-spy samples (us per tick; shares of each process's samples)")
        cats = [c for c, _ in CATEGORIES] + ["other"]
        print(f"{'process':22s} " + " ".join(f"{c[:11]:>11s}" for c in cats))
        split: dict[str, dict[str, float]] = {}
        for n in names:
            counts = read_pyspy(work / f"{n}.pyspy.txt")
            s = sum(counts.values())
            split[n] = {c: table[n]["python"] * counts.get(c, 0) / s if s else 0.0 for c in cats}
            print(f"{n:22s} " + " ".join(f"{split[n][c]:11.0f}" for c in cats) + f"   ({s} samples)")
        out["pyspy_us"] = split
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    print(f"logs and profiles in {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
