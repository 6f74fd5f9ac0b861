"""The G2P curriculum through hw_bridge and daq_server(sim), in real time (prints figures; not a test).

Starts daq_server (sim backend: the MuJoCo plant paced by the wall clock, behind the ZeroMQ
protocol), hw_bridge, tension_controller, trajectory_generator and learner as separate
processes on a private ROS domain, all on wall time; calls /g2p/babble, then /g2p/refine;
prints one line per trial as its /g2p/trial_result arrives, then a table (trial, RMSE,
retraining seconds), the ratio RMSE(trial 1) / RMSE(last trial) (trial 1 runs the maps trained
on babbling alone; trial 16 runs them after 15 refinements), and the link's figures from
hw_bridge's /diagnostics over the run. Every process started here is stopped at the end, on
Ctrl-C and on SIGTERM.

    python bench/bench_hw_curriculum.py                       # 300 s babbling, 16 trials of 20 s (~11 min)
    python bench/bench_hw_curriculum.py --babble 30 --trials 3 --trial-duration 8
    python bench/bench_hw_curriculum.py --daq latency=0.002 --daq jitter=0.001 --set feedback:=false
"""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from quad_hw_bridge.hil_graph import DIAG_NAME, HilGraph, format_link, link_delta
from quad_hw_bridge.loopback import free_tcp_endpoint

REPO = Path(__file__).resolve().parents[1]
# The ROS domains the experiment scripts lock (scripts/lib/common.sh), so runs never share one.
DOMAIN_CANDIDATES = (*range(1, 20), 100, 101)


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--babble", type=float, default=300.0, help="babbling duration (s, real time)")
    p.add_argument("--trials", type=int, default=16,
                   help="refinement trials (16: trial 1 on the babbled maps, then 15 refinements)")
    p.add_argument("--trial-duration", type=float, default=20.0, help="s per trial")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", action="append", default=[], metavar="NAME:=VALUE", help="learner parameter")
    p.add_argument("--daq", action="append", default=[], metavar="NAME=VALUE",
                   help="daq_server setting (e.g. latency=0.002, jitter=0.001, loss=0.01)")
    p.add_argument("--task-set", action="append", default=[], metavar="NAME:=VALUE",
                   help="trajectory_generator parameter")
    p.add_argument("--json", default="", help="write the results here")
    p.add_argument("--keep", default="", help="folder for node logs and the checkpoint (default: a temp folder)")
    return p.parse_args()


@contextlib.contextmanager
def _domain_lock() -> Iterator[int]:
    """A ROS domain id no other run of the experiment scripts or benchmarks holds."""
    lock_dir = Path(os.environ.get("G2P_LOCK_DIR", Path(tempfile.gettempdir()) / "g2p-ros-domains"))
    lock_dir.mkdir(parents=True, exist_ok=True)
    for domain in DOMAIN_CANDIDATES:
        fh = open(lock_dir / f"domain-{domain}.lock", "w")  # held until the run ends
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            continue
        try:
            yield domain
        finally:
            fh.close()
        return
    raise SystemExit(f"every ROS domain id {DOMAIN_CANDIDATES} is locked by another run (in {lock_dir}); "
                     "wait for one to end")


class Graph:
    """The processes of one run; :meth:`stop` ends them all (SIGINT, then SIGKILL), last first."""

    def __init__(self, work: Path, env: dict[str, str]) -> None:
        self.work = work
        self.env = env
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, graph: HilGraph) -> None:
        for name, argv in graph.commands():
            with open(self.work / f"{name}.log", "wb") as fh:
                proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        env=self.env, start_new_session=True)
            self.procs.append((name, proc))

    def dead(self) -> list[str]:
        return [f"{name} (exit {p.returncode})" for name, p in self.procs if p.poll() is not None]

    def stop(self) -> None:
        for _, proc in reversed(self.procs):
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGINT)
        for _, proc in reversed(self.procs):
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)  # children that outlived their parent


