"""The DAQ side over real ZeroMQ sockets on loopback, with the simulated plant behind it:
states, commands, limits, watchdog, link loss, e-stop, range trip, garbage frames, emulated
network, killing either side mid-run, and the standalone command line."""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import zmq

from g2p_common.names import JOINT_NAMES, TENDON_NAMES
from quad_hw_bridge.calibration import EncoderCalibration
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.loopback import loopback_config, server_thread
from quad_hw_bridge.protocol import (
    CommandFrame,
    Counter,
    Fault,
    Kind,
    Request,
    StateFrame,
    encode_command,
    encode_state,
)

TIMEOUT_S = 20.0  # generous: the machine is shared
FL_M1 = TENDON_NAMES.index("fl_m1")  # flexes the fl hip
FL_HIP = JOINT_NAMES.index("fl_hip")


def _client(cfg, **kw) -> DaqLink:
    return DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint, **kw))


def wait_state(link: DaqLink, pred, what: str, timeout_s: float = TIMEOUT_S, command=None) -> StateFrame:
    """Poll states until ``pred(frame)``; answer each with a heartbeat, as the bridge does,
    and with ``command(frame)`` voltages if given."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for r in link.poll(0.05):
            link.send_heartbeat(r.frame)
            if command is not None:
                link.send_command(command(r.frame), r.frame)
            if pred(r.frame):
                return r.frame
    pytest.fail(f"timed out after {timeout_s} s waiting for {what}")


def _flex_fl_hip(volts: float = 4.0):
    v = np.zeros(12)
    v[FL_M1] = volts
    return lambda frame: v


def test_states_stream_and_a_command_moves_the_joint_its_way():
    cfg = loopback_config()
    cal = EncoderCalibration()
    with server_thread(cfg) as server:
        link = _client(cfg)
        try:
            first = wait_state(link, lambda f: True, "a first state")
            assert first.session == server.session and first.sim_backend
            assert first.faults & Fault.WATCHDOG  # no commander yet: motors held at zero
            later = wait_state(link, lambda f: f.seq >= first.seq + 20, "20 more states")
            # Every seq in between was received or counted lost (a reader held up on a loaded
            # machine gets only the newest frames of what waited).
            assert link.stats.received + link.stats.lost == later.seq - first.seq + 1
            assert link.stats.old == 0 and later.period_ns == 10_000_000
            moved = wait_state(link, lambda f: cal.to_rad(f.counts)[FL_HIP] > 0.3, "fl hip flexing",
                               command=_flex_fl_hip())
            assert moved.applied_v[FL_M1] == pytest.approx(4.0)
            assert moved.analog[FL_M1] > 1.0  # its tendon is pulling
            assert not moved.faults
        finally:
            link.close()


def test_voltage_and_slew_limits_apply_on_the_daq_side():
    cfg = loopback_config(slew_rate=200.0)  # 2 V per 10 ms tick
    with server_thread(cfg):
        link = _client(cfg)
        try:
            wait_state(link, lambda f: True, "a first state")
            f = wait_state(link, lambda f: f.counters[Counter.CMD_APPLIED] >= 3, "three commands applied",
                           command=lambda f: np.full(12, 50.0))
            assert 0 < f.applied_v.max() < 10.0  # slewing up, not jumping
            f = wait_state(link, lambda f: f.applied_v.max() >= 10.0, "the clamp", command=lambda f: np.full(12, 50.0))
            assert f.applied_v.max() == pytest.approx(10.0)
        finally:
            link.close()


def test_watchdog_zeroes_the_motors_when_commands_stop():
    cfg = loopback_config()
    with server_thread(cfg):
        link = _client(cfg)
        try:
            wait_state(link, lambda f: f.applied_v[FL_M1] > 0 and not f.faults, "driven", command=_flex_fl_hip())
            f = wait_state(link, lambda f: f.faults & Fault.WATCHDOG, "the watchdog")
            assert np.all(f.applied_v == 0.0)
            assert f.counters[Counter.WATCHDOG_TRIPS] == 1
            f = wait_state(link, lambda f: not f.faults and f.applied_v[FL_M1] > 0, "recovery", command=_flex_fl_hip())
        finally:
            link.close()


def test_garbage_frames_are_rejected_counted_and_harmless():
    cfg = loopback_config()
    with server_thread(cfg) as server:
        link = _client(cfg)
        try:
            st = wait_state(link, lambda f: True, "a first state")
            good = CommandFrame(kind=Kind.COMMAND, session=st.session, seq=1000, client_id=link.client_id,
                                voltage=np.zeros(12))
            raw = encode_command(good)
            rng = np.random.default_rng(3)
            garbage = [
                raw[:4] + bytes([9]) + raw[5:],  # wrong version (CRC now wrong too: still refused)
                raw[:-3],  # wrong size
                raw + b"x",
                encode_state(st),  # a state frame sent the wrong way
                raw[:20] + bytes([raw[20] ^ 1]) + raw[21:],  # bit flip
                b"",
            ] + [rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes() for _ in range(40)]
            nan = CommandFrame(kind=Kind.COMMAND, session=st.session, seq=1001, client_id=link.client_id,
                               voltage=np.full(12, np.nan))
            garbage.append(encode_command(nan))
            for g in garbage:
                link.send_raw(g)
            link.send_raw([raw, raw])  # two parts
            n = len(garbage) + 1
            f = wait_state(link, lambda f: f.counters[Counter.CMD_REJECTED] >= n, f"{n} rejections")
            assert f.counters[Counter.CMD_REJECTED] == n and f.counters[Counter.CMD_APPLIED] == 0
            reasons = server.stats.rejected_by_reason
            assert reasons.get("version", 0) + reasons.get("crc", 0) >= 2 and reasons["size"] >= 3
            assert reasons["kind"] == 1 and reasons["non_finite"] == 1 and reasons["parts"] == 1
            # Still serving, and valid commands still work.
            wait_state(link, lambda f: f.applied_v[FL_M1] > 0, "a valid command after the garbage",
                       command=_flex_fl_hip())
        finally:
            link.close()


def test_stale_reordered_and_lost_commands_are_counted():
    cfg = loopback_config()
    with server_thread(cfg):
        link = _client(cfg)
        try:
            st = wait_state(link, lambda f: True, "a first state")

            def cmd(seq: int, session: int = st.session) -> bytes:
                return encode_command(CommandFrame(kind=Kind.COMMAND, session=session, seq=seq, client_id=77,
                                                   voltage=np.zeros(12)))

            for data in (cmd(10), cmd(14), cmd(12), cmd(14), cmd(15, session=st.session ^ 1)):
                link.send_raw(data)
            f = wait_state(link, lambda f: f.counters[Counter.CMD_STALE] >= 1, "the stale command")
            assert f.counters[Counter.CMD_LOST] == 3  # 11, 12, 13 missing when 14 came
            assert f.counters[Counter.CMD_REORDERED] == 2  # 12 after 14, 14 again
            assert f.counters[Counter.CMD_APPLIED] == 2
        finally:
            link.close()


def test_estop_latches_until_released_and_reset_does_not_release_it():
    cfg = loopback_config()
    with server_thread(cfg):
        link = _client(cfg)
        drive = _flex_fl_hip()
        try:
            wait_state(link, lambda f: f.applied_v[FL_M1] > 0, "driven", command=drive)
            rid = link.request(Request.ESTOP)
            f = wait_state(link, lambda f: f.ack_request_id == rid, "the e-stop ack", command=drive)
            assert f.faults & Fault.ESTOP
            # Commands keep coming: the motors stay at zero.
            f = wait_state(link, lambda g, s0=f.seq: g.seq >= s0 + 5, "5 more states", command=drive)
            assert f.faults & Fault.ESTOP and np.all(f.applied_v == 0)
            rid = link.request(Request.RESET)
            f = wait_state(link, lambda f: f.ack_request_id == rid, "the reset ack", command=drive)
            f = wait_state(link, lambda g, s0=f.seq: g.seq >= s0 + 5, "5 more states", command=drive)
            assert f.faults & Fault.ESTOP and np.all(f.applied_v == 0)
            rid = link.request(Request.RELEASE)
            wait_state(link, lambda f: f.ack_request_id == rid, "the release ack", command=drive)
            f = wait_state(link, lambda f: f.applied_v[FL_M1] > 0, "driven again", command=drive)
            assert not f.faults & Fault.ESTOP
        finally:
            link.close()


def test_range_trip_latches_until_reset():
    high = list(loopback_config().joint_range_high)
    high[FL_HIP] = 0.3
    cfg = loopback_config(joint_range_high=high)
    cal = EncoderCalibration()
    with server_thread(cfg):
        link = _client(cfg)
        drive = _flex_fl_hip(6.0)
        try:
            f = wait_state(link, lambda f: f.faults & Fault.RANGE, "the range trip", command=drive)
            assert cal.to_rad(f.counts)[FL_HIP] > 0.3
            f = wait_state(link, lambda f: cal.to_rad(f.counts)[FL_HIP] < 0.25, "the leg falling back", command=drive)
            assert f.faults & Fault.RANGE and np.all(f.applied_v == 0)  # latched though back in range
            rid = link.request(Request.RESET)
            f = wait_state(link, lambda f: f.ack_request_id == rid, "the reset ack")
            assert not f.faults & Fault.RANGE
            assert abs(cal.to_rad(f.counts)[FL_HIP]) < 0.1  # the plant is back at its initial pose
        finally:
            link.close()


@pytest.mark.slow
def test_emulated_latency_jitter_and_loss_are_survived():
    cfg = loopback_config(latency=0.002, jitter=0.025, loss=0.1, seed=5)
    with server_thread(cfg):
        link = _client(cfg)
        try:
            f = wait_state(link, lambda f: f.counters[Counter.CMD_APPLIED] >= 150, "150 commands through a bad link",
                           timeout_s=60.0, command=lambda f: np.full(12, 0.5))
            assert link.stats.lost > 0 and link.stats.old > 0  # loss and reordering seen by the client
            assert f.counters[Counter.CMD_LOST] > 0 and f.counters[Counter.CMD_REORDERED] > 0
            assert f.counters[Counter.CMD_REJECTED] == 0
        finally:
            link.close()


COMMANDER = r"""
import sys, numpy as np
from quad_hw_bridge.link import DaqLink, LinkConfig
link = DaqLink(LinkConfig(sys.argv[1], sys.argv[2]))
v = np.zeros(12); v[1] = 4.0
print("commanding", flush=True)
while True:
    for r in link.poll(0.05):
        link.send_command(v, r.frame)
