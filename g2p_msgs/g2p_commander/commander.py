"""The :class:`Commander`: drive a running G2P graph from Python, as nav2_simple_commander does nav2.

One node (``g2p_commander``) on its own rclpy context, spun in a background
thread; every method blocks until its answer has come (or its timeout has passed) and
returns a typed result (:mod:`g2p_commander.results`). Jobs go over the learner's actions
(``/g2p/babbling``, ``/g2p/refinement``: feedback and cancel); a learner without them is
driven over its services (``/g2p/babble``, ``/g2p/refine``: no feedback, no cancel).

    from g2p_commander import Commander

    with Commander() as cmd:
        cmd.wait_ready(timeout_s=60)
        cmd.babble(60.0, seed=1)
        result = cmd.refine(2, trial_duration_s=10.0, on_feedback=print)
        print(result.table())

Errors: a goal the learner rejects, a job that ends without success, a parameter value a
node refuses raise :class:`RefusedError` carrying the node's message (for a rejected goal the
reason the learner logged, read from ``/rosout``); anything that does not appear or answer in
time raises :class:`CommanderTimeoutError`; an exception in ``on_feedback`` or Ctrl-C while a job
runs cancels the job (the learner keeps what it learned) and is raised on.
"""
from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import rclpy
from action_msgs.msg import GoalStatus
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.action import ActionClient
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from g2p_commander.errors import CommanderError, CommanderTimeoutError, RefusedError
from g2p_commander.results import (
    BabbleResult,
    Feedback,
    RefineResult,
    babble_result,
    feedback_from_msg,
    refine_result,
)
from g2p_msgs.action import Babbling, Refinement
from g2p_msgs.srv import Babble, Refine

BABBLING_ACTION, REFINEMENT_ACTION = "/g2p/babbling", "/g2p/refinement"
BABBLE_SERVICE, REFINE_SERVICE, RESET_SERVICE = "/g2p/babble", "/g2p/refine", "/quad/reset"

PLANT_PARAMETERS = ("mass_scale", "damping_scale", "friction_scale", "motor_strength", "command_delay")
"""sim_driver parameters :meth:`Commander.set_plant` sets (the run-time plant changes of docs/interfaces.md)."""
TASK_PARAMETERS = ("task", "period", "amplitude", "offset", "phase_lag", "features")
"""trajectory_generator parameters :meth:`Commander.set_task` sets."""

CALL_TIMEOUT_S = 10.0
"""Default wall-time bound on a short request (a parameter, a reset, a goal's acceptance)."""
DISCOVERY_TIMEOUT_S = 10.0
"""Default wall-time bound on finding the learner when a job is asked for without wait_ready."""
SERVER_GONE_S = 5.0
"""A job's server gone from the graph this long (wall s) is taken as dead."""
ACTION_GRACE_S = 3.0
"""A learner whose services, not its actions, have been discovered this long is driven over them."""
REJECTION_LOG_WAIT_S = 2.0
"""How long to wait for the learner's log line that says why it rejected a goal."""
REJECTED_MARK = " goal rejected: "


