"""The ``learner`` node: G2P babbling, per-leg inverse maps and refinement trials over ROS.

Wiring only; the learning lives in :mod:`g2p_learner.session` (and the modules it uses).

- Each ``/quad/joint_states`` message is one control tick: the node answers it with exactly
  one ``/quad/activation`` stamped with the joint state's stamp (IDLE and zero activation
  between phases, so the lockstep graph keeps running), and during a trial also one
  ``/g2p/desired`` with the task's kinematics at that stamp.
- ``/trajectory/cycle`` (latched) gives the task; trials follow the cycle received last
  (sampled with ``g2p_common.cycle.CycleSampler``).
- Jobs: the services ``/g2p/babble`` (g2p_msgs/srv/Babble) and ``/g2p/refine``
  (g2p_msgs/srv/Refine), and beside them the actions ``/g2p/babbling``
  (g2p_msgs/action/Babbling) and ``/g2p/refinement`` (g2p_msgs/action/Refinement), which do
  the same learning with feedback (phase, robot time done and left, trial k of N, last RMSE,
  a wall-time estimate) and cancel. They are served by a second node of this process
  (``learner_services``) on a multi-threaded executor in its own thread: a job arms a phase,
  waits while the ticks run it, then trains the maps in that thread, so ticks are answered
  (IDLE) during training. Each trial's result goes to ``/g2p/trial_result``; a checkpoint
  (maps, data set, progress) is written after babbling and after every trial when
  ``checkpoint_dir`` is set.
- One job at a time (:mod:`g2p_learner.jobs`): a babble or refine call, or a goal, while
  another job runs is refused at once (a call gets ``success=false`` and a message such as
  ``busy: refine running (service /g2p/refine), trial 3 of 15, 41.2 s of 300 s robot time``;
  a goal is rejected and the reason logged). Bad goals (a duration not > 0 or absurd, no
  trials, too many) are rejected the same way.
- A job stops at the next tick when its action goal is cancelled, when every client of its
  service (or action) that was in the graph when it came has left (the caller exited, or was
  killed and DDS dropped it: after the participant's lease, 20 s with Fast DDS's defaults),
  when the graph stops ticking (``stall_timeout``) or when the node shuts down. The legs go
  to rest (IDLE, zero activation), and what was learned is kept: a babbling run stopped after
  at least ``jobs.MIN_KEPT_BABBLE_S`` of robot time is trained on what it recorded (not at
  shutdown), a trial stopped half-way is dropped, completed trials stay, and the trial count
  goes on from them. The log says ``babble: ok|refused|stopped: ...`` and ``refine: ...``.
- All durations are robot time, from the joint-state stamps. Wall time serves only to notice
  a graph that stopped ticking (``stall_timeout``).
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
- SIGINT or SIGTERM, also while a job runs: the job stops, a training under way is let
  finish (its checkpoint is written), and the process exits with status 0; lines logged after
  rclpy's context has shut down go to stderr instead of ``/rosout``.

Parameters: every field of :class:`g2p_learner.session.LearnerConfig`, plus
``stall_timeout`` (wall s without a tick before a running job gives up) and
``pause_while_training``.
"""
from __future__ import annotations

import dataclasses
import functools
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from g2p_common.cycle import CycleError, CycleSampler
from g2p_common.names import JOINT_NAMES, N_JOINTS
from g2p_common.node_main import run_node, spin_until_shutdown
from g2p_common.params import ParamBinder
from g2p_common.qos import CONTROL, EVENTS, LATCHED
from g2p_common.timeutil import s_to_stamp, stamp_to_ns
from g2p_common.validate import BadArrayError, finite_array
from g2p_learner.jobs import BABBLE_JOB, MIN_KEPT_BABBLE_S, REFINE_JOB, Job, JobBoard, check_babble, check_refine
from g2p_learner.session import (
    REFINE,
    LearnerConfig,
    LearnerSession,
    RequestError,
    TrialOutcome,
)
from g2p_msgs.action import Babbling, Refinement
from g2p_msgs.msg import Activation, QuadKinematics, TrialResult
from g2p_msgs.srv import Babble, Refine

