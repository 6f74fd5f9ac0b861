"""The wire protocol between the DAQ computer and the learning computer.

Two fixed-size binary frames, little-endian, each one ZeroMQ message of one part, each
ending in a CRC-32 of everything before it (see the package README for the full table):

- STATE (DAQ -> learning computer, once per control tick, PUB/SUB): the versioned header,
  the DAQ sample time, link and safety statistics, 8 encoder counts, 12 tension or current
  readings and the 12 voltages last applied.
- COMMAND / HEARTBEAT (learning computer -> DAQ, PUSH/PULL): the header, the client's id,
  which state it answers (sequence number and DAQ times echoed), a request word (e-stop,
  release, reset) with its id, and 12 amplifier voltages (ignored in a HEARTBEAT).

Everything here is pure (no sockets, no rclpy): encoders, decoders that refuse a bad frame
with a reason (:class:`FrameError`), and :class:`SequenceTracker`, which classifies a stream
of sequence numbers into fresh, lost, duplicated or reordered frames.
"""
from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

MAGIC = b"G2PQ"
VERSION = 1
N_ENCODERS = 8
N_ANALOG = 12
N_MOTORS = 12
U32_UNKNOWN = 0xFFFFFFFF
"""Value of a 32-bit time field that is not known yet (e.g. no round trip measured)."""


class Kind(enum.IntEnum):
    """The frame kinds."""

    STATE = 1
    COMMAND = 2
    HEARTBEAT = 3


class AnalogKind(enum.IntEnum):
    """What the 12 analog readings of a STATE frame are (header flag bits 0-1)."""

    NONE = 0  # no sensor: the readings are NaN
    TENSION_N = 1  # tendon tension, N
    CURRENT_A = 2  # motor current, A


class StateFlag(enum.IntFlag):
    """Header flag bits of a STATE frame beyond the analog kind."""

    SIM_BACKEND = 1 << 2  # the DAQ side is the simulated plant, not hardware


class Fault(enum.IntFlag):
    """Why the DAQ side holds the motors at zero (STATE ``faults`` word)."""

    NONE = 0
    ESTOP = 1 << 0  # e-stop latched; released only by a RELEASE request
    WATCHDOG = 1 << 1  # no command within the watchdog period
    LINK_DOWN = 1 << 2  # the commanding peer disconnected
    RANGE = 1 << 3  # a joint left its allowed range; latched until a RESET request
    BACKEND = 1 << 4  # reading or writing the hardware failed


class Request(enum.IntFlag):
    """Requests a COMMAND or HEARTBEAT frame carries (executed once per ``request_id``)."""

    NONE = 0
    ESTOP = 1 << 0  # latch the e-stop
    RELEASE = 1 << 1  # release a latched e-stop
    RESET = 1 << 2  # put the robot back in its initial state, clear a RANGE fault


class Counter(enum.IntEnum):
    """Indices of the DAQ-side counters carried in every STATE frame."""

    CMD_APPLIED = 0
    CMD_REJECTED = 1  # garbage: size, magic, version, kind, CRC, non-finite values
    CMD_LOST = 2  # gaps in the command sequence of the current client
    CMD_REORDERED = 3  # older than or equal to the last one (dropped)
    CMD_STALE = 4  # addressed to another DAQ session (sent before a restart)
    WATCHDOG_TRIPS = 5
    MISSED_DEADLINES = 6  # ticks whose command had not arrived by the next tick
    OVERRUNS = 7  # ticks that started late by more than one period
    AUTH_FAILURES = 8  # CURVE handshakes refused (wrong or unknown key)


N_COUNTERS = len(Counter)

_HEADER = "<4sBBHII"  # magic, version, kind, flags, session, seq
_STATE = struct.Struct(
    _HEADER
    + "QQI"  # sample_time_ns, tx_time_ns, period_ns
    + "IHHI"  # ack_cmd_seq, ack_request_id, faults, calib_crc
    + "II"  # link_rtt_ns, loop_latency_ns
    + f"{N_COUNTERS}I"
    + f"{N_ENCODERS}i"
    + f"{N_ANALOG}f"
    + f"{N_MOTORS}f"
    + "I"  # crc32
)
_COMMAND = struct.Struct(
    _HEADER
    + "II"  # client_id, ack_state_seq
    + "QQ"  # echo_tx_time_ns, echo_sample_time_ns
    + "HH"  # request_id, requests
    + f"{N_MOTORS}f"
    + "I"  # crc32
)
STATE_SIZE = _STATE.size
COMMAND_SIZE = _COMMAND.size
_HEADER_SIZE = struct.calcsize(_HEADER)


