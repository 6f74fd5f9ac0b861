"""The sim_driver node over real ROS 2: topics, lockstep, watchdog, bad input, parameters, services."""
from __future__ import annotations

import itertools
import math
import sys
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from conftest import wait_for
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from rosnode import TestNode
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from g2p_common.names import JOINT_NAMES, TENDON_NAMES
from g2p_common.timeutil import NS_PER_S, stamp_to_ns
from g2p_msgs.msg import MotorCommand, TendonState
from quad_sim_driver.commander_node import CommanderConfig, command_for

pytestmark = pytest.mark.ros

COLLECT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
TICK_NS = 10_000_000  # 100 Hz


def start_driver(procs, **params):
    args = [sys.executable, "-m", "quad_sim_driver.sim_driver_node", "--ros-args"]
    for key, value in params.items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, list | tuple):
            value = "[" + ",".join(str(v) for v in value) + "]"
        args += ["-p", f"{key}:={value}"]
    return procs.start(args, name="sim_driver")


Policy = Callable[[int], list[float] | None]


class Harness:
    """A test node that records the driver's output and may answer each tick with a command.

    ``policy(stamp_ns)`` returns the 12 voltages (or any list, to send a malformed one) for
    the tick stamped ``stamp_ns``, or None to stay silent.
    """

    def __init__(self, policy: Policy | None = None, command_publisher: bool = True) -> None:
        self.tn = TestNode("sim_test")
        self.lock = threading.Lock()
        self.joints: list[JointState] = []
        self.tendons: dict[int, TendonState] = {}
        self.clock_ns: list[int] = []
        self.diag: dict[str, str] = {}
        self.policy = policy
        node = self.tn.node
        self.pub = node.create_publisher(MotorCommand, "/quad/motor_command", COLLECT) if command_publisher else None
        node.create_subscription(TendonState, "/quad/tendon_state", self._on_tendon, COLLECT)
        node.create_subscription(Clock, "/clock", lambda m: self.clock_ns.append(stamp_to_ns(m.clock)), COLLECT)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        node.create_subscription(JointState, "/quad/joint_states", self._on_joints, COLLECT)

    def add_command_publisher(self) -> None:
        self.pub = self.tn.node.create_publisher(MotorCommand, "/quad/motor_command", COLLECT)

    def _on_tendon(self, msg: TendonState) -> None:
        with self.lock:
            self.tendons[stamp_to_ns(msg.header.stamp)] = msg

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "sim_driver":
                self.diag = {kv.key: kv.value for kv in status.values}

    def _on_joints(self, msg: JointState) -> None:
        with self.lock:
            self.joints.append(msg)
        if self.policy is None or self.pub is None:
            return
        voltage = self.policy(stamp_to_ns(msg.header.stamp))
        if voltage is not None:
            self.send(stamp_to_ns(msg.header.stamp), voltage)

    def send(self, stamp_ns: int, voltage: list[float]) -> None:
        cmd = MotorCommand()
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = divmod(stamp_ns, NS_PER_S)
        cmd.voltage = [float(v) for v in voltage]
        self.pub.publish(cmd)

    def stamps(self) -> list[int]:
        with self.lock:
            return [stamp_to_ns(m.header.stamp) for m in self.joints]

    def count(self) -> int:
        with self.lock:
            return len(self.joints)

    def counter(self, key: str) -> int:
        return int(self.diag.get(key, -1))

    def set_param(self, name: str, value) -> tuple[bool, str]:
        if isinstance(value, list):
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
        elif isinstance(value, int) and not isinstance(value, bool):
            pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
        req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
        res = self.tn.call(SetParameters, "/sim_driver/set_parameters", req, timeout_s=20.0)
        return res.results[0].successful, res.results[0].reason

    def close(self) -> None:
        self.tn.close()


@pytest.fixture
def harness_factory():
    made: list[Harness] = []

    def make(*args, **kwargs) -> Harness:
        h = Harness(*args, **kwargs)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def deterministic_commander(stamp_ns: int) -> list[float]:
    return list(command_for(stamp_ns / NS_PER_S, CommanderConfig(offset_v=3.0, amplitude_v=3.0, period=0.5)))