BABBLE_SERVICE, REFINE_SERVICE = "/g2p/babble", "/g2p/refine"
BABBLING_ACTION, REFINEMENT_ACTION = "/g2p/babbling", "/g2p/refinement"
RCLError = _rclpy.RCLError
_WARN_THROTTLE_S = 2.0
_WAIT_S = 0.05  # wall s between a waiting job's looks at its stop conditions
_CALLER_CHECK_S = 0.5  # wall s between looks at the graph for a job's caller
_PROGRESS_S = 0.5  # wall s between an action's feedback messages during a phase
_CLOSE_WAIT_S = 60.0  # wall s a shutdown waits for a training under way
_SHUTDOWN = "the node is shutting down"
_SERVICE_THREADS = 4  # one runs the job; the others answer (and refuse) meanwhile
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # the node name rmw gives an endpoint whose node is not known yet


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
    """Ticks in, activations out; the babble and refine services and actions on a helper node."""

    def __init__(self, **kwargs) -> None:
        super().__init__("learner", **kwargs)
        self._params = ParamBinder(self, LearnerNodeConfig(), validate=_validate, on_change=self._on_change)
        cfg = self._params.config
        self.session = LearnerSession(_core_config(cfg), log=self._say)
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
        self._last_tick_s: float | None = None  # stamp of the latest tick (s of robot time)
        self._jobs = JobBoard(lambda: self._last_tick_s)
        self._watched: dict[int, tuple[str, dict[bytes, str]]] = {}  # job -> (service, its clients at start)
        self._goal_jobs: dict[str, Job] = {}  # kind -> the job of the accepted action goal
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
        # The jobs live on their own node and threads, so that a job may wait for minutes of
        # robot time while this node's executor keeps answering ticks, and a second request is
        # refused while the first runs (reentrant: each request on a thread of its own).
        # It stamps nothing and times its waits on the wall clock, so it keeps off /clock: a
        # subscriber there would take every tick's clock message for nothing.
        self._srv_node = Node("learner_services", context=self.context,
                              parameter_overrides=[Parameter("use_sim_time", value=False)])
        group = ReentrantCallbackGroup()
        self._srv_node.create_service(Babble, BABBLE_SERVICE, self._on_babble, callback_group=group)
        self._srv_node.create_service(Refine, REFINE_SERVICE, self._on_refine, callback_group=group)
        self._actions = [
            ActionServer(self._srv_node, Babbling, BABBLING_ACTION, self._execute_babbling, callback_group=group,
                         goal_callback=functools.partial(self._goal, BABBLE_JOB),
                         cancel_callback=functools.partial(self._cancel, BABBLE_JOB)),
            ActionServer(self._srv_node, Refinement, REFINEMENT_ACTION, self._execute_refinement,
                         callback_group=group, goal_callback=functools.partial(self._goal, REFINE_JOB),
                         cancel_callback=functools.partial(self._cancel, REFINE_JOB)),
        ]
        self._pause_client = self._srv_node.create_client(SetBool, "/quad/pause", callback_group=group)
        self._paused_sim = False  # this node paused the driver and has not resumed it yet
        self._pause_lock = threading.Lock()  # a phase's end and the pause it asks for, as one step
        self._srv_executor = MultiThreadedExecutor(num_threads=_SERVICE_THREADS, context=self.context)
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
        self._say("settings changed; they apply from the next phase")

    # ------------------------------------------------------------------ ticks
    def _on_joint_state(self, msg: JointState) -> None:
        self._last_tick_wall = time.monotonic()
        stamp = msg.header.stamp
        self._last_tick_s = stamp_to_ns(stamp) * 1e-9
        q = self._angles(msg)
        if q is None:
            act, mode, trial, desired = np.zeros(12), 0, 0, None
        else:
            with self._pause_lock:
                busy = self.session.busy
                act, mode, trial, desired = self.session.tick(self._last_tick_s, q)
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
                if not self.context.ok():
                    return  # shutting down: the driver no longer hears from this node
                try:
                    self._pause_client.call_async(SetBool.Request(data=False))
                except RCLError:
                    pass  # the context went down meanwhile

    # ------------------------------------------------------------------ logging
    def _say(self, text: str, level: str = "info") -> None:
        """Log through the node while its context is up; to stderr once it has shut down
        (rclpy's rosout publisher is gone then, and every line would add its own warning)."""
        if self.context.ok():
            # One call site per severity: rclpy refuses a site that changes its severity.
            logger = self.get_logger()
            if level == "error":
                logger.error(text)
            elif level == "warning":
                logger.warning(text)
            else:
                logger.info(text)
        else:
            print(f"[{level.upper()}] [learner]: {text}", file=sys.stderr, flush=True)

    # ------------------------------------------------------------------ jobs
    def _spin_services(self) -> None:
        spin_until_shutdown(self._srv_executor, self.context, self._say_error, self._srv_stop)

    def _say_error(self, text: str) -> None:
        self._say(text, "error")

    def _callers(self, service: str) -> dict[bytes, str]:
        """The clients of ``service`` in the graph now: request-writer GID -> node name."""
        try:
            infos = self._srv_node.get_publishers_info_by_topic(f"rq{service}Request", no_mangle=True)
        except RCLError:
            return {}  # the context is shutting down
        return {bytes(i.endpoint_gid): i.node_name for i in infos}

    def _start_job(self, job: Job, service: str) -> str | None:
        """Take the job slot for ``job`` (None) or say why not; the job then watches the
        clients of ``service`` that are in the graph now, the caller among them."""
        busy = self._jobs.take(job)
        if busy is None:
            self._watched[id(job)] = (service, self._callers(service))
        return busy

    def _end_job(self, job: Job) -> None:
        self._watched.pop(id(job), None)
        self._jobs.release(job)

    def _check_caller(self, job: Job) -> None:
        """Stop ``job`` if every client of its service that was there when it came has left
        the graph (its caller exited, or was killed and DDS has dropped it)."""
        service, callers = self._watched.get(id(job), ("", {}))
        if not service or not self.context.ok():
            return
        now = self._callers(service)
        if not callers:
            # The request came before the graph listed its client (discovery lags under load):
            # watch the clients listed now.
            self._watched[id(job)] = (service, now)
            return
        still = callers.keys() & now.keys()
        if not still:
            known = sorted(set(callers.values()) - {_UNKNOWN_NODE})
            who = f"node {', '.join(known)}" if known else "its node's name was not in the graph yet"
            job.request_stop(f"the caller left the graph ({who})")
            return
        # A client listed before its node's name reached the graph carries rmw's placeholder
        # name: take the real one once the graph has it.
        for gid in still:
            if callers[gid] == _UNKNOWN_NODE and now[gid] != _UNKNOWN_NODE:
                callers[gid] = now[gid]

    def _wait_phase(self, job: Job, phase) -> None:
        """Wait until the phase ends or the job is asked to stop (by a cancel, a caller that
        left, a graph that stopped ticking, or shutdown); a stopped phase is dropped from the
        session under the tick lock, so the next tick is answered IDLE. What the phase recorded
        stays in ``phase.log``."""
        last_check = last_progress = time.monotonic()
        while not phase.done.wait(_WAIT_S):
            now = time.monotonic()
            if not self.context.ok():
                job.request_stop("the node is shutting down")
            stalled = now - self._last_tick_wall
            if stalled > self._params.config.stall_timeout:
                job.request_stop(f"no /quad/joint_states for {stalled:.0f} s (wall): is the driver running?")
            if now - last_check >= _CALLER_CHECK_S:
                last_check = now
                self._check_caller(job)
            if job.stopping:
                with self._pause_lock:  # no tick is half-way through the phase meanwhile
                    self.session.abort(phase)
                    if phase.mode == REFINE:
                        self.session.release_hold()  # the legs go to rest: zero activation
                    elif self.context.ok() and job.stop_reason != _SHUTDOWN:
                        self._pause_sim()  # robot time stands still while the record trains
                return
            if now - last_progress >= _PROGRESS_S:
                last_progress = now
                job.progress()

    def _babble(self, job: Job, duration_s: float, seed: int) -> _Outcome:
        """Run a babbling job to its end (or its stop) and train; the shared core of
        /g2p/babble and /g2p/babbling."""
        res = _Outcome()
        try:
            phase = self.session.begin_babble(duration_s, seed)
        except RequestError as exc:
            res.message = str(exc)
            return res
        res.verdict = "stopped"
        job.running, job.stage = phase, "babbling"
        self._say(f"babbling for {duration_s:g} s (seed {seed}, {job.source})")
        job.progress()
        try:
            self._wait_phase(job, phase)
            recorded_s = float(phase.log.t_s[-1] - phase.log.t_s[0]) if len(phase.log) > 1 else 0.0
            job.running, job.robot_s_before = None, recorded_s if job.stopping else duration_s
            if job.stopping and (job.stop_reason == _SHUTDOWN or recorded_s < MIN_KEPT_BABBLE_S):
                res.message = (f"stopped after {recorded_s:.1f} s of {duration_s:g} s of babbling: "
                               f"{job.stop_reason}; the run was dropped (a stopped run is trained on from "
                               f"{MIN_KEPT_BABBLE_S:g} s on, and not at shutdown); what was learned before is kept")
                return res
            job.stage = "training"
            job.progress()
            out = self.session.finish_babble(phase, self._train_threads())
            self._checkpoint()
        except RequestError as exc:
            if job.stopping:
                res.message = (f"stopped after {job.robot_s_before:.1f} s of {duration_s:g} s of babbling: "
                               f"{job.stop_reason}; {exc}")
            else:
                res.verdict, res.message = "failed", str(exc)
            return res
        finally:
            self._resume_sim()
        res.trained, res.samples, res.train_loss = True, out.samples, out.train_loss
        # The message ends with the training time ("in 6.77 s"), which callers read.
        what = (f"{out.samples} pairs from {out.end_s - out.start_s:.1f} s of babbling; "
                f"command delay {self.session.delay_ticks} tick(s) beyond the reference; "
                f"data set {out.dataset_size}; training loss {out.train_loss:.5f} in {out.train_seconds:.2f} s")
        if job.stopping:
            res.message = (f"stopped after {out.end_s - out.start_s:.1f} s of {duration_s:g} s of babbling: "
                           f"{job.stop_reason}; trained on what was recorded: {what}")
        else:
            res.success, res.verdict, res.message = True, "ok", what
        return res

    def _refine(self, job: Job, trials: int, duration_s: float) -> _Outcome:
        """Run refinement trials, retraining after each, until done or stopped; the shared core
        of /g2p/refine and /g2p/refinement. A stopped trial is dropped; completed ones stay."""
        res = _Outcome()
        problem = self._refine_problem()
        if problem:
            res.message = problem
            return res
        res.verdict = "stopped"
        try:
            for k in range(trials):
                if job.stopping:
                    break
                sampler, kind = self._sampler, self._task_kind
                job.trial, job.stage = k + 1, "trial"
                phase = self.session.begin_trial(duration_s, sampler.sample, kind, sampler.period_s)
                job.running = phase
                self._say(f"trial {k + 1}/{trials}: {duration_s:g} s of {kind or 'the task'} from the next tick "
                          f"({job.source})")
                self._resume_sim()  # paused after the previous phase: this trial starts at the next tick
                job.progress()
                self._wait_phase(job, phase)
                job.running = None
                if job.stopping:
                    break
                job.robot_s_before += duration_s
                job.stage = "training"
                job.progress()
                threads = self._train_threads()
                out = self.session.finish_trial(phase, threads=threads)
                self._checkpoint()
                msg = _result_msg(out)
                msg.header.stamp = s_to_stamp(out.end_s)
                if self.context.ok():
                    self._result_pub.publish(msg)
                res.results.append(msg)
                res.rmse_mean.append(out.rmse_mean)
                job.trials_completed, job.last_rmse_mean = k + 1, out.rmse_mean
                self._say(_trial_line(k + 1, trials, kind, out, threads, self.session.config))
        except RequestError as exc:
            job.request_stop(str(exc))
        finally:
            self.session.release_hold()  # between calls the legs get zero activation
            self._resume_sim()
        done = job.trials_completed
        if job.stopping:
            res.message = (f"stopped after {done} of {trials} trials: {job.stop_reason}; "
                           f"{'the completed trials are' if done else 'nothing more was'} kept; "
                           f"{self.session.trials_done} trial(s) so far")
        else:
            res.success, res.verdict = True, "ok"
            res.message = (f"{trials} trial(s); RMSE of the last {np.degrees(res.rmse_mean[-1]):.3f} deg; "
                           f"{self.session.trials_done} trial(s) so far")
        return res

    def _refine_problem(self) -> str | None:
        """Why refinement cannot start now (no maps, no task), or None."""
        if self.session.maps is None or not self.session.maps.trained:
            return "no inverse maps yet: call /g2p/babble first"
        if self._sampler is None:
            return "no task: nothing received on /trajectory/cycle; start the trajectory_generator"
        return None

    # ------------------------------------------------------------------ services
    def _on_babble(self, request: Babble.Request, response: Babble.Response) -> Babble.Response:
        try:
            duration_s = check_babble(request.duration)
        except RequestError as exc:
            return self._answer_babble(response, _Outcome(message=str(exc)))
        job = Job(BABBLE_JOB, f"service {BABBLE_SERVICE}", duration_s)
        busy = self._start_job(job, BABBLE_SERVICE)
        if busy:
            return self._answer_babble(response, _Outcome(message=busy))
        try:
            out = self._babble(job, duration_s, int(request.seed))
        finally:
            self._end_job(job)
        return self._answer_babble(response, out)

    def _answer_babble(self, response: Babble.Response, out: _Outcome) -> Babble.Response:
        self._say(out.log_line("babble"))
        response.success, response.message = out.success, out.message
        response.samples, response.train_loss = out.samples, out.train_loss
        return response

    def _on_refine(self, request: Refine.Request, response: Refine.Response) -> Refine.Response:
        try:
            trials, duration_s = check_refine(request.trials, request.trial_duration,
                                              self._params.config.trial_duration)
        except RequestError as exc:
            return self._answer_refine(response, _Outcome(message=str(exc)))
        job = Job(REFINE_JOB, f"service {REFINE_SERVICE}", trials * duration_s, trials)
        busy = self._start_job(job, REFINE_SERVICE)
        if busy:
            return self._answer_refine(response, _Outcome(message=busy))
        try:
            out = self._refine(job, trials, duration_s)
        finally:
            self._end_job(job)
        return self._answer_refine(response, out)

    def _answer_refine(self, response: Refine.Response, out: _Outcome) -> Refine.Response:
        self._say(out.log_line("refine"))
        response.success, response.message = out.success, out.message
        response.rmse_mean, response.results = out.rmse_mean, out.results
        return response

    # ------------------------------------------------------------------ actions
    def _goal(self, kind: str, goal) -> GoalResponse:
        """Accept a goal and take the job slot for it, or reject it and log why."""
        action = BABBLING_ACTION if kind == BABBLE_JOB else REFINEMENT_ACTION
        try:
            if kind == BABBLE_JOB:
                job = Job(kind, f"action {action}", check_babble(goal.duration))
            else:
                trials, duration_s = check_refine(goal.trials, goal.trial_duration,
                                                  self._params.config.trial_duration)
                problem = self._refine_problem()
                if problem:
                    raise RequestError(problem)
                job = Job(kind, f"action {action}", trials * duration_s, trials)
        except RequestError as exc:
            self._say(f"{action} goal rejected: {exc}", "warning")
            return GoalResponse.REJECT
        busy = self._start_job(job, f"{action}/_action/send_goal")
        if busy:
            self._say(f"{action} goal rejected: {busy}", "warning")
            return GoalResponse.REJECT
        self._goal_jobs[kind] = job
        return GoalResponse.ACCEPT

    def _cancel(self, kind: str, goal_handle: ServerGoalHandle) -> CancelResponse:
        job = self._goal_jobs.get(kind)
        if job is None:
            return CancelResponse.REJECT
        job.request_stop("cancelled")
        return CancelResponse.ACCEPT

    def _execute_babbling(self, goal_handle: ServerGoalHandle) -> Babbling.Result:
        job = self._goal_jobs[BABBLE_JOB]
        result = Babbling.Result()
        try:
            job.on_progress = lambda: self._feedback(goal_handle, _babbling_feedback(job, self._last_tick_s))
            out = self._babble(job, job.robot_s_total, int(goal_handle.request.seed))
            self._say(out.log_line(f"babble ({job.source})"))
            result.success, result.message = out.success, out.message
            result.samples, result.train_loss, result.trained = out.samples, out.train_loss, out.trained
            job.stage = "done"
            self._feedback(goal_handle, _babbling_feedback(job, self._last_tick_s))
        finally:
            self._goal_jobs.pop(BABBLE_JOB, None)
            self._end_job(job)
            self._close_goal(goal_handle, result.success)
        return result

    def _execute_refinement(self, goal_handle: ServerGoalHandle) -> Refinement.Result:
        job = self._goal_jobs[REFINE_JOB]
        result = Refinement.Result()
        try:
            job.on_progress = lambda: self._feedback(goal_handle, _refinement_feedback(job, self._last_tick_s))
            out = self._refine(job, job.trials, job.robot_s_total / job.trials)
            self._say(out.log_line(f"refine ({job.source})"))
            result.success, result.message = out.success, out.message
            result.rmse_mean, result.results = out.rmse_mean, out.results
            result.trials_completed = job.trials_completed
            job.stage = "done"
            self._feedback(goal_handle, _refinement_feedback(job, self._last_tick_s))
        finally:
            self._goal_jobs.pop(REFINE_JOB, None)
            self._end_job(job)
            self._close_goal(goal_handle, result.success)
        return result

    def _feedback(self, goal_handle: ServerGoalHandle, feedback) -> None:
        if not self.context.ok():
            return
        try:
            goal_handle.publish_feedback(feedback)
        except RCLError:
            pass  # the context went down meanwhile: no one is listening

    def _close_goal(self, goal_handle: ServerGoalHandle, ok: bool) -> None:
        """Put the goal in its final state: succeeded, canceled (a cancel asked for it) or aborted."""
        if not self.context.ok():
            return
        try:
            if ok:
                goal_handle.succeed()
            elif goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
        except RCLError:
            pass  # the context went down meanwhile

    # ------------------------------------------------------------------ persistence
    def _checkpoint(self) -> None:
        try:
            folder = self.session.save_checkpoint()
        except OSError as exc:
            self._say(f"checkpoint not written: {exc}; learning goes on in memory", "error")
            return
        if folder is not None:
            self._say(f"checkpoint written to {folder}")

    def close(self) -> None:
        """Stop the job under way and the service thread (called by run_node before the node is
        destroyed). A training under way is let finish, so that its checkpoint is written."""
        job = self._jobs.current
        if job is not None:
            job.request_stop(_SHUTDOWN)
            if job.stage == "training":
                self._say("waiting for the training under way to end")
            if not self._jobs.wait_idle(_CLOSE_WAIT_S):
                self._say(f"the {job.kind} job did not end within {_CLOSE_WAIT_S:g} s", "error")
        # The thread leaves its executor first (within one 0.1 s wait), then the executor is shut
        # down: shutting it down while the thread waits in it crashed the process once.
        self._srv_stop.set()
        self._srv_thread.join(timeout=2.0)
        self._srv_executor.shutdown(timeout_sec=1.0)
        self._srv_node.destroy_node()