class FrameError(ValueError):
    """A frame that must be refused; ``reason`` is a short key for counting."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass
class StateFrame:
    """One DAQ sample and the DAQ side's view of the link. Times are DAQ clock, ns."""

    session: int
    seq: int
    sample_time_ns: int
    tx_time_ns: int
    period_ns: int
    counts: np.ndarray  # 8 int32 encoder counts, joint order
    analog: np.ndarray  # 12 float, tendon order; meaning set by analog_kind
    applied_v: np.ndarray  # 12 float, the voltages applied after all limits
    analog_kind: AnalogKind = AnalogKind.TENSION_N
    sim_backend: bool = False
    ack_cmd_seq: int = 0
    ack_request_id: int = 0
    faults: Fault = Fault.NONE
    calib_crc: int = 0
    link_rtt_ns: int = U32_UNKNOWN
    loop_latency_ns: int = U32_UNKNOWN
    counters: np.ndarray = field(default_factory=lambda: np.zeros(N_COUNTERS, dtype=np.uint32))


@dataclass
class CommandFrame:
    """Voltages (COMMAND) or just requests and a round-trip probe (HEARTBEAT)."""

    kind: Kind
    session: int  # the DAQ session this frame is meant for (0: none known yet)
    seq: int
    client_id: int
    voltage: np.ndarray  # 12 float, V; zeros in a HEARTBEAT
    ack_state_seq: int = 0
    echo_tx_time_ns: int = 0
    echo_sample_time_ns: int = 0
    request_id: int = 0
    requests: Request = Request.NONE


def _u32(x: int) -> int:
    return int(x) & 0xFFFFFFFF


def _crc(buf: bytes | bytearray | memoryview) -> int:
    return zlib.crc32(buf) & 0xFFFFFFFF


def encode_state(f: StateFrame) -> bytes:
    """Pack a STATE frame.

    Raises:
        struct.error: if a field does not fit its width (a bug on the sending side).
    """
    flags = int(f.analog_kind) | (int(StateFlag.SIM_BACKEND) if f.sim_backend else 0)
    body = _STATE.pack(
        MAGIC, VERSION, Kind.STATE, flags, _u32(f.session), _u32(f.seq),
        int(f.sample_time_ns), int(f.tx_time_ns), _u32(f.period_ns),
        _u32(f.ack_cmd_seq), int(f.ack_request_id) & 0xFFFF, int(f.faults), _u32(f.calib_crc),
        min(_u32_clip(f.link_rtt_ns), U32_UNKNOWN), min(_u32_clip(f.loop_latency_ns), U32_UNKNOWN),
        *(int(c) & 0xFFFFFFFF for c in f.counters),
        *(int(c) for c in f.counts),
        *(float(a) for a in f.analog),
        *(float(v) for v in f.applied_v),
        0,
    )
    return body[:-4] + struct.pack("<I", _crc(body[:-4]))


def _u32_clip(x: int) -> int:
    """A non-negative duration in ns, saturated at the unknown marker."""
    return U32_UNKNOWN if x < 0 else min(int(x), U32_UNKNOWN)


def encode_command(f: CommandFrame) -> bytes:
    """Pack a COMMAND or HEARTBEAT frame.

    Raises:
        ValueError: if the kind is STATE or the voltage is not 12 values.
    """
    if f.kind not in (Kind.COMMAND, Kind.HEARTBEAT):
        raise ValueError(f"a command frame has kind COMMAND or HEARTBEAT, not {f.kind!r}")
    v = np.asarray(f.voltage, dtype=np.float64).reshape(-1)
    if v.size != N_MOTORS:
        raise ValueError(f"a command carries {N_MOTORS} voltages, got {v.size}")
    body = _COMMAND.pack(
        MAGIC, VERSION, int(f.kind), 0, _u32(f.session), _u32(f.seq),
        _u32(f.client_id), _u32(f.ack_state_seq), int(f.echo_tx_time_ns), int(f.echo_sample_time_ns),
        int(f.request_id) & 0xFFFF, int(f.requests),
        *(float(x) for x in v),
        0,
    )
    return body[:-4] + struct.pack("<I", _crc(body[:-4]))


def _check_header(buf: bytes, size: int, kinds: tuple[Kind, ...]) -> tuple:
    if len(buf) < _HEADER_SIZE:
        raise FrameError("size", f"{len(buf)} bytes is shorter than the {_HEADER_SIZE}-byte header")
    magic, version, kind, _, _, _ = struct.unpack_from(_HEADER, buf)
    if magic != MAGIC:
        raise FrameError("magic", f"starts with {magic!r}, not {MAGIC!r}: not a G2P link frame")
    if version != VERSION:
        raise FrameError("version", f"protocol version {version}, this side speaks {VERSION}: update both sides")
    if kind not in kinds:
        raise FrameError("kind", f"frame kind {kind} where {', '.join(k.name for k in kinds)} expected")
    if len(buf) != size:
        raise FrameError("size", f"{len(buf)} bytes, a {Kind(kind).name} frame of version {VERSION} has {size}")
    (crc,) = struct.unpack_from("<I", buf, size - 4)
    if crc != _crc(memoryview(buf)[: size - 4]):
        raise FrameError("crc", "CRC-32 does not match the contents")
    return struct.unpack(_STATE.format if size == STATE_SIZE else _COMMAND.format, buf)


