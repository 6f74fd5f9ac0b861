"""Pure tests of the link protocol and the bridge's cores: frames, sequence tracking,
calibration, safety limits, clock mapping, state decoding, DAQ configuration."""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from quad_hw_bridge import daq_config
from quad_hw_bridge.bridge_core import DaqClockMap, StateDecoder
from quad_hw_bridge.calibration import EncoderCalibration
from quad_hw_bridge.protocol import (
    COMMAND_SIZE,
    STATE_SIZE,
    AnalogKind,
    Arrival,
    CommandFrame,
    Fault,
    FrameError,
    Kind,
    Request,
    SequenceTracker,
    StateFrame,
    decode_command,
    decode_state,
    encode_command,
    encode_state,
)
from quad_hw_bridge.safety import JointRange, VoltageLimiter, VoltageLimits, Watchdog

REPO = Path(__file__).resolve().parents[1]


def _state(**kw) -> StateFrame:
    base = dict(session=0xDEADBEEF, seq=7, sample_time_ns=123_456_789_000, tx_time_ns=123_456_800_000,
                period_ns=10_000_000, counts=np.arange(-4, 4) * 1000, analog=np.linspace(0, 11, 12),
                applied_v=np.linspace(-5, 5, 12), analog_kind=AnalogKind.CURRENT_A, sim_backend=True,
                ack_cmd_seq=6, ack_request_id=3, faults=Fault.ESTOP | Fault.RANGE, calib_crc=42,
                link_rtt_ns=250_000, loop_latency_ns=2_000_000, counters=np.arange(9, dtype=np.uint32))
    base.update(kw)
    return StateFrame(**base)


def _command(**kw) -> CommandFrame:
    base = dict(kind=Kind.COMMAND, session=0xDEADBEEF, seq=11, client_id=99, voltage=np.linspace(-9, 9, 12),
                ack_state_seq=7, echo_tx_time_ns=5, echo_sample_time_ns=4, request_id=2,
                requests=Request.ESTOP | Request.RESET)
    base.update(kw)
    return CommandFrame(**base)


def _recrc(buf: bytes) -> bytes:
    return buf[:-4] + struct.pack("<I", zlib.crc32(buf[:-4]) & 0xFFFFFFFF)


def test_state_frame_round_trip():
    f = _state()
    data = encode_state(f)
    assert len(data) == STATE_SIZE
    g = decode_state(data)
    for name in ("session", "seq", "sample_time_ns", "tx_time_ns", "period_ns", "analog_kind", "sim_backend",
                 "ack_cmd_seq", "ack_request_id", "faults", "calib_crc", "link_rtt_ns", "loop_latency_ns"):
        assert getattr(g, name) == getattr(f, name), name
    np.testing.assert_array_equal(g.counts, f.counts)
    np.testing.assert_allclose(g.analog, f.analog, rtol=1e-6)
    np.testing.assert_allclose(g.applied_v, f.applied_v, rtol=1e-6)
    np.testing.assert_array_equal(g.counters, f.counters)


def test_command_frame_round_trip():
    f = _command()
    data = encode_command(f)
    assert len(data) == COMMAND_SIZE
    g = decode_command(data)
    for name in ("kind", "session", "seq", "client_id", "ack_state_seq", "echo_tx_time_ns", "echo_sample_time_ns",
                 "request_id", "requests"):
        assert getattr(g, name) == getattr(f, name), name
    np.testing.assert_allclose(g.voltage, f.voltage, rtol=1e-6)


def test_little_endian_layout_is_fixed():
    data = encode_command(_command())
    assert data[:4] == b"G2PQ" and data[4] == 1 and data[5] == Kind.COMMAND
    assert struct.unpack_from("<I", data, 8)[0] == 0xDEADBEEF  # session, little-endian


