"""The drivers' shared ROS front (g2p_common.driver_front) in isolation, over a small in-test backend.

The pure parts (staleness, the watchdog) with plain pytest; the endpoints against a real rclpy
node in the test's own ROS domain, with tests/rosnode.py's TestNode on the other side.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from g2p_common.driver_front import CommandWatchdog, is_stale

MS = 1_000_000  # ns


# --- pure --------------------------------------------------------------------------------------
@pytest.mark.parametrize("stamp_ns, now_ns, stale", [
    (0, 10_000 * MS, False),            # unstamped: never stale
    (1000 * MS, 1100 * MS, False),       # exactly the allowed age
    (1000 * MS, 1100 * MS + 1, True),    # one ns more
    (2000 * MS, 1000 * MS, False),       # from the future: not stale (the caller decides)
])
def test_a_command_is_stale_only_when_stamped_and_older_than_the_limit(stamp_ns, now_ns, stale):
    assert is_stale(stamp_ns, now_ns, 100 * MS) is stale


def test_watchdog_trips_once_per_silence_and_only_after_a_good_command():
    wd = CommandWatchdog(100 * MS)
    assert not wd.expired(10_000 * MS), "never driven: nothing to stop"
    wd.feed(1000 * MS)
    assert wd.driven
    assert not wd.expired(1099 * MS)
    assert wd.expired(1100 * MS), "trips at exactly the timeout"
    assert not wd.driven and not wd.expired(1200 * MS), "one trip per silence"
    assert wd.last_good_ns == 1000 * MS, "the silence is measured from the last good command"
    wd.feed(2000 * MS)
    assert wd.expired(2150 * MS)


def test_watchdog_disarmed_by_a_reset_and_timeout_changed_at_run_time():
    wd = CommandWatchdog(100 * MS)
    wd.feed(1000 * MS)
    wd.disarm(1050 * MS)
    assert not wd.driven and not wd.expired(5000 * MS)
    wd.feed(6000 * MS)
    wd.timeout_ns = 10 * MS
    assert wd.expired(6010 * MS)


# --- over ROS ------------------------------------------------------------------------------------
class FakeBackend:
    """A robot that records what the front hands it; stale beyond 100 ms of its clock."""

    def __init__(self) -> None:
        self.front = None
        self.now_ns = 10_000 * MS
        self.applied: list[tuple[int, list[float]]] = []
        self.rejected: list[str] = []
        self.paused = False
        self.calls: list[str] = []

    def command(self, stamp_ns: int, voltage: np.ndarray) -> None:
        if is_stale(stamp_ns, self.now_ns, 100 * MS):
            self.front.refuse("stale_commands")
            return
        self.front.good_command()
        self.applied.append((stamp_ns, list(voltage)))

    def command_rejected(self, msg, exc) -> None:
        self.rejected.append(str(exc))

    def reset(self) -> tuple[bool, str]:
        self.calls.append("reset")
        return True, "reset done"

    def pause(self, paused: bool) -> tuple[bool, str]:
        self.calls.append(f"pause {paused}")
        self.paused = paused
        return True, "paused" if paused else "running"

    def step(self) -> tuple[bool, str]:
        self.calls.append("step")
        return (True, "stepped") if self.paused else (False, "not paused")


class FrontNode:
    """A node owning a DriverFront over a FakeBackend, spun in a thread on its own context."""

    def __init__(self, separate_services: bool = False) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from g2p_common.driver_front import DriverFront
        from g2p_common.executor import spin_once_guarded

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("front_under_test", context=self.context)
        self.srv_node = Node("front_services", context=self.context) if separate_services else None
        self.backend = FakeBackend()
        self.front = DriverFront(self.node, self.backend, ("commands", "rejected_commands", "stale_commands"),
                                 service_node=self.srv_node)
        self.backend.front = self.front
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        if self.srv_node is not None:
            self.executor.add_node(self.srv_node)
        self._running = True

        def spin() -> None:
            while self._running and self.context.ok():
                spin_once_guarded(self.executor, 0.05)

        self._thread = threading.Thread(target=spin, daemon=True)
        self._thread.start()

    def close(self) -> None:
        import rclpy

        self._running = False
        self._thread.join(5)
        if self.srv_node is not None:
            self.srv_node.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def front(ros_domain):
    fn = FrontNode()
    yield fn
    fn.close()


@pytest.fixture
def probe(ros_domain):
    from rosnode import TestNode

    with TestNode("front_probe") as tn:
        yield tn


def _wait(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _command(stamp_ns: int, voltage):
    from g2p_common.timeutil import ns_to_stamp
    from g2p_msgs.msg import MotorCommand

    msg = MotorCommand()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.voltage = [float(v) for v in voltage]
    return msg


@pytest.mark.ros
def test_commands_are_checked_before_the_backend_sees_them(front, probe):
    from g2p_common import qos
    from g2p_msgs.msg import MotorCommand

    pub = probe.node.create_publisher(MotorCommand, "/quad/motor_command", qos.CONTROL)
    _wait(lambda: pub.get_subscription_count() > 0)
    now = front.backend.now_ns
    pub.publish(_command(now, [1.0] * 12))                    # good
    pub.publish(_command(now, [1.0] * 11))                    # wrong length
    pub.publish(_command(now, [math.nan] + [0.0] * 11))       # NaN
    pub.publish(_command(now, [math.inf] + [0.0] * 11))       # inf
    pub.publish(_command(now - 500 * MS, [2.0] * 12))         # stale
    _wait(lambda: len(front.backend.rejected) == 3 and front.front.counts["stale_commands"] == 1)
    counters = front.front.counters()
    assert counters == {"commands": 0, "rejected_commands": 3, "stale_commands": 1, "refused_since_good": 4}
    assert front.backend.applied == [(now, [1.0] * 12)], "only the good command reaches the robot"
    pub.publish(_command(0, [3.0] * 12))                      # unstamped: taken
    _wait(lambda: len(front.backend.applied) == 2)
    assert front.front.refused_since_good == 0, "a good command starts the refusal count again"


@pytest.mark.ros
def test_state_goes_out_tendons_then_joints_with_the_given_stamp(front, probe):
    from sensor_msgs.msg import JointState

    from g2p_common import qos
    from g2p_common.names import JOINT_NAMES, TENDON_NAMES
    from g2p_common.robot import RobotState
    from g2p_common.timeutil import stamp_to_ns
    from g2p_msgs.msg import TendonState

    got: dict[str, object] = {}

    def keep(kind):
        def cb(msg):
            got[kind] = msg
        return cb

    probe.node.create_subscription(TendonState, "/quad/tendon_state", keep("tendon"), qos.CONTROL)
    probe.node.create_subscription(JointState, "/quad/joint_states", keep("joints"), qos.CONTROL)
    _wait(lambda: front.front.pub_joints.get_subscription_count() > 0
          and front.front.pub_tendon.get_subscription_count() > 0)
    # The order of publishing (what the tension controller relies on: a tick's tensions before the
    # joint states the learner answers). The order in which one subscriber's executor then takes
    # two topics that are both ready is its own, so it is not what is checked.
    published: list[str] = []
    for kind, pub in (("tendon", front.front.pub_tendon), ("joints", front.front.pub_joints)):
        real = pub.publish
        pub.publish = lambda msg, kind=kind, real=real: (published.append(kind), real(msg))
    state = RobotState(time_s=1.5, position=np.arange(8) * 0.1, velocity=np.zeros(8), effort=np.zeros(8),
                       tension=np.full(12, 2.0), command=np.full(12, 0.5))
    front.front.publish_state(state, 1_500 * MS)
    assert published == ["tendon", "joints"]
    _wait(lambda: len(got) == 2)
    assert list(got["joints"].name) == list(JOINT_NAMES) and list(got["tendon"].names) == list(TENDON_NAMES)
    assert stamp_to_ns(got["joints"].header.stamp) == stamp_to_ns(got["tendon"].header.stamp) == 1_500 * MS
    np.testing.assert_allclose(got["joints"].position, state.position)
    np.testing.assert_allclose(got["tendon"].tension, state.tension)


@pytest.mark.ros
def test_diagnostics_carry_the_counters_then_the_drivers_values(front, probe):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from g2p_common import qos

    got: list = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", got.append, qos.EVENTS)
    _wait(lambda: front.front.pub_diag.get_subscription_count() > 0)
    front.front.refuse("stale_commands")
    front.front.publish_diagnostics(DiagnosticStatus(name="fake"), {"sim_time_s": "1.000"}, 2_000 * MS)
    _wait(lambda: got)
    values = {kv.key: kv.value for kv in got[0].status[0].values}
    assert values == {"commands": "0", "rejected_commands": "0", "stale_commands": "1",
                      "refused_since_good": "1", "sim_time_s": "1.000"}
    assert got[0].header.stamp.sec == 2


@pytest.mark.ros
@pytest.mark.parametrize("separate_services", [False, True])
def test_reset_pause_and_step_are_answered_by_the_backend(ros_domain, probe, separate_services):
    from std_srvs.srv import SetBool, Trigger

    fn = FrontNode(separate_services)
    try:
        step = probe.call(Trigger, "/quad/step", Trigger.Request(), 10)
        assert (step.success, step.message) == (False, "not paused")
        pause = probe.call(SetBool, "/quad/pause", SetBool.Request(data=True), 10)
        assert (pause.success, pause.message) == (True, "paused")
        step = probe.call(Trigger, "/quad/step", Trigger.Request(), 10)
        assert (step.success, step.message) == (True, "stepped")
        reset = probe.call(Trigger, "/quad/reset", Trigger.Request(), 10)
        assert (reset.success, reset.message) == (True, "reset done")
        assert fn.backend.calls == ["step", "pause True", "step", "reset"]
    finally:
        fn.close()
