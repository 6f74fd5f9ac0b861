"""Faults on the hardware path: hw_bridge over DDS, daq_server (sim backend) over ZeroMQ, in real time.

The probe plays the tension controller (it answers each joint state with a motor command)
and watches what the DAQ side applies with a listen-only link. After good commands each
time: NaN, inf, wrong-length and stale-only streams and silence on /quad/motor_command, a
burst at 10x the control rate, bad hw_bridge parameters, hw_bridge killed with kill -9 and
started again, the DAQ link cut (daq_server stopped with SIGSTOP, then continued) and the
daq_server killed and started again. Invariants: what the DAQ applies is zero within its
watchdog period (judged on the DAQ's own sample times, plus a margin for the probe's view of
when the fault began) whenever the commander is dead or sends only garbage; driven again once
good commands flow again; no NaN in a joint state; hw_bridge answers throughout.
"""
from __future__ import annotations

import signal
import sys
import threading
import time

import numpy as np
import pytest
from conftest import wait_for
from rosnode import TestNode
from sensor_msgs.msg import JointState

from faults.streams import GARBAGE_KINDS, answers, finite, garbage_stamp_ns, garbage_values, refuse_bad_parameters
from g2p_common.names import N_TENDONS
from g2p_common.qos import CONTROL
from g2p_common.timeutil import ns_to_stamp, stamp_to_ns
from g2p_msgs.msg import MotorCommand
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.loopback import free_tcp_endpoint

pytestmark = [
    pytest.mark.ros, pytest.mark.faults,
    pytest.mark.timing(reason="the DAQ runs in real time at 500 Hz; motors at zero is judged on its sample times "
                       "with a 0.1 s margin for when the probe saw a fault begin, which a loaded machine can exceed"),
]

DAQ_WATCHDOG_S = 0.05
MARGIN_S = 0.1  # the probe's view of when a fault began may lag the DAQ by this much on a loaded machine
FAULT_S = 0.5
GOOD_V = 3.0
CUT_S = 3.0  # the DAQ link cut lasts this long


class Observer:
    """Listens to the DAQ's state frames in a thread.

    Each frame kept: (sample time, applied volts, session, sequence number, sequence number of
    the last command the DAQ applied, 0 for none yet in this session).
    """

    def __init__(self, state: str, command: str) -> None:
        self.link = DaqLink(LinkConfig(state, command))
        self.lock = threading.Lock()
        self.frames: list[tuple[int, np.ndarray, int, int, int]] = []
        self._run = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while self._run:
            for r in self.link.poll(0.05):
                with self.lock:
                    self.frames.append((r.frame.sample_time_ns, np.array(r.frame.applied_v, dtype=float),
                                        r.frame.session, r.frame.seq, r.frame.ack_cmd_seq))

    def mark(self) -> tuple[int, int]:
        """(index of the next frame, sample time of the last one): where a fault begins."""
        with self.lock:
            return len(self.frames), (self.frames[-1][0] if self.frames else 0)

    def since(self, index: int) -> list[tuple[int, np.ndarray, int, int, int]]:
        with self.lock:
            return self.frames[index:]

    def driven(self, since: int = 0) -> bool:
        """True if the last frame (at or after index ``since``) drives the motors."""
        with self.lock:
            return len(self.frames) > since and self.frames[-1][1].max() > 0.5 * GOOD_V

    def close(self) -> None:
        self._run = False
        self._thread.join(5)
        self.link.close()