@pytest.mark.parametrize("mutate,reason", [
    (lambda b: _recrc(b[:4] + bytes([2]) + b[5:]), "version"),
    (lambda b: _recrc(b"XXXX" + b[4:]), "magic"),
    (lambda b: b[:-1], "size"),
    (lambda b: b + b"\0", "size"),
    (lambda b: b[:10], "size"),
    (lambda b: b[:30] + bytes([b[30] ^ 0xFF]) + b[31:], "crc"),
    (lambda b: _recrc(b[:5] + bytes([Kind.STATE]) + b[6:]), "kind"),
])
def test_bad_command_frames_are_refused_with_a_reason(mutate, reason):
    with pytest.raises(FrameError) as info:
        decode_command(mutate(encode_command(_command())))
    assert info.value.reason == reason


def test_non_finite_voltage_is_refused():
    v = np.zeros(12)
    v[3] = np.nan
    with pytest.raises(FrameError) as info:
        decode_command(encode_command(_command(voltage=v)))
    assert info.value.reason == "non_finite"


def test_a_state_frame_is_not_a_command():
    with pytest.raises(FrameError):
        decode_command(encode_state(_state()))
    with pytest.raises(FrameError):
        decode_state(encode_command(_command()))


def test_random_bytes_are_always_refused_never_crash():
    rng = np.random.default_rng(1)
    good = encode_command(_command())
    for i in range(3000):
        n = [COMMAND_SIZE, STATE_SIZE, int(rng.integers(0, 300))][i % 3]
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        if i % 5 == 0:
            data = good[:16] + data[16:]  # a valid header in front of garbage
        for decode in (decode_command, decode_state):
            with pytest.raises(FrameError):
                decode(data)


def test_sequence_tracker_classifies_loss_reorder_duplicates_and_restarts():
    t = SequenceTracker()
    assert t.classify(1, 10) == (Arrival.FIRST, 0)
    assert t.classify(1, 11) == (Arrival.NEXT, 0)
    assert t.classify(1, 14) == (Arrival.GAP, 2)
    assert t.classify(1, 13) == (Arrival.OLD, 0)
    assert t.classify(1, 14) == (Arrival.OLD, 0)
    assert t.classify(2, 1) == (Arrival.FIRST, 0)  # a new session starts over
    assert (t.lost, t.old) == (2, 2)
    t.classify(3, 0xFFFFFFFF)
    assert t.classify(3, 0) == (Arrival.NEXT, 0)  # wrap-around


def test_calibration_round_trip_offsets_and_directions():
    cal = EncoderCalibration(8192, (100, -50, 0, 0, 7, 0, 0, 1), (1, -1, 1, 1, -1, 1, 1, -1))
    q = np.array([0.5, -0.3, 0.0, 1.2, -0.9, 1.8, 0.1, -0.05])
    np.testing.assert_allclose(cal.to_rad(cal.to_counts(q)), q, atol=cal.rad_per_count)
    assert cal.to_counts(np.zeros(8))[0] == 100
    assert cal.to_rad(np.array([100 + 2048, 0, 0, 0, 0, 0, 0, 0]))[0] == pytest.approx(np.pi / 2)
    assert cal.fingerprint() != EncoderCalibration().fingerprint()
    with pytest.raises(ValueError, match="direction"):
        EncoderCalibration(8192, (0,) * 8, (1, 0, 1, 1, 1, 1, 1, 1))


def test_voltage_limiter_clamps_and_slews():
    lim = VoltageLimiter(VoltageLimits(max_abs_v=10.0, slew_v_per_s=1000.0), max_dt_s=0.01)
    out = lim.apply(np.full(12, 50.0), 0.0)
    np.testing.assert_array_equal(out, 10.0)  # clamped to 10, and 10 V is one 10 ms step of slew
    out = lim.apply(np.full(12, -10.0), 0.005)
    np.testing.assert_allclose(out, 5.0)  # 1000 V/s * 5 ms = 5 V down
    assert lim.clamped == 1 and lim.slewed == 1
    np.testing.assert_array_equal(lim.zero(0.006), 0.0)
    out = lim.apply(np.full(12, 10.0), 5.0)  # long after the stop: still one step's worth
    np.testing.assert_allclose(out, 10.0)
    slow = VoltageLimiter(VoltageLimits(slew_v_per_s=100.0), max_dt_s=0.01)
    np.testing.assert_allclose(slow.apply(np.full(12, 8.0), 100.0), 1.0)  # first command ramps too
    with pytest.raises(ValueError):
        VoltageLimits(max_abs_v=12.0)