def decode_state(buf: bytes) -> StateFrame:
    """Unpack and check a STATE frame.

    Raises:
        FrameError: on a wrong size, magic, version, kind or CRC (``reason`` says which).
    """
    t = _check_header(buf, STATE_SIZE, (Kind.STATE,))
    flags = t[3]
    i = 6
    sample_ns, tx_ns, period_ns, ack_cmd, ack_req, faults, calib, rtt, loop = t[i:i + 9]
    i += 9
    counters = np.array(t[i:i + N_COUNTERS], dtype=np.uint32)
    i += N_COUNTERS
    counts = np.array(t[i:i + N_ENCODERS], dtype=np.int64)
    i += N_ENCODERS
    analog = np.array(t[i:i + N_ANALOG], dtype=np.float64)
    i += N_ANALOG
    applied = np.array(t[i:i + N_MOTORS], dtype=np.float64)
    try:
        analog_kind = AnalogKind(flags & 0x3)
    except ValueError:
        raise FrameError("flags", f"analog kind {flags & 0x3} is not defined") from None
    return StateFrame(
        session=t[4], seq=t[5], sample_time_ns=sample_ns, tx_time_ns=tx_ns, period_ns=period_ns,
        counts=counts, analog=analog, applied_v=applied, analog_kind=analog_kind,
        sim_backend=bool(flags & StateFlag.SIM_BACKEND), ack_cmd_seq=ack_cmd, ack_request_id=ack_req,
        faults=Fault(faults & 0x1F), calib_crc=calib, link_rtt_ns=rtt, loop_latency_ns=loop, counters=counters,
    )


def decode_command(buf: bytes) -> CommandFrame:
    """Unpack and check a COMMAND or HEARTBEAT frame.

    Raises:
        FrameError: on a wrong size, magic, version, kind or CRC, or non-finite voltages.
    """
    t = _check_header(buf, COMMAND_SIZE, (Kind.COMMAND, Kind.HEARTBEAT))
    voltage = np.array(t[12:12 + N_MOTORS], dtype=np.float64)
    kind = Kind(t[2])
    if kind == Kind.COMMAND and not np.all(np.isfinite(voltage)):
        raise FrameError("non_finite", f"{int(np.count_nonzero(~np.isfinite(voltage)))} voltage(s) NaN or infinite")
    return CommandFrame(
        kind=kind, session=t[4], seq=t[5], client_id=t[6], ack_state_seq=t[7],
        echo_tx_time_ns=t[8], echo_sample_time_ns=t[9], request_id=t[10], requests=Request(t[11] & 0x7),
        voltage=voltage,
    )


class Arrival(enum.Enum):
    """How a sequence number relates to the ones seen before."""

    FIRST = "first"  # first frame of a stream (or of a new session / client)
    NEXT = "next"  # exactly the one expected
    GAP = "gap"  # newer, with frames missing in between (they count as lost)
    OLD = "old"  # a duplicate or an older frame overtaken by a newer one: drop it


class SequenceTracker:
    """Classify the sequence numbers of one stream; 32-bit wrap-around is handled.

    A change of ``stream`` (DAQ session, or client id) restarts the count, so a peer that
    restarts at sequence 1 is not mistaken for a very old frame.
    """

    def __init__(self) -> None:
        self.stream: int | None = None
        self.last: int | None = None
        self.lost = 0
        self.old = 0
        self.received = 0

    def reset(self) -> None:
        self.stream = None
        self.last = None

    def classify(self, stream: int, seq: int) -> tuple[Arrival, int]:
        """Record ``seq`` of ``stream``; return its kind and how many frames it skipped.

        An OLD frame leaves the tracker unchanged (the caller drops it).
        """
        if stream != self.stream or self.last is None:
            self.stream, self.last = stream, seq
            self.received += 1
            return Arrival.FIRST, 0
        delta = (seq - self.last) & 0xFFFFFFFF
        if delta == 0 or delta >= 0x80000000:
            self.old += 1
            return Arrival.OLD, 0
        self.last = seq
        self.received += 1
        if delta == 1:
            return Arrival.NEXT, 0
        self.lost += delta - 1
        return Arrival.GAP, delta - 1
