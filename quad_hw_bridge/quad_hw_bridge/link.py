"""The learning computer's end of the link: receive STATE frames, send COMMANDs. No rclpy.

:class:`DaqLink` owns the SUB and PUSH sockets. ``poll`` returns the fresh STATE frames in
order, after dropping garbage (counted by reason), duplicates and frames overtaken by newer
ones; gaps are counted as lost. Of the frames that waited in the SUB socket's queue (it has
no limit, see :mod:`quad_hw_bridge.transport`) only the newest
:data:`~quad_hw_bridge.transport.HWM` are checked and returned; the older ones count as lost
(hw_bridge's StateDecoder interpolates over them). A new DAQ session (the DAQ program
restarted) is reported so the caller can reset its estimators. ``send_command`` and
``send_heartbeat`` may be called from another thread than ``poll`` (the PUSH socket is
guarded by a lock). A request (e-stop, release, reset) rides on every outgoing frame until a
STATE frame acknowledges it.
"""
from __future__ import annotations

import collections
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zmq

from g2p_common.names import N_TENDONS
from quad_hw_bridge.daq_config import DEFAULT_COMMAND_ENDPOINT, DEFAULT_STATE_ENDPOINT
from quad_hw_bridge.protocol import (
    Arrival,
    CommandFrame,
    FrameError,
    Kind,
    Request,
    SequenceTracker,
    StateFrame,
    decode_state,
    encode_command,
)
from quad_hw_bridge.transport import HWM, ClientCurve, ClientSockets


@dataclass(frozen=True)
class LinkConfig:
    """Where the DAQ side is and how long silence may last.

    Attributes:
        silence_timeout_s: no STATE frame for this long -> the link counts as down.
        reconnect_after_s: after this long silent, the sockets are rebuilt (ZeroMQ
            reconnects by itself; this also recovers from a stuck CURVE handshake).
    """

    state_endpoint: str = DEFAULT_STATE_ENDPOINT
    command_endpoint: str = DEFAULT_COMMAND_ENDPOINT
    curve: ClientCurve | None = None
    silence_timeout_s: float = 0.2
    reconnect_after_s: float = 2.0


@dataclass
class Received:
    """One fresh STATE frame and how it arrived (``recv_ns`` on the local monotonic clock)."""

    frame: StateFrame
    arrival: Arrival
    skipped: int
    recv_ns: int
    new_session: bool
    acked: Request = Request.NONE  # requests this frame acknowledged (e.g. RESET: the plant was reset)


@dataclass
class LinkStats:
    """Counts of the learning computer's side."""

    received: int = 0
    lost: int = 0
    old: int = 0
    rejected: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    sessions: int = 0
    sent: int = 0
    send_dropped: int = 0  # PUSH queue full or no connection
    reconnects: int = 0


