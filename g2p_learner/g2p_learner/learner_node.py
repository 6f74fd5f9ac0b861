"""The ``learner`` node: G2P babbling, per-leg inverse maps and refinement trials over ROS.

Wiring only; the learning lives in :mod:`g2p_learner.session` (and the modules it uses).

- Each ``/quad/joint_states`` message is one control tick: the node answers it with exactly
  one ``/quad/activation`` stamped with the joint state's stamp (IDLE and zero activation
  between phases, so the lockstep graph keeps running), and during a trial also one
  ``/g2p/desired`` with the task's kinematics at that stamp.
- ``/trajectory/cycle`` (latched) gives the task; trials follow the cycle received last
  (sampled with ``trajectory_gen.cycle.CycleSampler``).
- ``/g2p/babble`` and ``/g2p/refine`` are served by a second node of this process
  (``learner_services``) spun in its own thread: a call arms a phase, waits while the ticks
  run it, then trains the maps in that thread, so ticks are answered (IDLE) during training.
  Each trial's result goes to ``/g2p/trial_result``; a checkpoint (maps, data set, progress)
  is written after babbling and after every trial when ``checkpoint_dir`` is set.
- All durations are robot time, from the joint-state stamps. Wall time serves only to notice
  a graph that stopped ticking (``stall_timeout``): the call then fails with a reason, and
  what was learned before stays.
- ``pause_while_training`` (default on): where the driver serves ``/quad/pause`` (sim_driver),
  the tick that ends a phase also asks the driver to pause, before its activation goes out,
  so that robot time stands still from that tick while the maps train; the driver is resumed
  once the next trial is armed (or the call ends), so that trial starts at the next tick. The
  robot time of a run is then babbling plus trials, whatever the wall time of training, the
  ticks do not compete with training for the interpreter, and in lockstep the run does not
  depend on how fast the machine trains. Without ``/quad/pause`` (hw_bridge: the real robot
  cannot stop time) the ticks are answered IDLE during training, as with the option off.
  A training while paused runs on ``train_threads_paused`` torch threads (default 2: the
  graph has nothing else to do then), otherwise on ``train_threads`` (default 1, so that the
  ticks of a running robot keep a core); the weights are the same either way.

Parameters: every field of :class:`g2p_learner.session.LearnerConfig`, plus
``stall_timeout`` (wall s without a tick before a running call gives up) and
``pause_while_training``.
"""
from __future__ import annotations

import dataclasses
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from g2p_common.names import JOINT_NAMES, N_JOINTS
from g2p_common.node_main import run_node, spin_until_shutdown
from g2p_common.params import ParamBinder
from g2p_common.qos import CONTROL, EVENTS, LATCHED
from g2p_common.timeutil import s_to_stamp, stamp_to_ns
from g2p_common.validate import BadArrayError, finite_array
from g2p_learner.session import (
    MAX_TRIALS,
    REFINE,
    LearnerConfig,
    LearnerSession,
    RequestError,
    TrialOutcome,
    check_duration,
)
from g2p_msgs.msg import Activation, QuadKinematics, TrialResult
from g2p_msgs.srv import Babble, Refine
from trajectory_gen.cycle import CycleError, CycleSampler

_WARN_THROTTLE_S = 2.0


@dataclass(frozen=True)
class LearnerNodeConfig(LearnerConfig):
    """The learner's settings plus what only the node needs."""

    stall_timeout: float = field(default=30.0, metadata={
        "doc": "wall s without a joint state before a running babble/refine call gives up", "dynamic": True})
    pause_while_training: bool = field(default=True, metadata={
        "doc": "pause the simulation (/quad/pause, where served) from a phase's last tick until the maps are "
               "trained", "dynamic": True})


def _validate(cfg: LearnerNodeConfig) -> None:
    cfg.validate()
    if not cfg.stall_timeout > 0:
        raise ValueError(f"stall_timeout must be > 0 s, got {cfg.stall_timeout}")