def test_realtime_publishes_the_documented_joints_at_control_rate(procs, harness_factory):
    h = harness_factory(policy=None, command_publisher=False)
    driver = start_driver(procs, clock_mode="realtime", control_rate=50.0, diagnostics_period=0.2)
    wait_for(lambda: h.count() >= 30, 30, "30 joint states in real time")
    assert driver.poll() is None
    with h.lock:
        msgs = list(h.joints)
    for m in msgs:
        assert list(m.name) == list(JOINT_NAMES)
        assert len(m.position) == len(m.velocity) == len(m.effort) == 8
        assert all(math.isfinite(v) for v in m.position)
    stamps = np.array(h.stamps())
    assert np.all(np.diff(stamps) == 20_000_000), "stamps must be one control period (50 Hz) apart"
    wait_for(lambda: len(h.tendons) >= 10 and len(h.clock_ns) >= 10, 10, "tendon states and clock")
    some = next(iter(h.tendons.values()))
    assert list(some.names) == list(TENDON_NAMES) and len(some.tension) == 12 and len(some.command) == 12
    assert np.all(np.diff(h.clock_ns) > 0)
    # Real time: the sim clock never runs ahead of the wall clock (load can only slow it down).
    wait_for(lambda: h.diag, 10, "diagnostics")
    assert 0.0 < float(h.diag["real_time_factor"]) < 1.2


def test_lockstep_pairs_commands_with_ticks_and_is_deterministic(procs, harness_factory):
    runs = []
    for _ in range(2):
        h = harness_factory(policy=deterministic_commander)
        driver = start_driver(procs, seed=5, angle_noise=0.001, lockstep_timeout=10.0)
        wait_for(lambda h=h: h.count() >= 150, 60, "150 lockstep ticks")
        h.policy = None  # stop commanding
        stamps = h.stamps()[:150]
        assert stamps == [k * TICK_NS for k in range(150)], "lockstep ticks must be consecutive from t=0"
        with h.lock:
            positions = {stamp_to_ns(m.header.stamp): list(m.position) for m in h.joints[:150]}
            tendons = dict(h.tendons)
        # The tendon state of tick k+1 shows the command answered for tick k (delay < period).
        checked = 0
        for k in range(1, 150):
            msg = tendons.get(k * TICK_NS)
            if msg is not None:
                assert np.allclose(msg.command, np.clip(deterministic_commander((k - 1) * TICK_NS), -10, 10))
                checked += 1
        assert checked > 100
        runs.append(positions)
        procs.stop(driver)
        h.close()
    assert runs[0] == runs[1], "same seed and commands must give the same trajectory"
    assert any(abs(p) > 0.05 for p in runs[0][149 * TICK_NS]), "the commands should have moved the legs"


def test_lockstep_waits_for_a_commander_then_times_out_and_watchdog_zeroes(procs, harness_factory):
    good_until_ns = 300_000_000

    def policy(stamp_ns: int):
        return [5.0] * 12 if stamp_ns < good_until_ns else None

    h = harness_factory(policy=policy, command_publisher=False)
    start_driver(procs, lockstep_timeout=0.05, diagnostics_period=0.2)
    wait_for(lambda: h.diag, 30, "the driver's diagnostics")
    time.sleep(1.0)
    assert h.count() == 0, "lockstep must not advance while nobody publishes motor commands"
    h.add_command_publisher()
    # Commands answer ticks up to 0.3 s; after that every tick times out (held command), and
    # the watchdog drops the motors 0.1 s of sim time after the last good command.
    wait_for(lambda: max(h.stamps(), default=0) >= 700_000_000, 60, "ticks past 0.7 s through timeouts")
    with h.lock:
        tendons = dict(h.tendons)
    before = [t for t in tendons if 0 < t <= good_until_ns]
    assert before and all(np.allclose(tendons[t].command, 5.0) for t in before)
    after = [t for t in tendons if t >= good_until_ns + 120_000_000]
    assert after and all(np.allclose(tendons[t].command, 0.0) for t in after), "watchdog did not zero the motors"
    wait_for(lambda: h.counter("lockstep_timeouts") >= 10 and h.counter("watchdog_trips") >= 1, 10,
             "timeouts and a watchdog trip counted")


def test_lockstep_stops_when_its_commander_goes_and_goes_on_when_one_comes(procs, harness_factory):
    h = harness_factory(policy=lambda stamp_ns: [2.0] * 12)
    start_driver(procs, lockstep_timeout=0.05, diagnostics_period=0.2)
    wait_for(lambda: h.count() > 50, 60, "lockstep ticks answered by the commander")
    h.tn.node.destroy_publisher(h.pub)
    h.pub = None
    time.sleep(1.0)  # the driver learns that the publisher is gone; a tick or two may time out first
    n = h.count()
    time.sleep(1.0)  # 20 lockstep timeouts' worth of wall time
    assert h.count() == n, "lockstep advanced while nobody publishes motor commands"
    h.add_command_publisher()
    wait_for(lambda: h.count() > n + 50, 60, "ticks again with a new commander")