class DaqLink:
    """Client of the DAQ server.

    Args:
        cfg: endpoints, CURVE keys, timeouts.
        ctx: ZeroMQ context (a new one by default).
        client_id: this client's id (random by default; 0 is not allowed).
        clock_ns: monotonic clock in ns (injectable for tests).

    Raises:
        CurveKeyError: if a CURVE key file is bad.
    """

    def __init__(self, cfg: LinkConfig, ctx: zmq.Context | None = None, client_id: int | None = None,
                 clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.cfg = cfg
        self._own_ctx = ctx is None
        self.ctx = ctx or zmq.Context()
        self.client_id = client_id or random.SystemRandom().randrange(1, 0xFFFFFFFF)
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self.stats = LinkStats()
        self._tracker = SequenceTracker()
        self.session = 0
        self.last_state: StateFrame | None = None
        self.last_recv_ns: int | None = None
        self._created_ns = clock_ns()
        self._seq = 0
        self._request_id = 0
        self._pending: tuple[int, Request] | None = None
        self.rtt_ns: collections.deque[int] = collections.deque(maxlen=2000)
        self.loop_latency_ns: collections.deque[int] = collections.deque(maxlen=2000)
        self._sockets = ClientSockets(self.ctx, cfg.state_endpoint, cfg.command_endpoint, cfg.curve)
        self._poller = zmq.Poller()
        self._poller.register(self._sockets.sub, zmq.POLLIN)

    # --- receiving ----------------------------------------------------------------------
    def poll(self, timeout_s: float) -> list[Received]:
        """Wait up to ``timeout_s`` for STATE frames; return the fresh ones, oldest first."""
        out: list[Received] = []
        if not self._poller.poll(timeout=max(0.0, timeout_s) * 1e3):
            self._maybe_reconnect()
            return out
        sub = self._sockets.sub
        waiting: collections.deque[tuple[list[bytes], int]] = collections.deque(maxlen=HWM)  # the newest
        while True:
            try:
                waiting.append((sub.recv_multipart(zmq.NOBLOCK), self._clock_ns()))
            except zmq.Again:
                break
        for parts, now_ns in waiting:
            if len(parts) != 1:
                self._reject("parts")
                continue
            try:
                frame = decode_state(parts[0])
            except FrameError as exc:
                self._reject(exc.reason)
                continue
            arrival, skipped = self._tracker.classify(frame.session, frame.seq)
            if arrival is Arrival.OLD:
                self.stats.old += 1
                continue
            new_session = frame.session != self.session
            if new_session:
                self.session = frame.session
                self.stats.sessions += 1
            self.stats.received += 1
            self.stats.lost += skipped
            self.last_state = frame
            self.last_recv_ns = now_ns
            if frame.link_rtt_ns != 0xFFFFFFFF:
                self.rtt_ns.append(frame.link_rtt_ns)
            if frame.loop_latency_ns != 0xFFFFFFFF:
                self.loop_latency_ns.append(frame.loop_latency_ns)
            acked = self._check_ack(frame)
            out.append(Received(frame, arrival, skipped, now_ns, new_session, acked))
        return out

    def _reject(self, reason: str) -> None:
        self.stats.rejected += 1
        self.stats.rejected_by_reason[reason] = self.stats.rejected_by_reason.get(reason, 0) + 1

    def silent_s(self) -> float:
        """Seconds since the last fresh STATE frame (since start if none yet)."""
        last = self.last_recv_ns if self.last_recv_ns is not None else self._created_ns
        return (self._clock_ns() - last) * 1e-9

    def link_up(self) -> bool:
        return self.last_recv_ns is not None and self.silent_s() < self.cfg.silence_timeout_s

    def _maybe_reconnect(self) -> None:
        if self.silent_s() < self.cfg.reconnect_after_s:
            return
        with self._lock:
            self._poller.unregister(self._sockets.sub)
            self._sockets.close()
            self._sockets = ClientSockets(self.ctx, self.cfg.state_endpoint, self.cfg.command_endpoint, self.cfg.curve)
            self._poller.register(self._sockets.sub, zmq.POLLIN)
        self.stats.reconnects += 1
        self._created_ns = self._clock_ns()
        self.last_recv_ns = None

    # --- requests ---------------------------------------------------------------------------
    def request(self, req: Request) -> int:
        """Queue a request (merged with one not yet acknowledged); return its id."""
        with self._lock:
            bits = req
            if self._pending is not None:
                old = self._pending[1]
                if req & (Request.ESTOP | Request.RELEASE):
                    old &= ~(Request.ESTOP | Request.RELEASE)
                bits = old | req
            self._request_id = (self._request_id % 0xFFFF) + 1
            self._pending = (self._request_id, bits)
            return self._request_id

    def acknowledged(self, request_id: int) -> bool:
        """True once the DAQ side has executed request ``request_id``."""
        with self._lock:
            return self._pending is None or self._pending[0] != request_id

    def _check_ack(self, frame: StateFrame) -> Request:
        with self._lock:
            if self._pending is not None and frame.ack_request_id == self._pending[0]:
                acked = self._pending[1]
                self._pending = None
                return acked
            return Request.NONE

    # --- sending ----------------------------------------------------------------------------
    def send_command(self, voltage: np.ndarray, answering: StateFrame | None) -> bool:
        """Send 12 voltages answering the state ``answering`` (None: the latest).

        Returns:
            False if the frame could not be queued (no DAQ connected, queue full); it is counted.
        """
        return self._send(Kind.COMMAND, voltage, answering)

    def send_heartbeat(self, answering: StateFrame | None = None) -> bool:
        """Send a HEARTBEAT: a round-trip probe that carries pending requests, no voltages."""
        return self._send(Kind.HEARTBEAT, np.zeros(N_TENDONS), answering)

    def _send(self, kind: Kind, voltage: np.ndarray, answering: StateFrame | None) -> bool:
        state = answering if answering is not None else self.last_state
        with self._lock:
            self._seq = (self._seq + 1) & 0xFFFFFFFF or 1
            req_id, req = self._pending if self._pending is not None else (0, Request.NONE)
            frame = CommandFrame(
                kind=kind, session=self.session, seq=self._seq, client_id=self.client_id, voltage=voltage,
                ack_state_seq=state.seq if state else 0,
                echo_tx_time_ns=state.tx_time_ns if state else 0,
                echo_sample_time_ns=state.sample_time_ns if state else 0,
                request_id=req_id, requests=req,
            )
            try:
                self._sockets.push.send(encode_command(frame), zmq.NOBLOCK)
            except zmq.Again:
                self.stats.send_dropped += 1
                return False
            self.stats.sent += 1
            return True

    def send_raw(self, data: bytes | list[bytes], timeout_s: float = 2.0) -> None:
        """Send arbitrary bytes, or a multipart message (for tests of the DAQ side's input checks).

        Raises:
            zmq.Again: if the frame could not be queued within ``timeout_s``.
        """
        parts = data if isinstance(data, list) else [data]
        with self._lock:
            push = self._sockets.push
            if not push.poll(timeout_s * 1e3, zmq.POLLOUT):
                raise zmq.Again()
            push.send_multipart(parts, zmq.NOBLOCK)

    def close(self) -> None:
        with self._lock:
            self._sockets.close()
        if self._own_ctx:
            self.ctx.term()