class LearnerNode(Node):
    """Ticks in, activations out; babble and refine services on a helper node."""

    def __init__(self, **kwargs) -> None:
        super().__init__("learner", **kwargs)
        self._params = ParamBinder(self, LearnerNodeConfig(), validate=_validate, on_change=self._on_change)
        cfg = self._params.config
        self.session = LearnerSession(_core_config(cfg), log=self.get_logger().info)
        _warm_up_torch()
        if cfg.resume:
            try:
                self.session.load_checkpoint()
            except FileNotFoundError as exc:
                raise ValueError(f"resume:=true but {exc}; start without resume, or point checkpoint_dir at "
                                 f"the folder of an earlier run") from None
        self._sampler: CycleSampler | None = None
        self._task_kind = ""
        self._last_tick_wall = time.monotonic()
        self._rejected = 0
        self._name_order: dict[tuple[str, ...], np.ndarray] = {tuple(JOINT_NAMES): np.arange(N_JOINTS)}
        self._act_pub = self.create_publisher(Activation, "/quad/activation", CONTROL)
        self._desired_pub = self.create_publisher(QuadKinematics, "/g2p/desired", CONTROL)
        self._result_pub = self.create_publisher(TrialResult, "/g2p/trial_result", EVENTS)
        self.create_subscription(JointState, "/quad/joint_states", self._on_joint_state, CONTROL)
        self.create_subscription(JointTrajectory, "/trajectory/cycle", self._on_cycle, LATCHED)
        self._act_msg = Activation()
        self._des_msg = QuadKinematics()
        self._des_msg.joint_names = list(JOINT_NAMES)
        # The services live on their own node and thread, so that a call may wait for minutes
        # of robot time while this node's executor keeps answering ticks.
        # It stamps nothing and times its waits on the wall clock, so it keeps off /clock: a
        # subscriber there would take every tick's clock message for nothing.
        self._srv_node = Node("learner_services", context=self.context,
                              parameter_overrides=[Parameter("use_sim_time", value=False)])
        self._srv_node.create_service(Babble, "/g2p/babble", self._on_babble)
        self._srv_node.create_service(Refine, "/g2p/refine", self._on_refine)
        self._pause_client = self._srv_node.create_client(SetBool, "/quad/pause")
        self._paused_sim = False  # this node paused the driver and has not resumed it yet
        self._pause_lock = threading.Lock()  # a phase's end and the pause it asks for, as one step
        self._srv_lock = threading.Lock()
        self._srv_executor = SingleThreadedExecutor(context=self.context)
        self._srv_executor.add_node(self._srv_node)
        self._srv_stop = threading.Event()
        self._srv_thread = threading.Thread(target=self._spin_services, name="learner_services", daemon=True)
        self._srv_thread.start()
        sys.setswitchinterval(0.001)  # let the tick thread in quickly while the service thread trains
        self.get_logger().info(
            f"learner ready: {cfg.ensemble} x {cfg.hidden} hidden ({cfg.hidden_activation}) per leg, "
            f"lag {cfg.lag_ticks} ticks, "
            f"feedback {'on' if cfg.feedback else 'off'} (kp {cfg.kp:g}, kv {cfg.kv:g}, "
            f"ki {cfg.ki:g} after trial {cfg.ki_after}), "
            f"checkpoints {'in ' + cfg.checkpoint_dir if cfg.checkpoint_dir else 'off'}")

    # ------------------------------------------------------------------ parameters
    def _on_change(self, cfg: LearnerNodeConfig) -> None:
        self.session.set_config(_core_config(cfg))
        self.get_logger().info("settings changed; they apply from the next phase")

    # ------------------------------------------------------------------ ticks
    def _on_joint_state(self, msg: JointState) -> None:
        self._last_tick_wall = time.monotonic()
        stamp = msg.header.stamp
        q = self._angles(msg)
        if q is None:
            act, mode, trial, desired = np.zeros(12), 0, 0, None
        else:
            with self._pause_lock:
                busy = self.session.busy
                act, mode, trial, desired = self.session.tick(stamp_to_ns(stamp) * 1e-9, q)
                if busy and not self.session.busy:
                    self._pause_sim()  # before the activation, so the driver pauses at this tick
        out = self._act_msg
        out.header.stamp = stamp
        out.activation = act.tolist()
        out.mode = mode
        out.trial = trial
        self._act_pub.publish(out)
        if mode == REFINE and desired is not None:
            d = self._des_msg
            d.header.stamp = stamp
            d.position = desired[0].tolist()
            d.velocity = desired[1].tolist()
            d.acceleration = desired[2].tolist()
            self._desired_pub.publish(d)

    def _angles(self, msg: JointState) -> np.ndarray | None:
        names = tuple(msg.name)
        order = self._name_order.get(names)
        if order is None:
            if sorted(names) != sorted(JOINT_NAMES):
                self._reject(f"joint names must be the 8 joints {', '.join(JOINT_NAMES)}, got {list(names)}")
                return None
            order = np.array([names.index(j) for j in JOINT_NAMES])
            self._name_order[names] = order
        try:
            return finite_array(msg.position, N_JOINTS, "joint positions")[order]
        except BadArrayError as exc:
            self._reject(str(exc))
            return None

    def _reject(self, why: str) -> None:
        self._rejected += 1
        self.get_logger().warning(f"joint state refused ({self._rejected} so far): {why}; answered IDLE",
                                  throttle_duration_sec=_WARN_THROTTLE_S)

    def _on_cycle(self, msg: JointTrajectory) -> None:
        try:
            sampler = CycleSampler.from_msg(msg)
        except CycleError as exc:
            self.get_logger().error(f"/trajectory/cycle refused: {exc}; keeping the previous task")
            return
        self._sampler = sampler
        self._task_kind = sampler.kind or "task"
        self.get_logger().info(f"task {self._task_kind!r}: period {sampler.period_s:g} s, {sampler.n} points")

    # ------------------------------------------------------------------ pausing the simulation
    def _pause_sim(self) -> None:
        """A phase just ended: pause the driver while the maps train (if wanted and served)."""
        if not self._params.config.pause_while_training or not self._pause_client.service_is_ready():
            return
        self._pause_client.call_async(SetBool.Request(data=True))
        self._paused_sim = True

    def _train_threads(self) -> int:
        """Torch threads for the training about to run: ``train_threads_paused`` while this node
        holds the driver paused (no tick to serve, the graph's other nodes idle), else 0 (the
        maps' own ``train_threads``: the ticks go on, on the robot too, and must not wait).

        Read under the pause lock: the tick that ends a phase holds it from the phase's end to
        its pause request, so a phase seen ended is seen paused too (if it was)."""
        with self._pause_lock:
            paused = self._paused_sim
        return self._params.config.train_threads_paused if paused else 0

    def _resume_sim(self) -> None:
        """Resume the driver if this node paused it (requests go in order, so after the pause)."""
        with self._pause_lock:
            if self._paused_sim:
                self._paused_sim = False
                self._pause_client.call_async(SetBool.Request(data=False))

    # ------------------------------------------------------------------ services
    def _spin_services(self) -> None:
        spin_until_shutdown(self._srv_executor, self.context, self.get_logger().error, self._srv_stop)

    def _wait_phase(self, phase) -> str | None:
        """Wait until the phase ends; return a reason if the graph stopped ticking."""
        while not phase.done.wait(0.2):
            if not self.context.ok():
                self.session.abort(phase)
                return "the node is shutting down"
            stalled = time.monotonic() - self._last_tick_wall
            if stalled > self._params.config.stall_timeout:
                self.session.abort(phase)
                return (f"no /quad/joint_states for {stalled:.0f} s (wall): is the driver running? "
                        f"the phase was dropped; what was learned before it is kept")
        return None

    def _on_babble(self, request: Babble.Request, response: Babble.Response) -> Babble.Response:
        if not self._srv_lock.acquire(blocking=False):
            response.success, response.message = False, "busy: another babble or refine call is running"
            return response
        try:
            phase = self.session.begin_babble(float(request.duration), int(request.seed))
            self.get_logger().info(f"babbling for {request.duration:g} s (seed {request.seed})")
            why = self._wait_phase(phase)
            if why:
                response.success, response.message = False, why
                return response
            out = self.session.finish_babble(phase, self._train_threads())
            self._checkpoint()
            self._resume_sim()
            response.success = True
            response.samples = out.samples
            response.train_loss = out.train_loss
            # The message ends with the training time ("in 6.77 s"), which callers read.
            response.message = (f"{out.samples} pairs from {out.end_s - out.start_s:.1f} s of babbling; "
                                f"command delay {self.session.delay_ticks} tick(s) beyond the reference; "
                                f"data set {out.dataset_size}; training loss {out.train_loss:.5f} in "
                                f"{out.train_seconds:.2f} s")
        except RequestError as exc:
            response.success, response.message = False, str(exc)
        finally:
            self._resume_sim()
            self._srv_lock.release()
        self.get_logger().info(f"babble: {'ok' if response.success else 'refused'}: {response.message}")
        return response

    def _on_refine(self, request: Refine.Request, response: Refine.Response) -> Refine.Response:
        if not self._srv_lock.acquire(blocking=False):
            response.success, response.message = False, "busy: another babble or refine call is running"
            return response
        try:
            self._refine(request, response)
        except RequestError as exc:
            response.success, response.message = False, str(exc)
        finally:
            self.session.release_hold()  # between calls the legs get zero activation
            self._resume_sim()
            self._srv_lock.release()
        self.get_logger().info(f"refine: {'ok' if response.success else 'stopped'}: {response.message}")
        return response

    def _refine(self, request: Refine.Request, response: Refine.Response) -> None:
        n = int(request.trials)
        if n < 1:
            raise RequestError("trials must be >= 1")
        if n > MAX_TRIALS:
            raise RequestError(f"{n} trials is absurd (more than {MAX_TRIALS}); ask for fewer per call")
        duration = float(request.trial_duration)
        if duration == 0.0:
            duration = self._params.config.trial_duration
        check_duration(duration, "trial duration")
        if self.session.maps is None or not self.session.maps.trained:
            raise RequestError("no inverse maps yet: call /g2p/babble first")
        if self._sampler is None:
            raise RequestError("no task: nothing received on /trajectory/cycle; start the trajectory_generator")
        for k in range(n):
            sampler, kind = self._sampler, self._task_kind
            phase = self.session.begin_trial(duration, sampler.sample, kind, sampler.period_s)
            self._resume_sim()  # paused after the previous phase: this trial starts at the next tick
            why = self._wait_phase(phase)
            if why:
                response.success = False
                response.message = f"stopped after {k} of {n} trials: {why}"
                return
            threads = self._train_threads()
            out = self.session.finish_trial(phase, threads=threads)
            self._checkpoint()
            msg = _result_msg(out)
            msg.header.stamp = s_to_stamp(out.end_s)
            self._result_pub.publish(msg)
            response.results.append(msg)
            response.rmse_mean.append(out.rmse_mean)
            self.get_logger().info(
                f"trial {k + 1}/{n} (#{out.trial}, {kind}, feedback {'on' if out.feedback else 'off'}): "
                f"RMSE {np.degrees(out.rmse_mean):.3f} deg (worst joint {np.degrees(max(out.rmse)):.3f}), "
                f"data {out.dataset_size}, training {out.train_seconds:.2f} s "
                f"({threads or self.session.config.train_threads} thread(s)), loss {out.train_loss:.5f}"
                + (f", stuck-leg recoveries {out.recoveries} ({out.recovery_s:.1f} s)" if out.recoveries else "")
                + (f", answers held where they stopped growing {out.held}" if out.held else "")
                + (f", negative tensions lifted by co-contraction {out.lifted}" if out.lifted else "")
                + (f", plant condition {out.context}" if self.session.config.contexts else ""))
        response.success = True
        response.message = (f"{n} trial(s); RMSE of the last {np.degrees(response.rmse_mean[-1]):.3f} deg; "
                            f"{self.session.trials_done} trial(s) so far")

    def _checkpoint(self) -> None:
        try:
            folder = self.session.save_checkpoint()
        except OSError as exc:
            self.get_logger().error(f"checkpoint not written: {exc}; learning goes on in memory")
            return
        if folder is not None:
            self.get_logger().info(f"checkpoint written to {folder}")

    def close(self) -> None:
        """Stop the service thread (called by run_node before the node is destroyed)."""
        # The thread leaves its executor first (within one 0.1 s wait), then the executor is shut
        # down: shutting it down while the thread waits in it crashed the process once.
        self._srv_stop.set()
        self._srv_thread.join(timeout=2.0)
        self._srv_executor.shutdown(timeout_sec=1.0)
        self._srv_node.destroy_node()