class Probe:
    """An rclpy node of this script: service calls, trial results and link diagnostics."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from g2p_common.qos import EVENTS
        from g2p_msgs.msg import TrialResult

        self.context = Context()
        # Signals stay with this script, which stops the graph on Ctrl-C.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("bench_hw_curriculum", context=self.context)
        self.diag: dict[str, str] = {}
        self.results: list = []
        self._t0 = time.monotonic()
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, EVENTS)
        self.node.create_subscription(TrialResult, "/g2p/trial_result", self._on_result, EVENTS)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from g2p_common.executor import spin_once_guarded

        while self._running and self.context.ok():
            spin_once_guarded(self._executor, 0.05)  # call() destroys its client from the main thread

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name == DIAG_NAME:
                self.diag = {kv.key: kv.value for kv in st.values} | {"_message": st.message}

    def _on_result(self, msg) -> None:
        self.results.append(msg)
        print(f"  [{time.monotonic() - self._t0:6.0f} s] trial {msg.trial}: RMSE {np.degrees(msg.rmse_mean):.3f} deg, "
              f"retrained in {msg.train_seconds:.2f} s", flush=True)

    def call(self, srv_type, name: str, request, timeout_s: float, graph: Graph):
        client = self.node.create_client(srv_type, name)
        try:
            deadline = time.monotonic() + 120.0
            while not client.wait_for_service(timeout_sec=1.0):
                if graph.dead() or time.monotonic() > deadline:
                    raise SystemExit(f"service {name} did not appear (dead: {graph.dead() or 'none'}); "
                                     f"see the logs in {graph.work}")
            future = client.call_async(request)
            deadline = time.monotonic() + timeout_s
            while not future.done():
                if time.monotonic() > deadline:
                    raise SystemExit(f"{name} did not answer within {timeout_s:.0f} s; see the logs in {graph.work}")
                if graph.dead():
                    raise SystemExit(f"a node died during {name}: {', '.join(graph.dead())}; logs in {graph.work}")
                time.sleep(0.05)
            return future.result()
        finally:
            self.node.destroy_client(client)

    def wait_diag(self, timeout_s: float, graph: Graph) -> dict[str, str]:
        deadline = time.monotonic() + timeout_s
        while not self.diag.get("link_up") == "True":
            if time.monotonic() > deadline or graph.dead():
                raise SystemExit(f"hw_bridge reported no live DAQ link within {timeout_s:.0f} s "
                                 f"(dead: {graph.dead() or 'none'}); see the logs in {graph.work}")
            time.sleep(0.1)
        return dict(self.diag)

    def close(self) -> None:
        import rclpy

        self._running = False
        self._thread.join(2.0)
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _sigterm(*_: object) -> None:
    raise KeyboardInterrupt


def main() -> int:
    args = _parse()
    if args.trials < 1 or args.babble <= 0 or args.trial_duration <= 0:
        raise SystemExit("--trials must be >= 1, --babble and --trial-duration > 0")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_hw_curriculum_"))
    work.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGTERM, _sigterm)
    with _domain_lock() as domain:
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
               "PYTHONUNBUFFERED": "1"}
        env.pop("ROS_LOCALHOST_ONLY", None)
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        spec = HilGraph(REPO, free_tcp_endpoint(), free_tcp_endpoint(), seed=args.seed,
                        daq_settings=tuple(args.daq), learner_params=tuple(args.set),
                        task_params=tuple(args.task_set), checkpoint_dir=str(work / "maps"))
        graph = Graph(work, env)
        probe: Probe | None = None
        load = os.getloadavg()
        try:
            graph.start(spec)
            probe = Probe()
            before = probe.wait_diag(120.0, graph)
            from g2p_msgs.srv import Babble, Refine

            t0 = time.monotonic()
            print(f"# babbling {args.babble:g} s ...", flush=True)
            b = probe.call(Babble, "/g2p/babble", Babble.Request(duration=args.babble, seed=args.seed),
                           timeout_s=120 + 3 * args.babble, graph=graph)
            t_babble = time.monotonic()
            if not b.success:
                raise SystemExit(f"babble failed: {b.message}")
            print(f"# babbling: {b.message} ({t_babble - t0:.0f} s wall)\n# refining ...", flush=True)
            r = probe.call(Refine, "/g2p/refine", Refine.Request(trials=args.trials,
                                                                 trial_duration=args.trial_duration),
                           timeout_s=120 + 3 * args.trials * (args.trial_duration + 10), graph=graph)
            t_end = time.monotonic()
            time.sleep(1.5)  # one more diagnostics period covers the last trial
            after = dict(probe.diag)
        except KeyboardInterrupt:
            print("interrupted: stopping every process started here", file=sys.stderr)
            return 130
        finally:
            if probe is not None:
                probe.close()
            graph.stop()
    load_end = os.getloadavg()
    if not r.success:
        print(f"refine stopped: {r.message}", file=sys.stderr)
    rm = [float(np.degrees(x.rmse_mean)) for x in r.results]
    worst = [float(np.degrees(max(x.rmse))) for x in r.results]
    train = [float(x.train_seconds) for x in r.results]
    print(f"\n# G2P curriculum through hw_bridge + daq_server(sim), real time: babble {args.babble:g} s, "
          f"{args.trials} x {args.trial_duration:g} s trials, seed {args.seed}, learner {args.set or 'defaults'}, "
          f"daq {args.daq or 'defaults'}")
    print(f"babbling: {b.message}")
    print("trial | RMSE mean (deg) | worst joint (deg) | retrain (s) | data set")
    for x, m, w, t in zip(r.results, rm, worst, train, strict=True):
        print(f"{x.trial:5d} | {m:15.3f} | {w:17.3f} | {t:11.2f} | {x.dataset_size:8d}")
    ratio = rm[0] / max(rm[-1], 1e-9)
    print(f"RMSE(trial {r.results[0].trial}) / RMSE(trial {r.results[-1].trial}) = {rm[0]:.3f} / {rm[-1]:.3f} "
          f"= {ratio:.2f}" + (f"; / median of the last 5 = {rm[0] / max(np.median(rm[-5:]), 1e-9):.2f}"
                              if len(rm) >= 5 else ""))
    wall = t_end - t0
    print(f"wall {wall:.0f} s (babble phase {t_babble - t0:.0f} s); load average at start "
          f"{load[0]:.1f}, at end {load_end[0]:.1f} (2 cores)")
    print("link over the run (hw_bridge /diagnostics):")
    print(format_link(before, after))
    if args.json:
        Path(args.json).write_text(json.dumps({
            "rmse_deg": rm, "worst_deg": worst, "train_s": train, "ratio_first_last": ratio, "wall_s": wall,
            "babble": b.message, "link_delta": link_delta(before, after), "link_after": after,
            "load_start": load, "load_end": load_end, "args": vars(args)}, indent=1))
    print(f"logs and maps in {work}")
    return 0 if r.success else 1


if __name__ == "__main__":
    sys.exit(main())
