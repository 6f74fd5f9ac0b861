"""hw_bridge over real DDS against daq_server(sim) over real ZeroMQ: the sim driver's topics
and services, commands forwarded, e-stop, diagnostics, and either side killed mid-run."""
from __future__ import annotations

import itertools
import signal
import sys
import time

import numpy as np
import pytest
from conftest import wait_for
from diagnostic_msgs.msg import DiagnosticArray
from rosnode import TestNode
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from g2p_common import qos
from g2p_common.names import JOINT_NAMES, TENDON_NAMES
from g2p_common.timeutil import ns_to_stamp, stamp_to_ns
from g2p_msgs.msg import MotorCommand, TendonState
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.loopback import free_tcp_endpoint
from quad_hw_bridge.protocol import Fault

pytestmark = pytest.mark.ros

FL_M1 = TENDON_NAMES.index("fl_m1")
FL_HIP = JOINT_NAMES.index("fl_hip")


def _daq_args(state: str, command: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim",
            "--set", f"state_endpoint={state}", "--set", f"command_endpoint={command}", *extra]


def _bridge_args(state: str, command: str, *params: str) -> list[str]:
    args = [sys.executable, "-m", "quad_hw_bridge.hw_bridge_node", "--ros-args",
            "-p", f"state_endpoint:={state}", "-p", f"command_endpoint:={command}"]
    for p in params:
        args += ["-p", p]
    return args


class Commander:
    """Answers every joint state with a motor command of the same stamp (as the PI node does)."""

    def __init__(self, tn: TestNode) -> None:
        self.voltage = np.zeros(12)
        self.states: list[JointState] = []
        self._pub = tn.node.create_publisher(MotorCommand, "/quad/motor_command", qos.CONTROL)
        self._sub = tn.node.create_subscription(JointState, "/quad/joint_states", self._on, qos.CONTROL)

    def _on(self, msg: JointState) -> None:
        self.states.append(msg)
        cmd = MotorCommand()
        cmd.header.stamp = msg.header.stamp
        cmd.voltage = self.voltage.tolist()
        self._pub.publish(cmd)


def _diag(tn: TestNode, pred, what: str, timeout_s: float = 30.0) -> dict[str, str]:
    found: list[dict] = []

    def check():
        for m in tn.collect("/diagnostics", DiagnosticArray, 1, 2.0, qos.EVENTS):
            for st in m.status:
                if st.name.startswith("hw_bridge"):
                    d = {kv.key: kv.value for kv in st.values}
                    level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, "little")
                    d["_level"], d["_message"] = level, st.message
                    if pred(d):
                        found.append(d)
                        return True
        return False

    wait_for(check, timeout_s, what, period_s=0.0)
    return found[-1]