def test_bad_and_stale_commands_rejected_last_good_held(procs, harness_factory):
    def policy(stamp_ns: int):
        if stamp_ns < 100_000_000:
            return [3.0] * 12
        if stamp_ns < 150_000_000:  # five malformed ticks: NaN, inf, wrong lengths
            k = stamp_ns // TICK_NS
            return [[math.nan] * 12, [math.inf] * 12, [1.0] * 11, [1.0] * 13, []][k % 5]
        if stamp_ns < 250_000_000:
            h.send(stamp_ns - TICK_NS, [9.0] * 12)  # an old stamp first: dropped
        return [6.0] * 12

    h = harness_factory(policy=policy)
    start_driver(procs, lockstep_timeout=5.0, diagnostics_period=0.2)
    wait_for(lambda: max(h.stamps(), default=0) >= 400_000_000, 60, "ticks past 0.4 s")
    with h.lock:
        tendons = dict(h.tendons)
    held = [t for t in tendons if 110_000_000 <= t <= 150_000_000]
    assert held and all(np.allclose(tendons[t].command, 3.0) for t in held), "the last good command must hold"
    later = [t for t in tendons if t >= 160_000_000]
    assert later and all(np.allclose(tendons[t].command, 6.0) for t in later), "stale commands must be dropped"
    wait_for(lambda: h.counter("rejected_commands") == 5 and h.counter("stale_commands") >= 10, 10,
             "5 rejected and 10 stale commands counted")
    assert h.counter("lockstep_timeouts") == 0 and h.counter("watchdog_trips") == 0


def test_plant_changes_at_run_time_and_refusals(procs, harness_factory):
    h = harness_factory(policy=lambda stamp_ns: [5.0] * 12)
    start_driver(procs, lockstep_timeout=5.0)
    wait_for(lambda: h.count() >= 100, 60, "100 ticks")

    def median_tension(after_ns: int) -> float:
        wait_for(lambda: max(h.stamps()) > after_ns + 600_000_000, 60, "0.6 s of sim time after the change")
        with h.lock:
            values = [np.median(m.tension) for t, m in h.tendons.items() if t > after_ns + 300_000_000]
        return float(np.median(values))

    t0 = max(h.stamps())
    full = median_tension(t0)
    ok, reason = h.set_param("motor_strength", [0.5] * 12)
    assert ok, reason
    half = median_tension(max(h.stamps()))
    assert half / full == pytest.approx(0.5, abs=0.08)
    for name, value in [("mass_scale", 2.0), ("damping_scale", 3.0), ("friction_scale", 2.0),
                        ("command_delay", 0.02)]:
        ok, reason = h.set_param(name, value)
        assert ok, f"{name}: {reason}"
    for name, value, words in [("mass_scale", -1.0, "mass_scale"), ("command_delay", 5.0, "command_delay"),
                               ("motor_strength", [1.0] * 11, "12 values"), ("friction_scale", math.nan, "friction")]:
        ok, reason = h.set_param(name, value)
        assert not ok and words in reason, (name, reason)
    ok, reason = h.set_param("seed", 3)
    assert not ok, "seed is fixed at start"
    assert max(h.stamps()) > t0  # still ticking


def test_pause_step_and_reset_services(procs, harness_factory):
    h = harness_factory(policy=lambda stamp_ns: [2.0] * 12)
    start_driver(procs, lockstep_timeout=5.0)
    wait_for(lambda: h.count() >= 20, 60, "20 ticks")
    res = h.tn.call(Trigger, "/quad/step", Trigger.Request(), timeout_s=20)
    assert not res.success and "pause" in res.message
    assert h.tn.call(SetBool, "/quad/pause", SetBool.Request(data=True), timeout_s=20).success
    time.sleep(0.3)
    frozen = max(h.stamps())
    time.sleep(0.5)
    assert max(h.stamps()) == frozen, "paused lockstep must not advance"
    assert h.tn.call(Trigger, "/quad/step", Trigger.Request(), timeout_s=20).success
    wait_for(lambda: max(h.stamps()) == frozen + TICK_NS, 10, "exactly one more tick")
    time.sleep(0.3)
    assert max(h.stamps()) == frozen + TICK_NS
    res = h.tn.call(Trigger, "/quad/reset", Trigger.Request(), timeout_s=20)
    assert res.success, res.message
    assert h.tn.call(SetBool, "/quad/pause", SetBool.Request(data=False), timeout_s=20).success
    wait_for(lambda: max(h.stamps()) >= frozen + 20 * TICK_NS, 30, "ticking again after resume")
    stamps = h.stamps()
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), "stamps must stay unique and increasing"