def test_watchdog_expires_and_counts_trips():
    w = Watchdog(0.05)
    assert w.check(0.0)  # never fed: expired
    w.feed(1.0)
    assert not w.check(1.04)
    assert w.check(1.06) and w.trips == 1
    assert w.check(1.5) and w.trips == 1  # one trip per silence
    w.feed(2.0)
    assert not w.check(2.01)


def test_joint_range_flags_out_of_range_and_nan():
    r = JointRange()
    q = np.zeros(8)
    assert r.violations(q).size == 0
    q[3], q[6] = 2.5, np.nan
    assert list(r.violations(q)) == [3, 6]


def test_clock_map_is_monotonic_and_follows_the_fastest_frame():
    m = DaqClockMap(drift_ppm=0.0)
    assert m.map(1_000, 51_000) == 51_000
    assert m.map(2_000, 60_000) == 52_000  # a slower frame does not move the offset
    assert m.map(3_000, 43_000) == 52_001 and m.offset_ns == 40_000  # a faster one lowers it, stamps never go back
    assert m.map(20_000, 60_500) == 60_000  # later samples use the lower offset


def test_state_decoder_fills_lost_samples_so_velocity_is_right():
    cal = EncoderCalibration()
    speed = 1.0  # rad/s on every joint

    def frames(skip_every: int | None) -> np.ndarray:
        dec = StateDecoder(cal, 0.01, 20.0, 5.2)
        v = None
        k = 0
        skipped = 0
        while k < 200:
            if skip_every and k % skip_every == 0 and k:
                skipped += 1
                k += 1
                continue
            f = _state(counts=cal.to_counts(np.full(8, speed * 0.01 * k)), analog_kind=AnalogKind.TENSION_N)
            v = dec.decode(f, skipped, k * 0.01).velocity
            skipped = 0
            k += 1
        return v

    np.testing.assert_allclose(frames(None), speed, rtol=0.02)
    np.testing.assert_allclose(frames(7), speed, rtol=0.02)


def test_state_decoder_turns_current_into_tension():
    dec = StateDecoder(EncoderCalibration(), 0.01, 20.0, 5.2)
    analog = np.full(12, 1.0)
    analog[0] = -0.5  # a motor unwinding: no tension
    s = dec.decode(_state(analog=analog, analog_kind=AnalogKind.CURRENT_A), 0, 0.0)
    assert s.tension[0] == 0.0 and s.tension[1] == pytest.approx(5.2)
    s = dec.decode(_state(analog_kind=AnalogKind.NONE), 0, 0.01)
    assert np.isnan(s.tension).all() and np.isnan(s.effort).all()


def test_daq_config_rejects_bad_settings_with_reasons():
    with pytest.raises(ValueError, match="backend"):
        daq_config.build({"backend": "labview"})
    with pytest.raises(ValueError, match="unknown daq_server setting"):
        daq_config.build({"contol_rate": 100})
    with pytest.raises(ValueError, match="ni_ao_channels"):
        daq_config.build({"ni_ao_channels": ["Dev1/ao0"] * 12})
    with pytest.raises(ValueError, match="sim backend only"):
        daq_config.build({"backend": "nidaqmx", "jitter": 0.001})
    with pytest.raises(ValueError, match="watchdog_timeout"):
        daq_config.build({"watchdog_timeout": 0})
    with pytest.raises(FileNotFoundError):
        daq_config.load_params_file("/nonexistent/daq.yaml")
    assert daq_config.parse_set(["direction=[1,-1,1,1,1,1,1,1]"]) == {"direction": [1, -1, 1, 1, 1, 1, 1, 1]}


@pytest.mark.parametrize("name", ["daq_sim.yaml", "daq_nidaqmx.yaml"])
def test_shipped_daq_params_files_are_valid(name):
    params = daq_config.load_params_file(REPO / "config" / name)
    cfg = daq_config.build(params)
    assert cfg.backend == name[4:-5]
