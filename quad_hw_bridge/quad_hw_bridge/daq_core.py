"""The DAQ-side loop: sample, publish, apply commands, keep the motors safe. No rclpy.

Every control period the loop reads the encoders and analog inputs, checks the joint
range, and publishes one STATE frame. Between ticks it waits on the command socket and
applies each valid COMMAND at once (voltage and slew limits first). It puts the motors to
zero when

- no good command arrived within ``watchdog_timeout`` (default 50 ms): frames refused (garbage,
  NaN, wrong size), addressed to another session (stale) or older than the last one do not
  feed it; the warning says how many came since the last good command,
- the commanding peer disconnects (socket monitor),
- a joint leaves its allowed range (latched until a RESET request),
- an e-stop request arrives (latched until a RELEASE request),
- reading or writing the I/O fails (latched until a RESET request).

Frames that fail to decode are counted by reason and logged at a limited rate; nothing a
peer sends can stop the loop. See the package README for the protocol.
"""
from __future__ import annotations

import heapq
import logging
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zmq
from zmq.utils.monitor import parse_monitor_message

from g2p_common.names import JOINT_NAMES, N_TENDONS
from quad_hw_bridge.daq_backend import DaqBackend, DaqBackendError
from quad_hw_bridge.daq_config import DaqServerConfig
from quad_hw_bridge.protocol import (
    U32_UNKNOWN,
    Arrival,
    CommandFrame,
    Counter,
    Fault,
    FrameError,
    Kind,
    Request,
    SequenceTracker,
    StateFrame,
    decode_command,
    encode_state,
)
from quad_hw_bridge.realtime import RealtimeState, apply_realtime, realtime_context, release_realtime, wait_until
from quad_hw_bridge.safety import VoltageLimiter, Watchdog
from quad_hw_bridge.transport import ServerCurve, ServerSockets

log = logging.getLogger("quad_hw_bridge.daq")

LATCHED_FAULTS = Fault.ESTOP | Fault.RANGE | Fault.BACKEND
STOP_FAULTS = LATCHED_FAULTS | Fault.WATCHDOG | Fault.LINK_DOWN


class RateLimitedLog:
    """Log a message at most once per ``period_s`` per key, with the count suppressed."""

    def __init__(self, logger: logging.Logger, period_s: float = 1.0) -> None:
        self._log = logger
        self._period_s = period_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, key: str, msg: str, now_s: float) -> None:
        last = self._last.get(key)
        if last is not None and now_s - last < self._period_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now_s
        self._log.warning("%s%s", msg, f" ({n} more like it suppressed)" if n else "")


class LinkEmulator:
    """Delays (latency + uniform jitter) and drops frames of one direction; seeded.

    With jitter larger than the frame interval, frames can overtake each other, as on a
    congested network; the protocol's sequence numbers let both sides drop the older one.
    """

    def __init__(self, latency_s: float, jitter_s: float, loss: float, seed: int) -> None:
        self.latency_s = latency_s
        self.jitter_s = jitter_s
        self.loss = loss
        self._rng = random.Random(seed)
        self._heap: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.dropped = 0

    @property
    def active(self) -> bool:
        return bool(self.latency_s or self.jitter_s or self.loss)

    def push(self, frame: bytes, now_s: float) -> None:
        if self.loss and self._rng.random() < self.loss:
            self.dropped += 1
            return
        release = now_s + self.latency_s + (self._rng.uniform(0.0, self.jitter_s) if self.jitter_s else 0.0)
        self._n += 1
        heapq.heappush(self._heap, (release, self._n, frame))

    def pop_due(self, now_s: float) -> list[bytes]:
        out = []
        while self._heap and self._heap[0][0] <= now_s:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def next_release_s(self) -> float | None:
        return self._heap[0][0] if self._heap else None


@dataclass
class DaqStats:
    """What the loop counts; copied into every STATE frame."""

    counters: np.ndarray = field(default_factory=lambda: np.zeros(len(Counter), dtype=np.int64))
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    rt_refused: int = 0  # real-time settings the OS refused (each logged at start)
    link_rtt_ns: int = U32_UNKNOWN
    loop_latency_ns: int = U32_UNKNOWN
    ticks: int = 0

    def bump(self, c: Counter, n: int = 1) -> None:
        self.counters[c] += n