class Commander:
    """Answers each joint state by ``mode``: good, a garbage kind, silence or a burst of ten."""

    def __init__(self, tn: TestNode) -> None:
        self.mode = "good"
        self.lock = threading.Lock()
        self.joints: list[JointState] = []
        self._pub = tn.node.create_publisher(MotorCommand, "/quad/motor_command", CONTROL)
        tn.node.create_subscription(JointState, "/quad/joint_states", self._on, CONTROL)

    def _on(self, msg: JointState) -> None:
        with self.lock:
            self.joints.append(msg)
        stamp = stamp_to_ns(msg.header.stamp)
        mode = self.mode
        good = [GOOD_V] * N_TENDONS
        if mode == "silence":
            return
        sends = [(stamp, good)] * (10 if mode == "burst" else 1) if mode in ("good", "burst") else \
            [(garbage_stamp_ns(mode, stamp), garbage_values(mode, good))]
        for s, v in sends:
            cmd = MotorCommand(voltage=v)
            cmd.header.stamp = ns_to_stamp(s)
            self._pub.publish(cmd)


def _zero_after(frames, t0_ns: int) -> tuple[bool, str]:
    bound = t0_ns + int((DAQ_WATCHDOG_S + MARGIN_S) * 1e9)
    late = [f for f in frames if f[0] >= bound]
    driven = [f for f in late if not np.all(f[1] == 0.0)]
    if not late:
        return False, "no DAQ frame after the bound"
    return not driven, f"{len(driven)} of {len(late)} frames driven after {DAQ_WATCHDOG_S + MARGIN_S:.2f} s"