"""


@pytest.mark.processes
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP])
def test_motors_stop_when_the_commander_dies_or_hangs(how, procs):
    cfg = loopback_config(watchdog_timeout=0.05)
    with server_thread(cfg):
        link = _client(cfg)
        try:
            p = procs.start([sys.executable, "-c", COMMANDER, cfg.state_endpoint, cfg.command_endpoint],
                            name="commander")
            wait_state(link, lambda f: f.applied_v[FL_M1] > 0 and not f.faults, "the commander driving")
            p.send_signal(how)
            f = wait_state(link, lambda f: f.faults & (Fault.LINK_DOWN | Fault.WATCHDOG), "the stop")
            assert np.all(f.applied_v == 0)
            if how == signal.SIGKILL:  # the socket closed: noticed at once, before the watchdog
                assert f.faults & Fault.LINK_DOWN
            else:
                p.send_signal(signal.SIGCONT)
        finally:
            link.close()


@pytest.mark.processes
def test_client_follows_a_restarted_daq_server(procs):
    cfg = loopback_config()
    args = [sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim",
            "--set", f"state_endpoint={cfg.state_endpoint}", "--set", f"command_endpoint={cfg.command_endpoint}"]
    server = procs.start(args, name="daq1")
    link = _client(cfg)
    try:
        f1 = wait_state(link, lambda f: f.counters[Counter.CMD_APPLIED] > 5, "the first server",
                        command=_flex_fl_hip())
        server.send_signal(signal.SIGKILL)
        server.wait(10)
        time.sleep(0.3)
        assert link.poll(0.3) == [] and not link.link_up()
        procs.start(args, name="daq2")
        f2 = wait_state(link, lambda f: f.session != f1.session and f.counters[Counter.CMD_APPLIED] > 5,
                        "the restarted server applying commands", command=_flex_fl_hip())
        assert f2.counters[Counter.CMD_REJECTED] == 0
        assert link.stats.sessions == 2
    finally:
        link.close()


@pytest.mark.processes
def test_standalone_command_line_checks_its_settings():
    base = [sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--no-ros"]
    for extra, needle in ((["--set", "control_rate=fast"], "control_rate"),
                          (["--set", "contol_rate=100"], "unknown daq_server setting"),
                          (["--params-file", "/nonexistent.yaml"], "does not exist")):
        r = subprocess.run(base + extra, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert needle in r.stderr


@pytest.mark.processes
def test_standalone_server_stops_on_sigint_with_motors_zero(procs):
    cfg = loopback_config()
    p = procs.start([sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--backend", "sim",
                     "--set", f"state_endpoint={cfg.state_endpoint}",
                     "--set", f"command_endpoint={cfg.command_endpoint}"], name="daq")
    link = _client(cfg)
    try:
        wait_state(link, lambda f: f.applied_v[FL_M1] > 0, "driven", command=_flex_fl_hip())
    finally:
        link.close()
    assert procs.stop(p) == 0
    assert "motors at zero" in procs.output(p)


def test_busy_port_gives_a_clear_error():
    cfg = loopback_config()
    ctx = zmq.Context()
    s = ctx.socket(zmq.PUB)
    s.bind(cfg.state_endpoint)
    try:
        with pytest.raises(zmq.ZMQError):
            with server_thread(cfg):
                pass
    finally:
        s.close(0)
        ctx.term()


def _bad_frame(kind: str, link: DaqLink, st: StateFrame) -> bytes:
    """One refused COMMAND frame of ``kind``, for the DAQ session of ``st``."""
    frame = CommandFrame(kind=Kind.COMMAND, session=st.session, seq=0xFFFF_FFF0, client_id=link.client_id,
                         voltage=np.full(12, 3.0))
    if kind == "nan":
        frame.voltage = np.full(12, np.nan)
    elif kind == "inf":
        frame.voltage = np.full(12, np.inf)
    elif kind == "stale":
        frame.session = st.session ^ 1  # sent before a restart
    elif kind == "reordered":
        frame.seq = 1  # older than the link's own commands
    data = encode_command(frame)
    return data[:-6] if kind == "wrong_length" else data


@pytest.mark.parametrize("kind", ["nan", "inf", "wrong_length", "stale", "reordered"])
def test_a_stream_of_refused_commands_lets_the_watchdog_zero_the_motors(kind, caplog):
    cfg = loopback_config()  # watchdog 50 ms
    counter = {"stale": Counter.CMD_STALE, "reordered": Counter.CMD_REORDERED}.get(kind, Counter.CMD_REJECTED)
    with caplog.at_level("WARNING", logger="quad_hw_bridge.daq"), server_thread(cfg):
        link = _client(cfg)
        try:
            wait_state(link, lambda f: f.applied_v[FL_M1] > 0 and not f.faults, "driven", command=_flex_fl_hip())
            switch_ns = time.monotonic_ns()
            sent = 0
            deadline = time.monotonic() + TIMEOUT_S
            tripped = None
            while tripped is None and time.monotonic() < deadline:
                for r in link.poll(0.05):  # every state answered with a heartbeat and a refused command
                    link.send_heartbeat(r.frame)
                    link.send_raw(_bad_frame(kind, link, r.frame))
                    sent += 1
                    if r.frame.faults & Fault.WATCHDOG and sent > 1:
                        tripped = r.frame
            assert tripped is not None, "the watchdog never tripped"
            assert np.all(tripped.applied_v == 0.0)
            # Sampled at most the timeout plus a tick or two (a loaded machine) after the last good command.
            assert (tripped.sample_time_ns - switch_ns) * 1e-9 <= cfg.watchdog_timeout + 0.05
            f = wait_state(link, lambda f: f.counters[counter] >= sent - 2, f"{sent} refusals counted")
            assert f.counters[Counter.WATCHDOG_TRIPS] == 1
        finally:
            link.close()
    trip = [r.getMessage() for r in caplog.records if "motors to zero: no good command" in r.getMessage()]
    assert len(trip) == 1 and "refused since the last good one" in trip[0], trip


@pytest.mark.processes
def test_log_lines_carry_a_timestamp(procs):
    cfg = loopback_config()
    p = procs.start([sys.executable, "-m", "quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim",
                     "--set", f"state_endpoint={cfg.state_endpoint}", "--set",
                     f"command_endpoint={cfg.command_endpoint}"], name="daq_server")
    deadline = time.monotonic() + TIMEOUT_S
    while "DAQ server session" not in procs.output(p) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert procs.stop(p) == 0
    lines = [ln for ln in procs.output(p).splitlines() if ln.strip()]
    assert lines and all(re.match(r"\[(INFO|WARNING|ERROR)\] \[\d{10}\.\d{6}\] \[daq_server\]: ", ln)
                         for ln in lines), lines
    stamp_s = float(re.match(r"\[\w+\] \[([\d.]+)\]", lines[0]).group(1))
    assert abs(stamp_s - time.time()) < 120