@dataclass
class _Outcome:
    """What a babble or refine job gives back; ``verdict`` (for the log) is ok, refused (it never
    started), stopped (it started and was stopped early; the message then starts with
    "stopped after") or failed (it ran but could not learn from what it recorded)."""

    success: bool = False
    message: str = ""
    verdict: str = "refused"
    samples: int = 0
    train_loss: float = 0.0
    trained: bool = False
    rmse_mean: list[float] = field(default_factory=list)
    results: list[TrialResult] = field(default_factory=list)

    def log_line(self, what: str) -> str:
        """``babble: ok: ...``, ``refine: refused: ...``, ``refine: stopped after 2 of 5 trials: ...``."""
        return f"{what}: {self.message}" if self.verdict == "stopped" else f"{what}: {self.verdict}: {self.message}"


def _babbling_feedback(job: Job, now_s: float | None) -> Babbling.Feedback:
    done = job.robot_s_done(now_s)
    return Babbling.Feedback(phase=job.stage, robot_s_done=done, robot_s_left=job.robot_s_total - done,
                             wall_s_left=0.0 if job.stage == "done" else job.wall_s_left(now_s))


def _refinement_feedback(job: Job, now_s: float | None) -> Refinement.Feedback:
    done = job.robot_s_done(now_s)
    return Refinement.Feedback(phase=job.stage, trial=max(job.trial, 1), trials=job.trials,
                               last_rmse_mean=job.last_rmse_mean, robot_s_done=done,
                               robot_s_left=job.robot_s_total - done,
                               wall_s_left=0.0 if job.stage == "done" else job.wall_s_left(now_s))


def _trial_line(k: int, n: int, kind: str, out: TrialOutcome, threads: int, cfg: LearnerConfig) -> str:
    return (f"trial {k}/{n} (#{out.trial}, {kind}, feedback {'on' if out.feedback else 'off'}): "
            f"RMSE {np.degrees(out.rmse_mean):.3f} deg (worst joint {np.degrees(max(out.rmse)):.3f}), "
            f"data {out.dataset_size}, training {out.train_seconds:.2f} s "
            f"({threads or cfg.train_threads} thread(s)), loss {out.train_loss:.5f}"
            + (f", stuck-leg recoveries {out.recoveries} ({out.recovery_s:.1f} s)" if out.recoveries else "")
            + (f", answers held where they stopped growing {out.held}" if out.held else "")
            + (f", negative tensions lifted by co-contraction {out.lifted}" if out.lifted else "")
            + (f", plant condition {out.context}" if cfg.contexts else ""))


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
