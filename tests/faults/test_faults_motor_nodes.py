"""Faults on the nodes that drive motors in simulation, each on its own, in lockstep on sim time.

tension_controller (the probe plays the learner and the driver: /clock, /quad/tendon_state,
/quad/activation, one tick at a time) and sim_driver (the probe plays the tension controller:
it answers each joint state with a motor command) get, after good input each time: NaN, inf,
wrong-length and stale-only streams on every input topic, silence (a dead commander), a burst
at 10x the control rate and bad parameter values. Measured on the nodes' own sim time, so a
loaded machine changes nothing: motors at zero within the watchdog period (plus one period
of the watchdog's check and a tick) whenever the commander is dead or sends only garbage,
driven again once good input comes back; no NaN in any motor command or joint state; the node
answers a parameter request at the end.
"""
from __future__ import annotations

import sys
import threading
import time

import numpy as np
import pytest
from conftest import wait_for
from rosgraph_msgs.msg import Clock
from rosnode import TestNode
from sensor_msgs.msg import JointState

from faults.streams import GARBAGE_KINDS, answers, finite, garbage_stamp_ns, garbage_values, refuse_bad_parameters
from g2p_common.names import N_TENDONS, TENDON_NAMES
from g2p_common.qos import CONTROL
from g2p_common.timeutil import ns_to_stamp, stamp_to_ns
from g2p_msgs.msg import Activation, MotorCommand, TendonState

pytestmark = [pytest.mark.ros, pytest.mark.faults]

TICK_NS = 10_000_000  # 100 Hz
WATCHDOG_S = 0.1
PHASE_TICKS = 30  # 0.3 s of sim time per phase: three watchdog periods


def _matched(tn: TestNode, topic: str, timeout_s: float = 30.0) -> None:
    wait_for(lambda: tn.node.count_subscribers(topic) > 0, timeout_s, f"a subscriber on {topic}")


class TensionProbe:
    """Drives tension_controller one tick at a time and keeps every command with the tick it came in."""

    def __init__(self, tn: TestNode) -> None:
        self.tn = tn
        self.t_ns = 100 * 1_000_000_000
        self.lock = threading.Lock()
        self.commands: list[tuple[int, int, np.ndarray]] = []  # (probe tick, stamp, volts)
        n = tn.node
        self.clock = n.create_publisher(Clock, "/clock", CONTROL)
        self.act = n.create_publisher(Activation, "/quad/activation", CONTROL)
        self.state = n.create_publisher(TendonState, "/quad/tendon_state", CONTROL)
        n.create_subscription(MotorCommand, "/quad/motor_command", self._on, CONTROL)

    def _on(self, msg: MotorCommand) -> None:
        with self.lock:
            self.commands.append((self.t_ns, stamp_to_ns(msg.header.stamp), np.array(msg.voltage, dtype=float)))

    def tick(self, activations: list[tuple[int, list[float]]] | None, tension: list[float] | None = None,
             wait_s: float = 0.3, tension_stamp_ns: int | None = None) -> None:
        """One tick: /clock, a tendon state, then ``activations`` ((stamp, values) each); wait for the answer."""
        self.t_ns += TICK_NS
        self.clock.publish(Clock(clock=ns_to_stamp(self.t_ns)))
        ts = TendonState(names=list(TENDON_NAMES), tension=tension if tension is not None else [1.0] * N_TENDONS,
                         command=[0.0] * N_TENDONS)
        ts.header.stamp = ns_to_stamp(self.t_ns if tension_stamp_ns is None else tension_stamp_ns)
        self.state.publish(ts)
        for stamp_ns, values in activations or ():
            a = Activation(activation=values, mode=Activation.BABBLE, trial=0)
            a.header.stamp = ns_to_stamp(stamp_ns)
            self.act.publish(a)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            with self.lock:
                if self.commands and self.commands[-1][1] == self.t_ns:
                    return
            time.sleep(0.002)

    def good(self, ticks: int, level: float = 0.5) -> None:
        for _ in range(ticks):
            self.tick([(self.t_ns + TICK_NS, [level] * N_TENDONS)])

    def since(self, t_ns: int) -> list[tuple[int, int, np.ndarray]]:
        with self.lock:
            return [c for c in self.commands if c[0] >= t_ns]