def test_divergence_is_reset_and_never_published(ros_domain):
    """A real MuJoCo blow-up inside the node: logged, reset, and no bad sample reaches a topic."""
    import rclpy
    from rclpy.context import Context

    from quad_sim_driver.sim_driver_node import SimDriverNode

    h = Harness(policy=None, command_publisher=False)
    ctx = Context()
    rclpy.init(context=ctx)
    node = SimDriverNode(context=ctx)
    try:
        wait_for(lambda: node._pub_joints.get_subscription_count() > 0, 30, "the probe to match")
        node._advance()
        wait_for(lambda: h.count() >= 1, 10, "a first tick")
        node.plant.data.qvel[:] = 1e12  # the integration blows up in the next step
        node._advance()
        wait_for(lambda: h.count() >= 2, 10, "the tick after the reset")
        node._advance()
        wait_for(lambda: h.count() >= 3, 10, "a normal tick")
        assert node.counters()["physics_resets"] == 1
        with h.lock:
            msgs = list(h.joints)
        for m in msgs:
            assert all(math.isfinite(v) for v in (*m.position, *m.velocity)), "a diverged state was published"
        stamps = h.stamps()
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
        assert max(abs(v) for v in msgs[-1].position) < 0.1, "the state after the reset hangs near zero"
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        h.close()


@pytest.mark.parametrize("params, words", [({"clock_mode": "sideways"}, "clock_mode"),
                                           ({"control_rate": 300.0}, "whole multiple"),
                                           ({"use_sim_time": True}, "use_sim_time")])
def test_bad_start_parameters_exit_with_reason(procs, params, words):
    driver = start_driver(procs, **params)
    driver.wait(60)
    assert driver.returncode == 2
    assert words in procs.output(driver)


# Phases of a command stream, in sim seconds from the first tick seen: (start, kind). A bad phase
# sends only refused commands after good ones; the watchdog must zero the motors within 0.1 s.
_PHASES = ((0.0, "good"), (0.3, "nan"), (0.6, "good"), (0.8, "wrong_length"), (1.1, "good"), (1.3, "stale"),
           (1.6, "good"))
_END_S = 1.8


def _phase(t_s: float) -> tuple[float, str]:
    return [p for p in _PHASES if t_s >= p[0]][-1]


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_streams_of_refused_commands_drive_the_motors_to_zero(procs, harness_factory, mode):
    t0: list[int] = []
    stale_ns = TICK_NS if mode == "lockstep" else 500_000_000  # before the awaited tick / older than 0.1 s
    # The watchdog counts from the last good command's arrival: in realtime that is late by the
    # graph's latency (tens of ms on a loaded machine).
    margin_s = 0.02 if mode == "lockstep" else 0.08

    def policy(stamp_ns: int):
        if not t0:
            t0.append(stamp_ns)
        start, kind = _phase((stamp_ns - t0[0]) / NS_PER_S)
        if kind == "nan":
            return [math.nan] * 12
        if kind == "wrong_length":
            return [4.0] * 7
        if kind == "stale":
            h.send(max(stamp_ns - stale_ns, 1), [9.0] * 12)
            return None
        return [2.0 + start] * 12  # a level of its own for each good phase

    h = harness_factory(policy=policy)
    proc = start_driver(procs, clock_mode=mode, lockstep_timeout=0.02, diagnostics_period=0.2)
    wait_for(lambda: t0 and max(h.stamps(), default=0) - t0[0] >= _END_S * NS_PER_S, 90, f"{_END_S} s of ticks")
    with h.lock:
        tendons = {(t - t0[0]) / NS_PER_S: np.array(m.command) for t, m in h.tendons.items() if t >= t0[0]}
    for (start, kind), (end, _) in itertools.pairwise(_PHASES):
        if kind == "good":
            continue
        held = [v for t, v in tendons.items() if start + 0.02 <= t <= start + 0.08]
        zero = [v for t, v in tendons.items() if start + 0.1 + margin_s <= t < end]
        assert held and all(v.min() > 1.0 for v in held), f"{kind}: the last good command holds for a while"
        assert zero and all(not v.any() for v in zero), f"{kind}: motors not at 0 V within the watchdog period"
    wait_for(lambda: h.counter("watchdog_trips") == 3 and h.counter("rejected_commands") >= 40
             and h.counter("stale_commands") >= 20, 10, "three trips and the refusals counted")
    procs.stop(proc)
    out = procs.output(proc)
    assert "refused or stale since the last good one: motors off" in out