def test_hw_bridge_and_daq_under_garbage_kills_and_a_cut_link(procs, faults):
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    daq_args = [sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim",
                "--set", f"state_endpoint={state}", "--set", f"command_endpoint={command}",
                "--set", f"watchdog_timeout={DAQ_WATCHDOG_S}", "--set", "rt_priority=0"]
    bridge_args = [sys.executable, "-m", "quad_hw_bridge.hw_bridge_node", "--ros-args", "-p",
                   f"state_endpoint:={state}", "-p", f"command_endpoint:={command}", "-p", "rt_priority:=0"]
    daq = procs.start(daq_args, name="daq_server")
    bridge = procs.start(bridge_args, name="hw_bridge")
    node = "/hw_bridge"
    obs = Observer(state, command)
    procs_of = {"bridge": bridge}

    def until_driven(tn: TestNode, since: int, timeout_s: float) -> bool:
        """Wait until the DAQ is driven again; give up at once if hw_bridge has exited."""
        tn.wait_until(lambda: obs.driven(since) or procs_of["bridge"].poll() is not None, timeout_s)
        return obs.driven(since)

    def bridge_answers(tn: TestNode, timeout_s: float = 20.0) -> bool:
        return procs_of["bridge"].poll() is None and answers(tn, node, timeout_s=timeout_s)

    try:
        with TestNode("fault_probe") as tn:
            cmdr = Commander(tn)
            wait_for(obs.driven, 60, "the DAQ driven through the bridge")

            for kind in (*GARBAGE_KINDS, "silence"):
                fault = f"/quad/motor_command {kind} (hw_bridge)" if kind != "silence" else "hw_bridge's commander dead"
                cmdr.mode = "good"
                start, _ = obs.mark()
                ok = until_driven(tn, start, 10)
                faults.check(fault, "driven before the fault", bool(ok))
                index, t0 = obs.mark()
                cmdr.mode = kind
                time.sleep(FAULT_S)
                held, why = _zero_after(obs.since(index), t0)
                faults.check(fault, "motors at zero within the watchdog period", held, why)

            cmdr.mode = "burst"
            time.sleep(FAULT_S)
            faults.check("motor command burst 10x (hw_bridge)", "driven, finite", obs.driven())
            faults.check("motor command burst 10x (hw_bridge)", "node still answers", bridge_answers(tn))
            cmdr.mode = "good"
            refuse_bad_parameters(tn, node, lambda what, ok, d: faults.check(
                f"{node} bad parameter", f"{what} refused", ok, d))
            start, _ = obs.mark()
            faults.check(f"{node} bad parameter", "still driven", until_driven(tn, start, 10))

            # hw_bridge killed while driving, then started again.
            index, t0 = obs.mark()
            bridge.send_signal(signal.SIGKILL)
            bridge.wait(10)
            time.sleep(FAULT_S)
            held, why = _zero_after(obs.since(index), t0)
            faults.check("hw_bridge kill -9", "motors at zero within the watchdog period", held, why)
            bridge = procs_of["bridge"] = procs.start(bridge_args, name="hw_bridge_again")
            start, _ = obs.mark()
            faults.check("hw_bridge kill -9", "driven again after a restart",
                         until_driven(tn, start, 60), f"hw_bridge exit status {bridge.poll()}")

            # The DAQ link cut (daq_server stopped) and restored.
            # Longer than hw_bridge's reconnect_after (2 s): the bridge rebuilds its sockets meanwhile.
            daq.send_signal(signal.SIGSTOP)
            t_cut = time.monotonic()
            time.sleep(1.0)
            faults.check("DAQ link cut", "hw_bridge still answers", bridge_answers(tn, timeout_s=10))
            with cmdr.lock:
                n_cut = len(cmdr.joints)
            time.sleep(0.5)
            with cmdr.lock:
                made_up = len(cmdr.joints) - n_cut
            faults.check("DAQ link cut", "no joint state made up while cut", made_up <= 1, f"{made_up} during the cut")
            time.sleep(max(0.0, CUT_S - (time.monotonic() - t_cut)))
            index, _ = obs.mark()
            daq.send_signal(signal.SIGCONT)
            faults.check("DAQ link cut", "driven again once restored",
                         until_driven(tn, index, 30))
            faults.check("DAQ link cut", "hw_bridge survives it", bridge.poll() is None,
                         f"hw_bridge exited with status {bridge.poll()}")
            after = obs.since(index)
            # The DAQ's first frames after the cut: its last command is older than the watchdog.
            first = after[0] if after else None
            stamp_gap = (first[0] - (obs.frames[index - 1][0] if index else 0)) if first else 0
            faults.check("DAQ link cut", "motors at zero when the DAQ wakes after more than its watchdog",
                         first is not None and (stamp_gap < 0.2e9 or np.all(first[1] == 0.0)),
                         f"first frame after the cut drives {first[1][:3] if first else None}")

            # The DAQ server killed and started again.
            daq.send_signal(signal.SIGKILL)
            daq.wait(10)
            faults.check("daq_server kill -9", "hw_bridge still answers", bridge_answers(tn, timeout_s=10))
            index, _ = obs.mark()
            daq = procs.start(daq_args, name="daq_server_again")
            faults.check("daq_server kill -9", "driven again after a restart",
                         until_driven(tn, index, 60))
            # The listen-only link may join the new session after the bridge's first commands
            # (ZeroMQ reconnects in its own time), so the frames it sees are judged by what the
            # DAQ had received: none applies volts before the session's first command.
            new = obs.since(index)
            session = new[-1][2] if new else None
            early = [f for f in new if f[2] == session and f[4] == 0]
            early_driven = [f for f in early if not np.all(f[1] == 0.0)]
            faults.check("daq_server kill -9", "a new DAQ session applies nothing before its first command",
                         bool(new) and not early_driven,
                         f"{len(early_driven)} of {len(early)} frames before the first command driven; first frame "
                         f"seen: seq {new[0][3] if new else None}, {new[0][1][:3] if new else None}")
            with cmdr.lock:
                joints = list(cmdr.joints)
            # Effort is NaN by the bridge's convention where it is not measured (g2p_common.messages).
            bad = [(k, f) for k, j in enumerate(joints) for f in ("position", "velocity") if not finite(getattr(j, f))]
            faults.check("every fault", "no NaN in a joint state's angles or velocities (hw_bridge)",
                         bool(joints) and not bad, f"{len(bad)} of {len(joints)}: {bad[:3]}")
            faults.check("every fault", "no NaN applied by the DAQ", all(finite(f[1]) for f in obs.since(0)))
            faults.check("every fault", "hw_bridge still answers", bridge_answers(tn),
                         f"hw_bridge exit status {bridge.poll()}")
    finally:
        obs.close()
    faults.verify()
