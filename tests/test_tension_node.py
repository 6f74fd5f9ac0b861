"""The real tension_controller node over DDS: lockstep with the real sim_driver (step response),
the watchdog in sim time, and bad input."""
from __future__ import annotations

import itertools
import re
import sys
import threading
import time

import numpy as np
import pytest
from conftest import REPO, wait_for
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rosnode import TestNode
from sensor_msgs.msg import JointState

from g2p_common.names import N_TENDONS, TENDON_NAMES
from g2p_common.qos import CONTROL
from g2p_common.timeutil import s_to_stamp, stamp_to_ns, stamp_to_s
from g2p_msgs.msg import Activation, MotorCommand, TendonState
from quad_hw_bridge.tension_pi import TensionController, TensionPIConfig, step_metrics

pytestmark = pytest.mark.ros

CONTROLLER = [sys.executable, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args"]
DRIVER = [sys.executable, "-m", "quad_sim_driver.sim_driver_node", "--ros-args"]
CONFIG = str(REPO / "config" / "tension_controller.yaml")
DT = 0.01


def test_step_response_in_lockstep_with_the_sim_driver(procs):
    """This process plays the learner: one activation per tick, stamped with the tick."""
    procs.start([*DRIVER, "-p", "seed:=3"], name="sim_driver")
    # The file first: with rclpy, a -p before --params-file makes the file win over every -p.
    procs.start([*CONTROLLER, "--params-file", CONFIG, "-p", "use_sim_time:=true"], name="tension_controller")
    low, high, n = 0.1, 0.5, 100  # 1 s low, 1 s high, 1 s low
    tension: dict[int, np.ndarray] = {}
    sent: list[int] = []
    commands: list[MotorCommand] = []
    start: list[int] = []
    done = threading.Event()
    with TestNode("learner_stand_in") as tn:
        pub = tn.node.create_publisher(Activation, "/quad/activation", CONTROL)

        def on_joints(msg: JointState) -> None:
            t_ns = stamp_to_ns(msg.header.stamp)
            if not start:
                start.append(t_ns)
            k = round((t_ns - start[0]) / 1e7)
            if k >= 3 * n:
                done.set()
                return
            out = Activation(mode=Activation.BABBLE)
            out.header.stamp = msg.header.stamp
            out.activation = [high if n <= k < 2 * n else low] * N_TENDONS
            sent.append(t_ns)
            pub.publish(out)

        tn.node.create_subscription(
            TendonState, "/quad/tendon_state", lambda m: tension.__setitem__(stamp_to_ns(m.header.stamp),
                                                                           np.array(m.tension)), CONTROL)
        tn.node.create_subscription(MotorCommand, "/quad/motor_command", commands.append, CONTROL)
        # The driver starts ticking once someone subscribes to joint states: see both of its
        # peers' publishers first, so that no early tick is missed here.
        for topic in ("/quad/motor_command", "/quad/tendon_state"):
            wait_for(lambda t=topic: tn.node.count_publishers(t) > 0, 60, f"a publisher on {topic}")
        wait_for(lambda: tn.node.count_subscribers("/quad/activation") > 0, 60, "the controller's subscription")
        time.sleep(1.0)
        tn.node.create_subscription(JointState, "/quad/joint_states", on_joints, CONTROL)
        wait_for(done.is_set, 180, "300 lockstep ticks")
        time.sleep(0.5)  # let the last commands arrive

    # Lockstep rule: exactly one command per activation, stamped with it, in order.
    stamps = [stamp_to_ns(c.header.stamp) for c in commands]
    assert stamps[: len(sent)] == sent
    assert all(len(c.voltage) == N_TENDONS for c in commands)

    times = np.array(sorted(t for t in tension if t < start[0] + 3 * n * 10_000_000))
    y = np.array([tension[t] for t in times])
    t_s = (times - start[0]) * 1e-9
    cfg = TensionPIConfig()
    # The controller never unwinds a spool: every command holds at least the pretension. (The
    # measured tension itself may drop for a tick when a leg hits a hard stop; it must recover.)
    volts = np.array([c.voltage for c in commands[: len(sent)]])
    assert volts.min() >= cfg.floor_v - 1e-9
    slack = y[t_s > 0.2] < 0.5 * cfg.pretension_n
    assert slack.mean() < 0.01, f"tendons slack in {slack.sum()} tendon-ticks"
    for t_step, a_to in ((1.0, high), (2.0, low)):
        window = (t_s >= t_step - 0.05) & (t_s < t_step + 1.0 - 1e-9)
        before = (t_s >= t_step - 0.05) & (t_s < t_step)
        target = float(cfg.setpoint_n(np.array([a_to]))[0])
        settling = []
        for i in range(N_TENDONS):
            m = step_metrics(t_s[window], y[window, i], t_step, float(y[before, i].mean()), target)
            assert m.steady_state_error_n < 0.05, (TENDON_NAMES[i], t_step, m)
            assert m.overshoot_pct < 15.0, (TENDON_NAMES[i], t_step, m)
            assert m.rise_time_s < 0.06, (TENDON_NAMES[i], t_step, m)
            settling.append(m.settling_time_s)
        # A leg reaching a hard stop later in the window disturbs a tendon or two for a while;
        # most tendons settle quickly.
        assert np.nanmedian(settling) < 0.3, settling

    # Determinism: the same plant and controller in one process, tick by tick, give the same
    # tensions, so the nodes add no hidden state, lost tick or reordering.
    from quad_sim_driver.plant import QuadPlant
    from quad_sim_driver.sim_driver_node import DriverConfig, plant_config

    plant = QuadPlant(plant_config(DriverConfig(seed=3)))
    ctrl = TensionController(cfg, 0.1, DT)
    local = []
    for k in range(3 * n):
        t = plant.time_s
        state = plant.read()
        ctrl.set_tension(state.tension)
        ctrl.set_activation(np.full(N_TENDONS, high if n <= k < 2 * n else low), t)
        plant.write(ctrl.command(t))
        plant.step(DT)
        local.append(state.tension)
    np.testing.assert_allclose(y, np.array(local), atol=1e-6)


def _wait_matched(tn: TestNode, topic: str) -> None:
    wait_for(lambda: tn.node.count_subscribers(topic) > 0, 30, f"a subscriber on {topic}")


def test_watchdog_runs_on_sim_time(procs):
    procs.start([*CONTROLLER, "-p", "use_sim_time:=true", "-p", "watchdog_timeout:=0.1"],
                name="tension_controller")
    with TestNode("clock_and_learner") as tn:
        commands: list[MotorCommand] = []
        tn.node.create_subscription(MotorCommand, "/quad/motor_command", commands.append, CONTROL)
        clock = tn.node.create_publisher(Clock, "/clock", CONTROL)
        act = tn.node.create_publisher(Activation, "/quad/activation", CONTROL)
        state = tn.node.create_publisher(TendonState, "/quad/tendon_state", CONTROL)
        _wait_matched(tn, "/quad/activation")
        _wait_matched(tn, "/clock")
        wait_for(lambda: tn.node.count_publishers("/quad/motor_command") > 0, 30, "the command publisher")
        time.sleep(0.5)

        t = 50.0
        for _ in range(10):
            clock.publish(Clock(clock=s_to_stamp(t)))
            ts = TendonState(names=list(TENDON_NAMES), tension=[1.0] * N_TENDONS)
            ts.header.stamp = s_to_stamp(t)
            state.publish(ts)
            a = Activation()
            a.header.stamp = s_to_stamp(t)
            a.activation = [0.3] * N_TENDONS
            act.publish(a)
            time.sleep(0.05)
            t += DT
        wait_for(lambda: len(commands) >= 10, 20, "10 motor commands")
        assert all(max(c.voltage) > 1.0 for c in commands[:10])
        # Sim time frozen: a second of wall time without activations must not trip it.
        time.sleep(1.0)
        assert len(commands) == 10
        # Sim time moves on without activations: zero volts after 0.1 s of it.
        for _ in range(30):
            t += DT
            clock.publish(Clock(clock=s_to_stamp(t)))
            time.sleep(0.02)
        wait_for(lambda: len(commands) >= 11, 20, "the watchdog's zero command")
        zero = commands[10]
        assert list(zero.voltage) == [0.0] * N_TENDONS
        trip_s = stamp_to_s(zero.header.stamp)
        assert 50.185 <= trip_s <= 50.3
        time.sleep(0.3)
        assert len(commands) == 11, "the zero command is sent once per trip"


def test_bad_input_is_counted_and_every_activation_still_answered(procs):
    proc = procs.start(CONTROLLER, name="tension_controller")
    with TestNode("bad_learner") as tn:
        commands: list[MotorCommand] = []
        tn.node.create_subscription(MotorCommand, "/quad/motor_command", commands.append, CONTROL)
        act = tn.node.create_publisher(Activation, "/quad/activation", CONTROL)
        state = tn.node.create_publisher(TendonState, "/quad/tendon_state", CONTROL)
        _wait_matched(tn, "/quad/activation")
        wait_for(lambda: tn.node.count_publishers("/quad/motor_command") > 0, 30, "the command publisher")
        time.sleep(0.5)
        bad_names = TendonState(names=list(reversed(TENDON_NAMES)), tension=[1.0] * N_TENDONS)
        state.publish(bad_names)
        state.publish(TendonState(names=list(TENDON_NAMES), tension=[1.0] * 11))
        values = [
            [0.4] * N_TENDONS,
            [float("nan")] * N_TENDONS,  # refused, last good held
            [0.4] * 5,  # refused
            [1.5] * N_TENDONS,  # clipped to 1
            [0.4] * N_TENDONS,
        ]
        t0 = tn.node.get_clock().now().nanoseconds * 1e-9  # the controller runs on wall time here
        for k, v in enumerate(values):
            a = Activation()
            a.header.stamp = s_to_stamp(t0 + k * DT)
            a.activation = v
            act.publish(a)
            time.sleep(0.01)
        wait_for(lambda: len(commands) >= len(values), 20, "one command per activation")
        stamps_s = [stamp_to_s(c.header.stamp) for c in commands]
        assert stamps_s == pytest.approx([t0 + k * DT for k in range(5)], abs=1e-6)
        v = [np.array(c.voltage) for c in commands]
        assert np.all(v[1] > 3.0) and np.all(v[2] > 3.0)  # held the last good activation
        assert np.all(v[3] > v[0] + 4.0) and np.all(v[3] <= 10.0)  # activation 1: ~10 N
        for c in v:
            assert np.all(np.isfinite(c)) and np.all(c >= 0.0)

        req = SetParameters.Request()
        req.parameters = [Parameter("kp_v_per_n", value=-1.0).to_parameter_msg()]
        res = tn.call(SetParameters, "/tension_controller/set_parameters", req, 20).results[0]
        assert not res.successful and "kp_v_per_n must be >= 0" in res.reason
        req.parameters = [Parameter("ki_v_per_n_s", value=10.0).to_parameter_msg()]
        assert tn.call(SetParameters, "/tension_controller/set_parameters", req, 20).results[0].successful
    procs.stop(proc)
    out = procs.output(proc)
    assert "activation refused" in out and "NaN" in out
    assert "clipped" in out
    assert "tendon_state refused" in out
    assert "2 activations refused" in out or "2 refused" in out


def test_bad_parameters_at_start_exit_with_the_reason(procs):
    proc = procs.start([*CONTROLLER, "-p", "pretension_n:=12.0"], name="tension_controller")
    proc.wait(60)
    assert proc.returncode == 2
    assert "pretension_n" in procs.output(proc)


# Phases of an activation stream, in wall seconds from its start: (start, kind). The controller
# runs on wall time here; a bad phase sends only refused activations after good ones.
_PHASES = ((0.0, "good"), (0.3, "nan"), (0.6, "good"), (0.8, "wrong_length"), (1.1, "good"), (1.3, "stale"),
           (1.6, "good"))
_END_S = 1.8


def test_streams_of_refused_activations_drive_the_outputs_to_zero(procs):
    proc = procs.start([*CONTROLLER, "-p", "watchdog_timeout:=0.1"], name="tension_controller")
    received: list[tuple[float, np.ndarray]] = []
    with TestNode("garbage_learner") as tn:
        tn.node.create_subscription(MotorCommand, "/quad/motor_command",
                                    lambda m: received.append((time.monotonic(), np.array(m.voltage))), CONTROL)
        act = tn.node.create_publisher(Activation, "/quad/activation", CONTROL)
        _wait_matched(tn, "/quad/activation")
        wait_for(lambda: tn.node.count_publishers("/quad/motor_command") > 0, 30, "the command publisher")
        time.sleep(0.5)
        t0 = time.monotonic()
        while (t_s := time.monotonic() - t0) < _END_S:
            kind = [k for start, k in _PHASES if t_s >= start][-1]
            a = Activation()
            stamp_s = tn.node.get_clock().now().nanoseconds * 1e-9
            a.header.stamp = s_to_stamp(stamp_s - 0.5 if kind == "stale" else stamp_s)
            a.activation = {"nan": [float("nan")] * N_TENDONS, "wrong_length": [0.3] * 7}.get(kind, [0.3] * N_TENDONS)
            act.publish(a)
            time.sleep(DT)
        time.sleep(0.3)
    procs.stop(proc)
    for (start, kind), (end, _) in itertools.pairwise(_PHASES):
        if kind == "good":
            continue
        window = [(t - t0, v) for t, v in received if t0 + start <= t < t0 + end]
        held = [v for t, v in window if t - start <= 0.05]
        zero = [v for t, v in window if t - start >= 0.18]  # 0.1 s, plus the latency of a loaded machine
        assert held and all(v.min() > 1.0 for v in held), f"{kind}: the last good activation holds for a while"
        assert zero and all(not v.any() for v in zero), f"{kind}: not at 0 V within the watchdog period"
    out = procs.output(proc)
    assert out.count("refused since the last good one: motor commands set to 0 V") >= 1
    refused, stale = map(int, re.search(r"(\d+) refused \((\d+) stale\)", out).groups())  # logged at the stop
    assert refused >= 60 and stale >= 20, (refused, stale)


def test_unstamped_activations_from_ros2_topic_pub_reach_the_setpoint(procs):
    """A bare ``ros2 topic pub`` (zero stamps) against the real sim_driver in real time."""
    procs.start([*DRIVER, "-p", "clock_mode:=realtime", "-p", "seed:=2"], name="sim_driver")
    ctrl = procs.start([*CONTROLLER, "--params-file", CONFIG, "-p", "use_sim_time:=true"], name="tension_controller")
    a = 0.2
    target_n = float(TensionPIConfig().setpoint_n(np.array([a]))[0])  # 2.24 N
    tensions: list[tuple[int, np.ndarray]] = []
    with TestNode("observer") as tn:
        tn.node.create_subscription(TendonState, "/quad/tendon_state",
                                    lambda m: tensions.append((stamp_to_ns(m.header.stamp), np.array(m.tension))),
                                    CONTROL)
        wait_for(lambda: tn.node.count_subscribers("/quad/activation") > 0, 60, "the controller")
        wait_for(lambda: len(tensions) > 10, 60, "tendon states")
        procs.start([sys.executable, "-m", "g2p_common.ros2cli", "topic", "pub", "-r", "100", "/quad/activation",
                     "g2p_msgs/msg/Activation", "{activation: [" + ", ".join([str(a)] * N_TENDONS) + "]}"],
                    name="ros2_topic_pub")
        wait_for(lambda: len(tensions) > 10 and tensions[-1][1].min() > 0.8 * target_n, 60, "the tendons pulled")
        start_ns = tensions[-1][0]
        wait_for(lambda: tensions[-1][0] - start_ns > 3.0e9, 60, "3 s of sim time at the setpoint")
    tail = np.array([v for t, v in tensions if t > start_ns + 2.0e9])  # the last second
    mean = tail.mean(axis=0)
    assert np.all(np.abs(mean - target_n) < 0.08), (target_n, mean)
    procs.stop(ctrl)
    assert "the PI's step is taken from the node's clock" in procs.output(ctrl)
