"""The simulated learning graph of the fault tests, and a probe that watches every stream of it.

sim_driver (lockstep), trajectory_generator, tension_controller, learner (checkpoints on,
small and fast trainings) and recorder, each a real process started through ``procs``; the
probe keeps what the invariants need: every joint state's and motor command's finiteness,
activations (stamp, mode, trial), applied volts per tick, trial results.
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
from conftest import REPO, wait_for
from rosnode import TestNode
from sensor_msgs.msg import JointState

from g2p_common.qos import CONTROL, EVENTS
from g2p_common.timeutil import stamp_to_ns
from g2p_msgs.msg import Activation, MotorCommand, TendonState, TrialResult

PY = sys.executable
WATCHDOG_S = 0.1  # sim_driver's and tension_controller's, sim time
TICK_NS = 10_000_000
STALL_S = 5.0  # learner: wall s without a tick before a running job gives up
FAST_LEARNING = ("maps.ensemble:=1", "maps.hidden:=16", "training.epochs_babble:=3", "training.min_steps_babble:=150",
                 "training.epochs_refine:=1", "training.min_steps_refine:=20", "training.max_steps_refine:=40",
                 f"stall_timeout:={STALL_S}")
"""Small, fast trainings: the faults, not the learning, are under test."""
PROBE_FRAME = "fault_probe"
"""frame_id of the garbage the probe itself publishes on the graph's topics (the probe skips it)."""


def _args(module: str, config: str | None, *params: str) -> list[str]:
    args = [PY, "-m", module, "--ros-args"]
    if config:
        args += ["--params-file", str(REPO / "config" / config)]
    for p in params:
        args += ["-p", p]
    return args


class Probe:
    """Subscribes to the graph's streams and keeps what the invariants check."""

    def __init__(self, tn: TestNode) -> None:
        self.lock = threading.Lock()
        self.joint_stamps: list[int] = []
        self.bad_joints = 0
        self.activations: list[tuple[int, int, int]] = []  # stamp, mode, trial
        self.bad_activations = 0
        self.commands: list[int] = []
        self.bad_commands = 0
        self.applied: dict[int, np.ndarray] = {}
        self.results: list[TrialResult] = []
        n = tn.node
        n.create_subscription(JointState, "/quad/joint_states", self._joint, CONTROL)
        n.create_subscription(Activation, "/quad/activation", self._act, CONTROL)
        n.create_subscription(MotorCommand, "/quad/motor_command", self._cmd, CONTROL)
        n.create_subscription(TendonState, "/quad/tendon_state", self._tendon, CONTROL)
        n.create_subscription(TrialResult, "/g2p/trial_result", self._result, EVENTS)

    def _joint(self, msg: JointState) -> None:
        if msg.header.frame_id == PROBE_FRAME:
            return
        ok = np.all(np.isfinite(msg.position)) and np.all(np.isfinite(msg.velocity))
        with self.lock:
            self.joint_stamps.append(stamp_to_ns(msg.header.stamp))
            self.bad_joints += not ok

    def _act(self, msg: Activation) -> None:
        ok = np.all(np.isfinite(msg.activation))
        with self.lock:
            self.activations.append((stamp_to_ns(msg.header.stamp), int(msg.mode), int(msg.trial)))
            self.bad_activations += not ok

    def _cmd(self, msg: MotorCommand) -> None:
        ok = np.all(np.isfinite(msg.voltage))
        with self.lock:
            self.commands.append(stamp_to_ns(msg.header.stamp))
            self.bad_commands += not ok

    def _tendon(self, msg: TendonState) -> None:
        with self.lock:
            self.applied[stamp_to_ns(msg.header.stamp)] = np.array(msg.command, dtype=float)

    def _result(self, msg: TrialResult) -> None:
        with self.lock:
            self.results.append(msg)

    def now_ns(self) -> int:
        """The latest sim time the probe has seen (a joint state's stamp)."""
        with self.lock:
            return self.joint_stamps[-1] if self.joint_stamps else 0

    def last_activation(self, mode: int | None = None) -> tuple[int, int, int] | None:
        with self.lock:
            for a in reversed(self.activations):
                if mode is None or a[1] == mode:
                    return a
        return None

    def phase_start(self, mode: int, after_ns: int) -> int | None:
        """Stamp of the first activation in ``mode`` after ``after_ns``."""
        with self.lock:
            for a in self.activations:
                if a[0] > after_ns and a[1] == mode:
                    return a[0]
        return None

    def applied_between(self, start_ns: int, end_ns: int) -> dict[int, np.ndarray]:
        with self.lock:
            return {t: v for t, v in self.applied.items() if start_ns <= t < end_ns}

    def last_trial(self) -> int:
        with self.lock:
            return max((int(r.trial) for r in self.results), default=0)


class Graph:
    """Starts and restarts the graph's nodes; kills one with SIGKILL."""

    def __init__(self, procs, tmp_path: Path, seed: int) -> None:
        self.procs = procs
        self.tmp = tmp_path
        self.seed = seed
        self.ck = tmp_path / "ck"
        self.bags: list[Path] = []
        self.p: dict[str, object] = {}

    def start(self, name: str, resume: bool = False) -> None:
        if name == "sim_driver":
            args = _args("quad_sim_driver.sim_driver_node", "sim_driver.yaml", f"seed:={self.seed}",
                         "lockstep_timeout:=0.05", f"watchdog_timeout:={WATCHDOG_S}")
        elif name == "trajectory_generator":
            args = _args("trajectory_gen.trajectory_node", "trajectory_generator.yaml", "use_sim_time:=true")
        elif name == "tension_controller":
            args = _args("quad_hw_bridge.tension_controller_node", "tension_controller.yaml", "use_sim_time:=true",
                         f"watchdog_timeout:={WATCHDOG_S}")
        elif name == "learner":
            args = _args("g2p_learner.learner_node", "learner.yaml", "use_sim_time:=true", f"seed:={self.seed}",
                         f"checkpoint_dir:={self.ck}", *FAST_LEARNING, *(("resume:=true",) if resume else ()))
        elif name == "recorder":
            bag = self.tmp / f"bag{len(self.bags)}"
            self.bags.append(bag)
            args = _args("g2p_learner.recorder_node", None, f"output:={bag}", "flush_period:=0.1",
                         "status_period:=0.0")
        else:
            raise ValueError(name)
        self.p[name] = self.procs.start(args, name=name)

    def start_all(self) -> None:
        for name in ("recorder", "sim_driver", "trajectory_generator", "tension_controller", "learner"):
            self.start(name)

    def kill(self, name: str) -> None:
        proc = self.p[name]
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)

    def output(self, name: str) -> str:
        return self.procs.output(self.p[name])

    def stop(self, name: str) -> int:
        return self.procs.stop(self.p[name])


def wait_ready(probe: Probe, timeout_s: float = 90.0, after_ns: int = 0) -> None:
    """Until the learner answers ticks (activations after ``after_ns``) and the ticks go on."""
    wait_for(lambda: (a := probe.last_activation()) is not None and a[0] > after_ns, timeout_s,
             "the learner answering ticks")
    t = probe.now_ns()
    wait_for(lambda: probe.now_ns() > t + 20 * TICK_NS, timeout_s, "the ticks going on")


def call_in_thread(fn, *args):
    """Run a blocking call in a thread; returns (thread, box) where box[0] is the result or exception."""
    box: list = []

    def run():
        try:
            box.append(fn(*args))
        except Exception as exc:  # the test inspects it
            box.append(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, box


def timed(fn, *args) -> tuple[object, float]:
    t = time.monotonic()
    out = fn(*args)
    return out, time.monotonic() - t