def _warm_up_torch() -> None:
    """Pay torch's one-time lazy imports at start, not inside the first training.

    The first ``torch.optim`` optimizer imports ``torch._dynamo`` (about 3 s on this machine),
    which otherwise lands in the training time of the first babbling run.
    """
    import torch

    torch.optim.Adam([torch.zeros(1, requires_grad=True)])


def _core_config(cfg: LearnerNodeConfig) -> LearnerConfig:
    names = {f.name for f in dataclasses.fields(LearnerConfig)}
    return LearnerConfig(**{k: v for k, v in dataclasses.asdict(cfg).items() if k in names})


def _result_msg(out: TrialOutcome) -> TrialResult:
    msg = TrialResult()
    msg.trial = out.trial
    msg.kind = out.kind
    msg.start = s_to_stamp(out.start_s)
    msg.end = s_to_stamp(out.end_s)
    msg.rmse = [float(v) for v in out.rmse]
    msg.rmse_mean = out.rmse_mean
    msg.dataset_size = out.dataset_size
    msg.train_loss = out.train_loss
    msg.train_seconds = out.train_seconds
    msg.feedback = out.feedback
    msg.recoveries = out.recoveries
    msg.recovery_seconds = float(out.recovery_s)
    msg.context = int(out.context)
    return msg


def _executor():
    from g2p_common.executor import SlicedEventsExecutor

    return SlicedEventsExecutor()


def main(args: list[str] | None = None) -> int:
    return run_node(LearnerNode, args, executor_factory=_executor)


if __name__ == "__main__":
    rclpy_args = sys.argv
    sys.exit(main(rclpy_args))