def test_bridge_offers_the_drivers_names_and_forwards_commands(procs):
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    procs.start(_daq_args(state, command), name="daq")
    procs.start(_bridge_args(state, command), name="hw_bridge")
    with TestNode() as tn:
        js = tn.collect("/quad/joint_states", JointState, 50, 40.0, qos.CONTROL)
        assert len(js) == 50
        assert list(js[-1].name) == list(JOINT_NAMES) and len(js[-1].velocity) == 8
        # Strictly increasing, in ns: while the bridge's clock map converges (the first frames of a
        # session, arriving late on a loaded machine) stamps may be 1 ns apart, which float seconds
        # of wall time cannot resolve.
        stamps_ns = np.array([stamp_to_ns(m.header.stamp) for m in js])
        assert np.all(np.diff(stamps_ns) > 0)
        stamps = stamps_ns * 1e-9
        assert np.median(np.diff(stamps)) == pytest.approx(0.01, rel=0.2)  # the DAQ's 100 Hz sample times
        assert abs(stamps[-1] - time.time()) < 5.0  # wall time, not sim time
        ts = tn.collect("/quad/tendon_state", TendonState, 1, 10.0, qos.CONTROL)
        assert list(ts[0].names) == list(TENDON_NAMES)

        cmdr = Commander(tn)
        cmdr.voltage[FL_M1] = 4.0
        wait_for(lambda: cmdr.states and cmdr.states[-1].position[FL_HIP] > 0.3, 30.0, "fl hip flexing")
        ts = tn.collect("/quad/tendon_state", TendonState, 1, 10.0, qos.CONTROL)
        assert ts[0].command[FL_M1] == pytest.approx(4.0) and ts[0].tension[FL_M1] > 1.0

        d = _diag(tn, lambda d: d["_message"] == "commanding" and int(d["daq_cmd_applied"]) > 10, "diagnostics")
        assert d["link_up"] == "True" and d["rtt_median_us"] != "n/a" and int(d["unmatched_commands"]) == 0

        r = tn.call(SetBool, "/quad/estop", SetBool.Request(data=True), 20.0)
        assert r.success, r.message
        wait_for(lambda: all(m.command[FL_M1] == 0.0 for m in
                             tn.collect("/quad/tendon_state", TendonState, 3, 5.0, qos.CONTROL)), 20.0, "zero")
        time.sleep(0.3)  # commands keep coming; the latch holds
        assert all(m.command[FL_M1] == 0.0 for m in tn.collect("/quad/tendon_state", TendonState, 5, 5.0, qos.CONTROL))
        d = _diag(tn, lambda d: d["estop_latched"] == "True", "e-stop in diagnostics")
        assert d["_level"] == 2  # ERROR
        r = tn.call(Trigger, "/quad/reset", Trigger.Request(), 20.0)
        assert r.success  # reset works but does not release the e-stop
        assert all(m.command[FL_M1] == 0.0 for m in tn.collect("/quad/tendon_state", TendonState, 5, 5.0, qos.CONTROL))
        assert tn.call(SetBool, "/quad/estop", SetBool.Request(data=False), 20.0).success
        wait_for(lambda: tn.collect("/quad/tendon_state", TendonState, 1, 2.0, qos.CONTROL)[0].command[FL_M1] > 0,
                 20.0, "driven again after release")

        r = tn.call(SetBool, "/quad/pause", SetBool.Request(data=True), 20.0)
        assert not r.success and "cannot be paused" in r.message


def test_bridge_survives_a_daq_restart_and_the_daq_survives_a_bridge_kill(procs):
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    daq = procs.start(_daq_args(state, command), name="daq1")
    bridge = procs.start(_bridge_args(state, command), name="hw_bridge")
    with TestNode() as tn:
        cmdr = Commander(tn)
        cmdr.voltage[FL_M1] = 3.0
        wait_for(lambda: len(cmdr.states) > 20, 40.0, "joint states through the bridge")
        daq.send_signal(signal.SIGKILL)
        daq.wait(10)
        d = _diag(tn, lambda d: d["link_up"] == "False", "the bridge noticing the DAQ is gone")
        assert d["_level"] == 2
        n = len(cmdr.states)
        time.sleep(1.0)
        assert len(cmdr.states) <= n + 1  # no made-up states while the DAQ is down
        procs.start(_daq_args(state, command), name="daq2")
        d = _diag(tn, lambda d: d["link_up"] == "True" and int(d["daq_sessions"]) == 2
                  and int(d["daq_cmd_applied"]) > 5, "commands flowing to the restarted DAQ", 40.0)
        assert int(d["daq_cmd_stale"]) == 0

        observer = DaqLink(LinkConfig(state, command))  # listens only: sends nothing
        try:
            def latest():
                got = observer.poll(0.1)
                return got[-1].frame if got else None

            wait_for(lambda: (f := latest()) is not None and f.applied_v[FL_M1] > 0, 20.0, "driven")
            bridge.send_signal(signal.SIGKILL)
            wait_for(lambda: (f := latest()) is not None and f.faults & (Fault.LINK_DOWN | Fault.WATCHDOG)
                     and np.all(f.applied_v == 0), 20.0, "motors at zero after the bridge died")
        finally:
            observer.close()