class DaqServer:
    """The DAQ program's core: owns the sockets and the backend, runs the loop.

    Args:
        cfg: the validated configuration.
        backend_factory: builds the backend given the loop's start time (s, monotonic).
        clock_ns: the monotonic clock (ns); injectable for tests.
        ctx: ZeroMQ context (a new one by default).

    Raises:
        zmq.ZMQError: if an endpoint cannot be bound.
        DaqBackendError: if the backend cannot be set up.
    """

    def __init__(self, cfg: DaqServerConfig, backend_factory: Callable[[float], DaqBackend],
                 clock_ns: Callable[[], int] = time.monotonic_ns, ctx: zmq.Context | None = None) -> None:
        self.cfg = cfg
        self._clock_ns = clock_ns
        self._own_ctx = ctx is None
        self._ctx_refused: list[str] = []
        if ctx is None:  # our own: its I/O threads at the loop's priority
            ctx, self._ctx_refused = realtime_context(cfg.rt_priority, "DAQ ZeroMQ", log)
        self.ctx = ctx
        self.session = random.SystemRandom().randrange(1, 0xFFFFFFFF)
        self.period_ns = round(1e9 / cfg.control_rate)
        self.calib = cfg.calibration()
        self.joint_range = cfg.joint_range()
        self.limiter = VoltageLimiter(cfg.limits(), max_dt_s=cfg.period_s)
        self.watchdog = Watchdog(cfg.watchdog_timeout)
        self.stats = DaqStats()
        self._rlog = RateLimitedLog(log)
        self.faults = Fault.WATCHDOG
        self._seq = 0
        self._client_id: int | None = None
        self._cmd_seq = SequenceTracker()
        self._ack_cmd_seq = 0
        self._last_request_id = 0
        self._answered_seq = 0  # newest state seq a command has answered
        self._stop = threading.Event()
        self._local_estop: str | None = None
        self._peers = 0
        self.refused_since_good = 0  # command frames refused, stale or reordered since the last good one
        self.rt = RealtimeState()
        seed = int(cfg.seed)
        self._emu_out = LinkEmulator(cfg.latency, cfg.jitter, cfg.loss, seed * 2 + 1)
        self._emu_in = LinkEmulator(cfg.latency, cfg.jitter, cfg.loss, seed * 2 + 2)
        curve = ServerCurve(cfg.curve_server_secret_file, cfg.curve_clients_dir) if cfg.curve_enabled else None
        self.sockets = ServerSockets(self.ctx, cfg.state_endpoint, cfg.command_endpoint, curve)
        try:
            self.t0_ns = self._clock_ns()
            self.backend = backend_factory(self.t0_ns * 1e-9)
        except BaseException:
            self.sockets.close()
            raise
        self.analog = np.full(N_TENDONS, np.nan)
        self.counts = np.zeros(len(JOINT_NAMES), dtype=np.int64)
        self._poller = zmq.Poller()
        self._poller.register(self.sockets.pull, zmq.POLLIN)
        self._poller.register(self.sockets.monitor, zmq.POLLIN)
        self._poller.register(self.sockets.pub_monitor, zmq.POLLIN)
        log.info("DAQ server session %08x: states on %s, commands on %s, %g Hz, backend %s%s",
                 self.session, cfg.state_endpoint, cfg.command_endpoint, cfg.control_rate, cfg.backend,
                 ", CURVE on" if curve else "")

    # --- control ----------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask the loop to end (thread-safe); it zeroes the motors on the way out."""
        self._stop.set()

    def engage_estop(self, why: str) -> None:
        """Latch the e-stop from the DAQ side itself (thread- and signal-safe; acted on by the loop)."""
        self._local_estop = why

    def run(self, max_ticks: int | None = None) -> None:
        """Run until :meth:`stop` (or ``max_ticks`` ticks), then close everything.

        The calling thread becomes the loop thread: it gets the configured real-time
        settings (``rt_priority``, ``rt_cpu``, ``lock_memory``, ``gc_freeze``) first.
        """
        try:
            self.rt = apply_realtime(self.cfg.realtime(), "DAQ loop thread", log)
            self.rt.refused += self._ctx_refused
            self.stats.rt_refused = len(self.rt.refused)
            busy_ns = round(self.cfg.busy_wait * 1e9)
            collect_every = max(1, round(self.cfg.control_rate / 10))  # young gc 10 times a second
            next_tick_ns = self._clock_ns()
            while not self._stop.is_set():
                now_ns = self._clock_ns()
                if self._local_estop is not None:
                    why, self._local_estop = self._local_estop, None
                    self._fault(Fault.ESTOP, f"e-stop engaged on the DAQ side ({why})", now_ns * 1e-9)
                if now_ns >= next_tick_ns:
                    late_ns = now_ns - next_tick_ns
                    self._tick(now_ns, next_tick_ns if late_ns <= self.period_ns else now_ns)
                    next_tick_ns += self.period_ns
                    if late_ns > self.period_ns:
                        self.stats.bump(Counter.OVERRUNS)
                        next_tick_ns = now_ns + self.period_ns  # skip, do not burst to catch up
                    if max_ticks is not None and self.stats.ticks >= max_ticks:
                        break
                    if self.stats.ticks % collect_every == 0:
                        self.rt.collect()  # after the state went out: the loop's slack time
                    continue
                wake_ns = next_tick_ns
                for emu in (self._emu_in, self._emu_out):
                    r = emu.next_release_s()
                    if r is not None:
                        wake_ns = min(wake_ns, int(r * 1e9))
                events = wait_until(self._poller, wake_ns, busy_ns, self._clock_ns)
                now_ns = self._clock_ns()
                if now_ns >= next_tick_ns and self.backend.samples_on_schedule:
                    # Woken late: sample first, so that the plant is read at the scheduled
                    # instant before a command that arrived after it is applied.
                    continue
                if self.sockets.monitor in events:
                    self._drain_monitor(self.sockets.monitor, now_ns)
                if self.sockets.pub_monitor in events:
                    self._drain_monitor(self.sockets.pub_monitor, now_ns)
                if self.sockets.pull in events:
                    self._drain_commands(now_ns)
                if self._emu_in.active:
                    for frame in self._emu_in.pop_due(now_ns * 1e-9):
                        self._handle_frame(frame, self._clock_ns())
                if self._emu_out.active:
                    for frame in self._emu_out.pop_due(now_ns * 1e-9):
                        self._send(frame)
        finally:
            self.close()
            release_realtime(self.rt)  # the thread may live on (a ROS node, a test)

    def close(self) -> None:
        """Zero the motors, close the backend and the sockets. Safe to call twice."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        try:
            self.limiter.zero()
            self.backend.write(np.zeros(N_TENDONS), self._clock_ns() * 1e-9)
        except DaqBackendError as exc:
            log.error("could not zero the motors on exit: %s", exc)
        finally:
            self.backend.close()
            self.sockets.close()
            if self._own_ctx:
                self.ctx.term()
        log.info("DAQ server session %08x stopped after %d ticks (%d missed deadlines, %d overruns, %d real-time "
                 "settings refused); motors at zero", self.session, self.stats.ticks,
                 self.stats.counters[Counter.MISSED_DEADLINES], self.stats.counters[Counter.OVERRUNS],
                 self.stats.rt_refused)

    # --- the tick ---------------------------------------------------------------------------
    def _tick(self, now_ns: int, scheduled_ns: int | None = None) -> None:
        """One control tick at ``now_ns``, for the tick scheduled at ``scheduled_ns``."""
        t_s = now_ns * 1e-9
        sample_ns = now_ns
        if self.backend.samples_on_schedule and scheduled_ns is not None:
            sample_ns = min(now_ns, scheduled_ns)
        stats = self.stats
        stats.ticks += 1
        if self.watchdog.check(t_s) and not self.faults & (Fault.WATCHDOG | Fault.LINK_DOWN):
            refused = (f" ({self.refused_since_good} command frames refused since the last good one)"
                       if self.refused_since_good else "")
            self._fault(Fault.WATCHDOG, f"no good command for {self.cfg.watchdog_timeout * 1e3:.0f} ms{refused}", t_s)
            stats.counters[Counter.WATCHDOG_TRIPS] = self.watchdog.trips
        # A tick whose predecessor's command had not arrived by now missed its deadline.
        if not self.faults & STOP_FAULTS and self._seq and self._answered_seq < self._seq:
            stats.bump(Counter.MISSED_DEADLINES)
        try:
            self.backend.tick(t_s)
            counts, analog = self.backend.read(sample_ns * 1e-9)
            self.counts, self.analog = counts, analog
        except DaqBackendError as exc:
            self._fault(Fault.BACKEND, str(exc), t_s)
        angles = self.calib.to_rad(self.counts)
        bad = self.joint_range.violations(angles)
        if bad.size and not self.faults & Fault.RANGE:
            names = ", ".join(f"{JOINT_NAMES[i]}={angles[i]:+.3f} rad" for i in bad)
            self._fault(Fault.RANGE, f"joint out of range: {names}; send a reset once the legs are back", t_s)
        self._seq = (self._seq + 1) & 0xFFFFFFFF or 1
        frame = StateFrame(
            session=self.session, seq=self._seq, sample_time_ns=sample_ns, tx_time_ns=0,
            period_ns=self.period_ns, counts=self.counts, analog=self.analog, applied_v=self.limiter.output,
            analog_kind=self.backend.analog_kind, sim_backend=self.backend.is_sim,
            ack_cmd_seq=self._ack_cmd_seq, ack_request_id=self._last_request_id, faults=self.faults,
            calib_crc=self.calib.fingerprint(), link_rtt_ns=stats.link_rtt_ns,
            loop_latency_ns=stats.loop_latency_ns, counters=stats.counters,
        )
        frame.tx_time_ns = self._clock_ns()
        data = encode_state(frame)
        if self._emu_out.active:
            self._emu_out.push(data, t_s)
        else:
            self._send(data)

    def _send(self, data: bytes) -> None:
        try:
            self.sockets.pub.send(data, zmq.NOBLOCK)
        except zmq.Again:
            pass  # PUB drops for a slow subscriber anyway

    # --- incoming ---------------------------------------------------------------------------
    def _drain_commands(self, now_ns: int) -> None:
        while True:
            try:
                parts = self.sockets.pull.recv_multipart(zmq.NOBLOCK, copy=True)
            except zmq.Again:
                return
            if len(parts) != 1:
                self._reject("parts", f"a frame has exactly 1 part, got {len(parts)}", now_ns)
                continue
            if self._emu_in.active:
                self._emu_in.push(parts[0], now_ns * 1e-9)
            else:
                self._handle_frame(parts[0], now_ns)

    def _reject(self, reason: str, detail: str, now_ns: int) -> None:
        self.refused_since_good += 1
        self.stats.bump(Counter.CMD_REJECTED)
        self.stats.rejected_by_reason[reason] = self.stats.rejected_by_reason.get(reason, 0) + 1
        self._rlog.warning(f"reject:{reason}", f"command frame rejected ({detail})", now_ns * 1e-9)

    def _handle_frame(self, data: bytes, now_ns: int) -> None:
        try:
            cmd = decode_command(data)
        except FrameError as exc:
            self._reject(exc.reason, str(exc), now_ns)
            return
        if cmd.session != self.session:
            self.refused_since_good += cmd.kind == Kind.COMMAND
            self.stats.bump(Counter.CMD_STALE)
            self._rlog.warning("stale", f"frame for DAQ session {cmd.session:08x} dropped (this is "
                               f"{self.session:08x}; it was sent before a restart)", now_ns * 1e-9)
            return
        if cmd.client_id != self._client_id:
            if self._client_id is not None:
                log.warning("new commander %08x replaces %08x", cmd.client_id, self._client_id)
            else:
                log.info("commander %08x connected", cmd.client_id)
            self._client_id = cmd.client_id
            self._cmd_seq.reset()
            self._last_request_id = 0
        arrival, skipped = self._cmd_seq.classify(cmd.client_id, cmd.seq)
        if arrival is Arrival.OLD:
            self.refused_since_good += cmd.kind == Kind.COMMAND
            self.stats.bump(Counter.CMD_REORDERED)
            return
        if skipped:
            self.stats.bump(Counter.CMD_LOST, skipped)
        t_s = now_ns * 1e-9
        if cmd.request_id and cmd.request_id != self._last_request_id:
            self._execute(cmd.requests, t_s)
            self._last_request_id = cmd.request_id
        if cmd.echo_tx_time_ns and cmd.kind == Kind.HEARTBEAT:
            self.stats.link_rtt_ns = max(0, now_ns - cmd.echo_tx_time_ns)
        if cmd.kind == Kind.COMMAND:
            self._apply(cmd, now_ns)

    def _apply(self, cmd: CommandFrame, now_ns: int) -> None:
        t_s = now_ns * 1e-9
        self.watchdog.feed(t_s)
        self.refused_since_good = 0
        self.faults &= ~(Fault.WATCHDOG | Fault.LINK_DOWN)
        self._ack_cmd_seq = cmd.seq
        if cmd.echo_sample_time_ns:
            self.stats.loop_latency_ns = max(0, now_ns - cmd.echo_sample_time_ns)
        if cmd.ack_state_seq:
            self._answered_seq = max(self._answered_seq, cmd.ack_state_seq)
        if self.faults & LATCHED_FAULTS:
            return  # stay at zero until the fault is cleared
        out = self.limiter.apply(cmd.voltage, t_s)
        try:
            self.backend.write(out, t_s)
        except DaqBackendError as exc:
            self._fault(Fault.BACKEND, str(exc), t_s)
            return
        self.stats.bump(Counter.CMD_APPLIED)

    def _execute(self, requests: Request, t_s: float) -> None:
        if requests & Request.ESTOP:
            self._fault(Fault.ESTOP, "e-stop requested by the commander", t_s)
        if requests & Request.RELEASE and self.faults & Fault.ESTOP:
            self.faults &= ~Fault.ESTOP
            log.warning("e-stop released by the commander")
        if requests & Request.RESET:
            try:
                self._zero(t_s)
                self.backend.reset(t_s)
                self.faults &= ~(Fault.RANGE | Fault.BACKEND)
                log.info("reset: robot back in its initial state, motors off")
            except DaqBackendError as exc:
                self._fault(Fault.BACKEND, f"reset failed: {exc}", t_s)

    def _drain_monitor(self, sock: zmq.Socket, now_ns: int) -> None:
        while True:
            try:
                msg = parse_monitor_message(sock.recv_multipart(zmq.NOBLOCK))
            except zmq.Again:
                return
            event = msg["event"]
            if event == zmq.EVENT_ACCEPTED:
                self._peers += 1
            elif event == zmq.EVENT_DISCONNECTED:
                self._peers = max(0, self._peers - 1)
                if not self.faults & Fault.LINK_DOWN and self.watchdog.last_fed_s is not None:
                    self._fault(Fault.LINK_DOWN, "the commanding peer disconnected", now_ns * 1e-9)
            elif event in (zmq.EVENT_HANDSHAKE_FAILED_AUTH, zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL,
                           zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL):
                self.stats.bump(Counter.AUTH_FAILURES)
                self._rlog.warning("auth", f"a client's CURVE handshake was refused (event {event}, "
                                   f"{msg.get('endpoint', b'')!r}): wrong or unknown key", now_ns * 1e-9)

    # --- safety -----------------------------------------------------------------------------
    def _zero(self, t_s: float) -> None:
        self.limiter.zero(t_s)
        self.backend.write(np.zeros(N_TENDONS), t_s)

    def _fault(self, fault: Fault, why: str, t_s: float) -> None:
        new = not self.faults & fault
        self.faults |= fault
        if fault in (Fault.LINK_DOWN,):
            self.watchdog.expire()
        try:
            self._zero(t_s)
        except DaqBackendError as exc:
            self.faults |= Fault.BACKEND
            log.error("could not zero the motors: %s", exc)
        if new:
            (log.warning if fault in (Fault.WATCHDOG, Fault.LINK_DOWN) else log.error)(
                "motors to zero: %s", why)