class Commander:
    """A client of the running graph: the learner's jobs, the plant, the task, the reset.

    Args:
        node_name: name of the commander's node.
        sim_driver: full name of the sim driver node (for :meth:`set_plant`).
        trajectory_generator: full name of the trajectory generator node (for :meth:`set_task`).
        learner: full name of the learner node (for its ``seed`` when a babble gives none).
        args: ROS arguments for the commander's context (``["--ros-args", ...]``), if any.
    """

    def __init__(self, node_name: str = "g2p_commander", *, sim_driver: str = "/sim_driver",
                 trajectory_generator: str = "/trajectory_generator", learner: str = "/learner",
                 args: Sequence[str] | None = None) -> None:
        self._nodes = {"sim_driver": sim_driver, "trajectory_generator": trajectory_generator, "learner": learner}
        self._context = Context()
        rclpy.init(args=list(args) if args is not None else None, context=self._context,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = Node(node_name, context=self._context, start_parameter_services=False,
                             enable_rosout=False)
            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(self.node)
        except BaseException:
            rclpy.try_shutdown(context=self._context)
            raise
        self._babbling = ActionClient(self.node, Babbling, BABBLING_ACTION)
        self._refinement = ActionClient(self.node, Refinement, REFINEMENT_ACTION)
        self._babble_srv = self.node.create_client(Babble, BABBLE_SERVICE)
        self._refine_srv = self.node.create_client(Refine, REFINE_SERVICE)
        self._reset_srv = self.node.create_client(Trigger, RESET_SERVICE)
        self._param_clients: dict[tuple[str, str], Any] = {}
        self._rejections: deque[tuple[float, str]] = deque(maxlen=50)
        self.node.create_subscription(Log, "/rosout", self._on_log,
                                      QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self._services_since: float | None = None
        self._lock = threading.Lock()
        self._active: Any = None
        self.feedback: Feedback | None = None
        """The last feedback of the job under way (or of the last job)."""
        self._running = True
        self._thread = threading.Thread(target=self._spin, name="g2p_commander_spin", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ lifetime
    def _spin(self) -> None:
        while self._running and self._context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context went down under the executor: the loop ends
                if self._running and self._context.ok():
                    raise

    def close(self) -> None:
        """Stop the node; a job under way is cancelled first (the learner keeps what it learned)."""
        if not self._running:
            return
        try:
            self.cancel()
        finally:
            self._running = False
            self._thread.join(5.0)
            self._executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            rclpy.try_shutdown(context=self._context)

    def __enter__(self) -> Commander:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ readiness
    def wait_ready(self, timeout_s: float = 60.0) -> Commander:
        """Wait until the learner's job endpoints (actions, or else services) are discovered.

        Raises:
            CommanderTimeoutError: if they are not there within ``timeout_s`` wall seconds.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._job_path() is not None:
                return self
            time.sleep(0.05)
        raise CommanderTimeoutError(
            f"the learner's jobs ({BABBLING_ACTION} and {REFINEMENT_ACTION}, or {BABBLE_SERVICE} and "
            f"{REFINE_SERVICE}) did not appear within {timeout_s:g} s: is the learner running, on this "
            "ROS_DOMAIN_ID?")

    def _job_path(self) -> str | None:
        """``action``, ``service`` (services only, for ACTION_GRACE_S already) or None (not yet)."""
        if self._babbling.server_is_ready() and self._refinement.server_is_ready():
            return "action"
        if not (self._babble_srv.service_is_ready() and self._refine_srv.service_is_ready()):
            self._services_since = None
            return None
        # The learner's services are often discovered a moment before its actions.
        now = time.monotonic()
        if self._services_since is None:
            self._services_since = now
        return "service" if now - self._services_since >= ACTION_GRACE_S else None

    def _wait_job_path(self) -> str:
        path = self._job_path()
        if path is None:
            self.wait_ready(DISCOVERY_TIMEOUT_S + ACTION_GRACE_S)
            path = self._job_path()
        assert path is not None
        return path

    # ------------------------------------------------------------------ jobs
    def babble(self, duration_s: float, seed: int | None = None, *,
               on_feedback: Callable[[Feedback], Any] | None = None, timeout_s: float | None = None) -> BabbleResult:
        """Babble for ``duration_s`` seconds of robot time, then train the maps.

        Args:
            duration_s: robot seconds of motor babbling.
            seed: the babbling's seed; None takes the learner's own ``seed`` parameter.
            on_feedback: called with a :class:`Feedback` as the job goes (in this thread).
            timeout_s: wall-time bound on the whole job (None: none); on expiry the job is cancelled.

        Returns:
            the samples recorded, the training loss, the learner's message; ``cancelled`` if
            :meth:`cancel` stopped it (``trained`` then says whether it was kept).

        Raises:
            RefusedError: the learner rejected the goal or the job failed (its message).
            CommanderTimeoutError: the learner did not appear or the job outlasted ``timeout_s``.
        """
        if not (isinstance(duration_s, int | float) and math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration_s must be a number > 0 (robot seconds), got {duration_s!r}")
        if seed is None:
            seed = int(self.get_parameter(self._nodes["learner"], "seed"))
        if not 0 <= int(seed) < 2**32:
            raise ValueError(f"seed must be in 0..2^32-1, got {seed}")
        if self._wait_job_path() == "action":
            goal = Babbling.Goal(duration=float(duration_s), seed=int(seed))
            msg, cancelled = self._run_goal(self._babbling, BABBLING_ACTION, goal, on_feedback, timeout_s)
            return babble_result(msg, cancelled=cancelled)
        response = self._call_job(self._babble_srv, BABBLE_SERVICE,
                                  Babble.Request(duration=float(duration_s), seed=int(seed)), timeout_s)
        return babble_result(response)

    def refine(self, trials: int, trial_duration_s: float | None = None,
               on_feedback: Callable[[Feedback], Any] | None = None, *,
               timeout_s: float | None = None) -> RefineResult:
        """Run ``trials`` refinement trials of the current task, retraining after each.

        Args:
            trials: number of trials (>= 1).
            trial_duration_s: robot seconds per trial; None: the learner's ``trial_duration``.
            on_feedback: called with a :class:`Feedback` as the job goes (in this thread).
            timeout_s: wall-time bound on the whole job (None: none); on expiry the job is cancelled.

        Returns:
            one :class:`~g2p_commander.results.Trial` per completed trial (per-joint RMSE,
            data-set size, training time); ``cancelled`` if :meth:`cancel` stopped it.

        Raises:
            RefusedError: the learner rejected the goal or the job failed (its message).
            CommanderTimeoutError: the learner did not appear or the job outlasted ``timeout_s``.
        """
        if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
            raise ValueError(f"trials must be a whole number >= 1, got {trials!r}")
        duration = 0.0 if trial_duration_s is None else float(trial_duration_s)
        if trial_duration_s is not None and not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"trial_duration_s must be > 0 (robot seconds) or None, got {trial_duration_s!r}")
        if self._wait_job_path() == "action":
            goal = Refinement.Goal(trials=trials, trial_duration=duration)
            msg, cancelled = self._run_goal(self._refinement, REFINEMENT_ACTION, goal, on_feedback, timeout_s)
            return refine_result(msg, trials, cancelled=cancelled)
        response = self._call_job(self._refine_srv, REFINE_SERVICE,
                                  Refine.Request(trials=trials, trial_duration=duration), timeout_s)
        return refine_result(response, trials)

    def cancel(self, timeout_s: float = CALL_TIMEOUT_S) -> bool:
        """Cancel the job under way (from ``on_feedback`` or another thread).

        The learner stops at its next tick and keeps what it learned; the blocked
        :meth:`babble` or :meth:`refine` then returns with ``cancelled`` set.

        Returns:
            True if a job was under way and the learner took the cancel.
        """
        with self._lock:
            handle = self._active
        if handle is None:
            return False
        response = self._wait(handle.cancel_goal_async(), timeout_s, "the learner to take the cancel")
        return len(response.goals_canceling) > 0

    def _run_goal(self, client: ActionClient, action: str, goal: Any,
                  on_feedback: Callable[[Feedback], Any] | None, timeout_s: float | None) -> tuple[Any, bool]:
        feedback: queue.Queue = queue.Queue()
        sent = time.monotonic()
        handle = self._wait(client.send_goal_async(goal, feedback_callback=lambda m: feedback.put(m.feedback)),
                            CALL_TIMEOUT_S, f"{action} to answer the goal")
        if not handle.accepted:
            reason = self._rejection_reason(action, sent)
            raise RefusedError(f"{action} rejected the goal: {reason}", reason)
        with self._lock:
            self._active = handle
        done = handle.get_result_async()
        deadline = None if timeout_s is None else sent + timeout_s
        gone_since: float | None = None
        try:
            while True:
                try:
                    msg = feedback.get(timeout=0.05)
                except queue.Empty:
                    msg = None
                if msg is not None:
                    self.feedback = feedback_from_msg(msg)
                    if on_feedback is not None:
                        on_feedback(self.feedback)
                # The deadline and the server are checked on every turn: feedback that keeps
                # coming must not starve them. The job ends once its feedback is all handed on.
                if done.done() and feedback.empty():
                    break
                now = time.monotonic()
                if deadline is not None and now > deadline:
                    raise CommanderTimeoutError(
                        f"{action} did not finish within {timeout_s:g} s (wall); it was cancelled")
                if client.server_is_ready():
                    gone_since = None
                elif gone_since is None:
                    gone_since = now
                elif now - gone_since > SERVER_GONE_S:
                    raise CommanderError(f"the server of {action} went away while the job ran (did the learner "
                                         "exit? see its log)")
        except BaseException:
            # Ctrl-C, a failing on_feedback or a timeout: stop the job, the learner keeps what it learned.
            if not done.done() and self._context.ok():
                try:
                    handle.cancel_goal_async()
                    self._wait(done, CALL_TIMEOUT_S, f"{action} to stop")
                except CommanderError:
                    pass  # raising the original error matters more
            raise
        finally:
            with self._lock:
                self._active = None
        response = done.result()
        result = response.result
        if response.status == GoalStatus.STATUS_CANCELED:
            return result, True
        if response.status != GoalStatus.STATUS_SUCCEEDED or not result.success:
            raise RefusedError(f"{action} failed: {result.message}", result.message)
        return result, False

    def _call_job(self, client: Any, service: str, request: Any, timeout_s: float | None) -> Any:
        response = self._call(client, service, request, timeout_s, server_gone_s=SERVER_GONE_S)
        if not response.success:
            raise RefusedError(f"{service} refused: {response.message}", response.message)
        return response

    # ------------------------------------------------------------------ plant, task, reset
    def set_plant(self, **params: Any) -> None:
        """Set sim_driver's plant parameters at run time (one atomic change).

        Args:
            params: any of ``mass_scale``, ``damping_scale``, ``friction_scale`` (factors),
                ``motor_strength`` (12 factors, tendon order of docs/interfaces.md), ``command_delay`` (s).

        Raises:
            ValueError: an unknown name or a value of the wrong kind (nothing is sent).
            RefusedError: the driver refused the values (its reason).
        """
        self._set_parameters("sim_driver", PLANT_PARAMETERS, params)

    def set_task(self, **params: Any) -> None:
        """Set trajectory_generator's task parameters at run time (one atomic change).

        Args:
            params: any of ``task`` (``trot`` or ``orbit``), ``period`` (s), ``amplitude`` and
                ``offset`` ([hip, knee], rad), ``phase_lag`` (rad), ``features`` (10 floats).

        Raises:
            ValueError: an unknown name or a value of the wrong kind (nothing is sent).
            RefusedError: the generator refused the values (its reason).
        """
        self._set_parameters("trajectory_generator", TASK_PARAMETERS, params)

    def reset(self, timeout_s: float = CALL_TIMEOUT_S) -> str:
        """Put the robot back in its initial state (``/quad/reset``); returns the driver's message.

        Raises:
            RefusedError: the driver answered success=false.
            CommanderTimeoutError: no driver answered within ``timeout_s``.
        """
        response = self._call(self._reset_srv, RESET_SERVICE, Trigger.Request(), timeout_s)
        if not response.success:
            raise RefusedError(f"{RESET_SERVICE} refused: {response.message}", response.message)
        return str(response.message)

    def get_parameter(self, node: str, name: str, timeout_s: float = CALL_TIMEOUT_S) -> Any:
        """The value of parameter ``name`` of ``node`` (a full node name such as ``/sim_driver``).

        Raises:
            RefusedError: the node has no such parameter.
            CommanderTimeoutError: the node did not answer within ``timeout_s``.
        """
        client = self._param_client(node, GetParameters, "get_parameters")
        response = self._call(client, f"{node}/get_parameters", GetParameters.Request(names=[name]), timeout_s)
        value = response.values[0] if response.values else None
        if value is None or value.type == ParameterType.PARAMETER_NOT_SET:
            raise RefusedError(f"{node} has no parameter {name}")
        return _from_parameter_value(value)

    def _set_parameters(self, role: str, allowed: Sequence[str], params: Mapping[str, Any]) -> None:
        node = self._nodes[role]
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise ValueError(f"{role} has no settable parameter(s) {unknown}; use {list(allowed)}")
        if not params:
            raise ValueError(f"name at least one of {list(allowed)}")
        msgs = [Parameter(name=name, value=_to_parameter_value(name, value)) for name, value in params.items()]
        client = self._param_client(node, SetParametersAtomically, "set_parameters_atomically")
        response = self._call(client, f"{node}/set_parameters_atomically",
                              SetParametersAtomically.Request(parameters=msgs), CALL_TIMEOUT_S)
        if not response.result.successful:
            raise RefusedError(f"{node} refused {dict(params)}: {response.result.reason}", response.result.reason)

    def _param_client(self, node: str, srv_type: Any, suffix: str) -> Any:
        key = (node, suffix)
        if key not in self._param_clients:
            self._param_clients[key] = self.node.create_client(srv_type, f"{node.rstrip('/')}/{suffix}")
        return self._param_clients[key]

    # ------------------------------------------------------------------ plumbing
    def _call(self, client: Any, name: str, request: Any, timeout_s: float | None,
              server_gone_s: float | None = None) -> Any:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        find_until = time.monotonic() + (DISCOVERY_TIMEOUT_S if timeout_s is None else timeout_s)
        while not client.service_is_ready():
            if time.monotonic() > find_until:
                raise CommanderTimeoutError(f"{name} did not appear: is its node running, on this ROS_DOMAIN_ID?")
            time.sleep(0.05)
        future = client.call_async(request)
        gone_since: float | None = None
        while not future.done():
            now = time.monotonic()
            if deadline is not None and now > deadline:
                client.remove_pending_request(future)
                raise CommanderTimeoutError(f"{name} did not answer within {timeout_s:g} s")
            if server_gone_s is not None:
                if client.service_is_ready():
                    gone_since = None
                elif gone_since is None:
                    gone_since = now
                elif now - gone_since > server_gone_s:
                    raise CommanderError(f"the server of {name} went away before answering (see its log)")
            time.sleep(0.02)
        return self._result(future, name)

    def _wait(self, future: Any, timeout_s: float, what: str) -> Any:
        event = threading.Event()
        future.add_done_callback(lambda _: event.set())
        if not event.wait(timeout_s):
            raise CommanderTimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
        return self._result(future, what)

    @staticmethod
    def _result(future: Any, what: str) -> Any:
        exc = future.exception()
        if exc is not None:
            raise CommanderError(f"{what} failed: {exc!r}")
        return future.result()

    def _on_log(self, msg: Log) -> None:
        if REJECTED_MARK in msg.msg:
            self._rejections.append((time.monotonic(), msg.msg))

    def _rejection_reason(self, action: str, since: float) -> str:
        deadline = time.monotonic() + REJECTION_LOG_WAIT_S
        prefix = action + REJECTED_MARK
        while True:
            for at, text in reversed(self._rejections):
                if at >= since - 0.5 and prefix in text:
                    return text.split(prefix, 1)[1]
            if time.monotonic() > deadline:
                return "no reason logged (see the learner's log)"
            time.sleep(0.02)


def _to_parameter_value(name: str, value: Any) -> ParameterValue:
    """A parameter value for the G2P nodes' parameters: numbers as doubles, lists as double arrays."""
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    if isinstance(value, int | float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    try:
        floats = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ValueError(f"{name} takes a number, a string or a list of numbers, got {value!r}") from None
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=floats)


def _from_parameter_value(value: ParameterValue) -> Any:
    field_by_type = {
        ParameterType.PARAMETER_BOOL: "bool_value", ParameterType.PARAMETER_INTEGER: "integer_value",
        ParameterType.PARAMETER_DOUBLE: "double_value", ParameterType.PARAMETER_STRING: "string_value",
        ParameterType.PARAMETER_BYTE_ARRAY: "byte_array_value",
        ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
        ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
        ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
        ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
    }
    got = getattr(value, field_by_type[value.type])
    return list(got) if value.type >= ParameterType.PARAMETER_BYTE_ARRAY else got