def _zero_after(cmds: list[tuple[int, int, np.ndarray]], start_ns: int) -> tuple[bool, str]:
    """Every command from the watchdog bound on is 0 V, and so is the last one."""
    bound = start_ns + int((WATCHDOG_S + 0.025) * 1e9) + TICK_NS
    late = [c for c in cmds if c[0] >= bound]
    driven = [c for c in late if not np.all(c[2] == 0.0)]
    if driven:
        return False, f"{len(driven)} of {len(late)} commands from {(bound - start_ns) / 1e9:.3f} s on are not 0 V, " \
                      f"e.g. {driven[0][2][:3]}"
    if not cmds or not np.all(cmds[-1][2] == 0.0):
        return False, "the last command is not 0 V" if cmds else "no command at all after the fault began"
    return True, ""


def test_tension_controller_under_garbage_silence_bursts_and_bad_parameters(procs, faults):
    procs.start([sys.executable, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args",
                 "-p", "use_sim_time:=true", "-p", f"watchdog_timeout:={WATCHDOG_S}"], name="tension_controller")
    node = "/tension_controller"
    with TestNode("fault_probe") as tn:
        p = TensionProbe(tn)
        _matched(tn, "/quad/activation")
        _matched(tn, "/clock")
        wait_for(lambda: tn.node.count_publishers("/quad/motor_command") > 0, 30, "the command publisher")
        time.sleep(0.5)
        p.good(PHASE_TICKS)

        for kind in (*GARBAGE_KINDS, "silence"):
            fault = f"/quad/activation {kind}" if kind != "silence" else "activation commander dead"
            p.good(PHASE_TICKS)
            driven = p.since(p.t_ns - 5 * TICK_NS)
            faults.check(fault, "driven before the fault", bool(driven) and all(c[2].max() > 1.0 for c in driven),
                         "no driven commands before the fault")
            start = p.t_ns + TICK_NS
            for _ in range(PHASE_TICKS):
                if kind == "silence":
                    p.tick(None, wait_s=0.01)
                else:
                    stamp = garbage_stamp_ns(kind, p.t_ns + TICK_NS)
                    p.tick([(stamp, garbage_values(kind, [0.5] * N_TENDONS))], wait_s=0.05)
            time.sleep(0.2)
            held, why = _zero_after(p.since(start), start)
            faults.check(fault, "motors at zero within the watchdog period", held, why)

        # Garbage tension feedback with good activations: never a NaN out.
        for kind in GARBAGE_KINDS:
            start = p.t_ns + TICK_NS
            for _ in range(PHASE_TICKS // 3):
                p.tick([(p.t_ns + TICK_NS, [0.5] * N_TENDONS)], tension=garbage_values(kind, [1.0] * N_TENDONS),
                       tension_stamp_ns=garbage_stamp_ns(kind, p.t_ns + TICK_NS))
            faults.check(f"/quad/tendon_state {kind}", "no NaN in a motor command",
                         all(finite(c[2]) for c in p.since(start)))

        # A burst of ten activations per tick (10x the control rate), then silence.
        p.good(PHASE_TICKS)
        start = p.t_ns + TICK_NS
        for _ in range(PHASE_TICKS):
            base = p.t_ns + TICK_NS
            p.tick([(base + k * TICK_NS // 10, [0.5] * N_TENDONS) for k in range(10)], wait_s=0.05)
        burst = p.since(start)
        faults.check("activation burst 10x", "no NaN in a motor command", all(finite(c[2]) for c in burst))
        faults.check("activation burst 10x", "node still answers", answers(tn, node))
        start = p.t_ns + TICK_NS
        for _ in range(PHASE_TICKS):
            p.tick(None, wait_s=0.01)
        time.sleep(0.2)
        held, why = _zero_after(p.since(start), start)
        faults.check("activation burst 10x", "motors at zero within the watchdog period after it", held, why)

        # Bad parameter values while driven: refused with a reason, the loop goes on.
        p.good(PHASE_TICKS // 2)
        refuse_bad_parameters(tn, node, lambda what, ok, d: faults.check(
            f"{node} bad parameter", f"{what} refused", ok, d))
        start = p.t_ns + TICK_NS
        p.good(PHASE_TICKS // 2)
        after = p.since(start)
        faults.check(f"{node} bad parameter", "still driven, finite", bool(after) and all(
            finite(c[2]) and c[2].max() > 1.0 for c in after))
        with p.lock:
            every = list(p.commands)
        faults.check("every fault", "no NaN in a motor command (tension_controller)", all(finite(c[2]) for c in every))
        faults.check("every fault", "tension_controller still answers", answers(tn, node))
    faults.verify()


class DriverProbe:
    """Answers each of sim_driver's joint states by ``policy(stamp_ns)``: a list of (stamp, volts) to send."""

    def __init__(self, tn: TestNode, policy) -> None:
        self.lock = threading.Lock()
        self.joints: list[JointState] = []
        self.tendons: dict[int, np.ndarray] = {}
        self.policy = policy
        n = tn.node
        self.pub = n.create_publisher(MotorCommand, "/quad/motor_command", CONTROL)
        n.create_subscription(JointState, "/quad/joint_states", self._on_joints, CONTROL)
        n.create_subscription(TendonState, "/quad/tendon_state", self._on_tendon, CONTROL)

    def _on_tendon(self, msg: TendonState) -> None:
        with self.lock:
            self.tendons[stamp_to_ns(msg.header.stamp)] = np.array(msg.command, dtype=float)

    def _on_joints(self, msg: JointState) -> None:
        with self.lock:
            self.joints.append(msg)
        for stamp_ns, volts in self.policy(stamp_to_ns(msg.header.stamp)):
            cmd = MotorCommand(voltage=volts)
            cmd.header.stamp = ns_to_stamp(stamp_ns)
            self.pub.publish(cmd)

    def last_ns(self) -> int:
        with self.lock:
            return stamp_to_ns(self.joints[-1].header.stamp) if self.joints else 0


def test_sim_driver_under_garbage_silence_bursts_and_bad_parameters(procs, faults):
    phase_ns = PHASE_TICKS * TICK_NS
    # Phases of 0.3 s sim time: good, then each fault, good again between them.
    plan = ["good"]
    for kind in (*GARBAGE_KINDS, "silence", "burst"):
        plan += [kind, "good"]
    plan += ["good", "good"]  # bad parameters are set during these
    good_v = [3.0] * N_TENDONS

    def phase(stamp_ns: int) -> str:
        return plan[min(stamp_ns // phase_ns, len(plan) - 1)]

    def policy(stamp_ns: int) -> list[tuple[int, list[float]]]:
        kind = phase(stamp_ns)
        if kind == "good":
            return [(stamp_ns, good_v)]
        if kind == "silence":
            return []
        if kind == "burst":
            return [(stamp_ns, good_v)] * 10
        return [(garbage_stamp_ns(kind, stamp_ns), garbage_values(kind, good_v))]

    node = "/sim_driver"
    with TestNode("fault_probe") as tn:
        p = DriverProbe(tn, policy)
        procs.start([sys.executable, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "-p", "seed:=38",
                     "-p", "clock_mode:=lockstep", "-p", "lockstep_timeout:=0.03",
                     "-p", f"watchdog_timeout:={WATCHDOG_S}"], name="sim_driver")
        wait_for(lambda: p.last_ns() >= (len(plan) - 2) * phase_ns, 120, "the driver's ticks through every phase")
        refuse_bad_parameters(tn, node, lambda what, ok, d: faults.check(
            f"{node} bad parameter", f"{what} refused", ok, d))
        wait_for(lambda: p.last_ns() >= len(plan) * phase_ns, 60, "ticks after the bad parameters")
        faults.check("every fault", "sim_driver still answers", answers(tn, node))
        with p.lock:
            tendons = dict(p.tendons)
            joints = list(p.joints)

    bound_ns = int((WATCHDOG_S + 0.025) * 1e9) + 2 * TICK_NS
    for k, kind in enumerate(plan):
        start, end = k * phase_ns, (k + 1) * phase_ns
        stamps = sorted(t for t in tendons if start <= t < end)
        if kind in (*GARBAGE_KINDS, "silence"):
            fault = f"/quad/motor_command {kind}" if kind != "silence" else "motor commander dead"
            late = [t for t in stamps if t >= start + bound_ns]
            driven = [t for t in late if not np.all(tendons[t] == 0.0)]
            faults.check(fault, "motors at zero within the watchdog period", bool(late) and not driven,
                         f"{len(driven)} of {len(late)} ticks from {bound_ns / 1e9:.2f} s on driven, "
                         f"first at {(driven[0] - start) / 1e9 if driven else 0:.2f} s")
        elif kind == "burst":
            faults.check("motor command burst 10x", "commands applied, finite",
                         bool(stamps) and all(np.allclose(tendons[t], 3.0) for t in stamps[3:]))
        elif k > 0 and plan[k - 1] != "good":
            late = [t for t in stamps if t >= start + 3 * TICK_NS]
            faults.check(f"after /quad/motor_command {plan[k - 1]}", "driven again by good commands",
                         bool(late) and all(np.allclose(tendons[t], 3.0) for t in late))
    faults.check("every fault", "no NaN in a joint state", bool(joints) and all(
        finite(j.position) and finite(j.velocity) and finite(j.effort) for j in joints))
    faults.check("every fault", "no NaN in an applied motor command", all(finite(v) for v in tendons.values()))
    faults.verify()