def test_calibration_is_applied_and_a_mismatch_is_reported(procs):
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    offsets = [1000, -200, 0, 0, 0, 0, 0, 5]
    direction = [-1, 1, 1, 1, 1, 1, 1, -1]
    procs.start(_daq_args(state, command, "--set", f"zero_offset_counts={offsets}",
                          "--set", f"direction={direction}"), name="daq")
    procs.start(_bridge_args(state, command, f"zero_offset_counts:={offsets}", f"direction:={direction}"),
                name="hw_bridge")
    with TestNode() as tn:
        js = tn.collect("/quad/joint_states", JointState, 5, 40.0, qos.CONTROL)
        assert js and np.all(np.abs(js[-1].position) < 0.1)  # legs hanging: angles near zero
        d = _diag(tn, lambda d: "link_up" in d, "diagnostics")
        assert d["_level"] == 0, d
    procs.stop_all()
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    procs.start(_daq_args(state, command, "--set", f"zero_offset_counts={offsets}"), name="daq")
    procs.start(_bridge_args(state, command), name="hw_bridge")
    with TestNode() as tn:
        d = _diag(tn, lambda d: d["_message"].startswith("encoder calibration"), "the mismatch warning")
        assert d["_level"] == 1


# Phases of a command stream, in seconds from the first joint state answered: (start, kind).
_PHASES = ((0.0, "good"), (0.3, "nan"), (0.6, "good"), (0.8, "wrong_length"), (1.1, "good"), (1.3, "stale"),
           (1.6, "good"))
_END_S = 1.8


def test_streams_of_refused_commands_reach_the_daq_as_silence(procs):
    """Refused commands are not forwarded: the DAQ side's watchdog (0.1 s here) zeroes the motors."""
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    procs.start(_daq_args(state, command, "--set", "watchdog_timeout=0.1"), name="daq")
    bridge = procs.start(_bridge_args(state, command, "diagnostics_period:=0.2"), name="hw_bridge")
    t0: list[int] = []
    applied: dict[int, np.ndarray] = {}
    with TestNode() as tn:
        pub = tn.node.create_publisher(MotorCommand, "/quad/motor_command", qos.CONTROL)

        def on_joints(msg: JointState) -> None:
            t_ns = stamp_to_ns(msg.header.stamp)
            if not t0:
                t0.append(t_ns)
            start, kind = [p for p in _PHASES if (t_ns - t0[0]) * 1e-9 >= p[0]][-1]
            cmd = MotorCommand()
            cmd.header.stamp = ns_to_stamp(t_ns - 500_000_000 if kind == "stale" else t_ns)
            cmd.voltage = {"nan": [float("nan")] * 12, "wrong_length": [1.0] * 7}.get(kind, [2.0 + start] * 12)
            pub.publish(cmd)

        tn.node.create_subscription(TendonState, "/quad/tendon_state",
                                    lambda m: applied.__setitem__(stamp_to_ns(m.header.stamp), np.array(m.command)),
                                    qos.CONTROL)
        tn.node.create_subscription(JointState, "/quad/joint_states", on_joints, qos.CONTROL)
        wait_for(lambda: t0 and max(applied, default=0) - t0[0] > _END_S * 1e9, 60, f"{_END_S} s of states")
        d = _diag(tn, lambda d: int(d["stale_commands"]) >= 20 and int(d["rejected_commands"]) >= 40
                  and int(d["daq_watchdog_trips"]) >= 3, "the refusals and three DAQ watchdog trips counted")
        assert int(d["daq_cmd_rejected"]) == 0  # nothing refused was forwarded
    seen = {(t - t0[0]) * 1e-9: v for t, v in applied.items() if t >= t0[0]}
    for (start, kind), (end, _) in itertools.pairwise(_PHASES):
        if kind == "good":
            continue
        held = [v for t, v in seen.items() if start + 0.01 <= t <= start + 0.05]
        zero = [v for t, v in seen.items() if start + 0.18 <= t < end]  # 0.1 s, plus a loaded machine's latency
        assert held and all(v.min() > 1.0 for v in held), f"{kind}: the last good command holds for a while"
        assert zero and all(not v.any() for v in zero), f"{kind}: motors not at 0 V within the watchdog period"
    procs.stop(bridge)
    out = procs.output(bridge)
    assert "refused since the last good command" in out and "max_command_age" in out
