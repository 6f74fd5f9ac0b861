"""A client that does not read its SUB socket for longer than the ZMTP heartbeat timeout.

This is hw_bridge while its main thread is still in ``HwBridgeNode.__init__`` and the DAQ side
streams states already. With a bounded SUB queue (RCVHWM) libzmq 4.3.5 stops reading the TCP
connection once the queue is full, so the heartbeat timeout drops it, and on the reconnect a
stale "write activated" of the old connection can restart input on the new one: the process
aborts on ``Assertion failed: _input_stopped (src/stream_engine_base.cpp)`` (zeromq/libzmq
3937). The link's SUB queue has no limit (the link keeps the newest frames of it), so it
never fills.

The stalls run in a child process (an abort would kill pytest). By hand::

    python tests/test_hw_sub_stall.py link [cycles]       # the link's own sockets
    python tests/test_hw_sub_stall.py bounded [cycles]    # a SUB with RCVHWM 8, as before
"""
from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zmq

from quad_hw_bridge import transport
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.protocol import StateFrame, decode_state, encode_state
from quad_hw_bridge.transport import ServerSockets

RATE_HZ = 1000.0
STALL_S = 2.5  # more than HEARTBEAT_TIMEOUT_MS, and more than the link's reconnect_after
READ_S = 0.6


class _Publisher:
    """A daq_server-like PUB (the DAQ side's own sockets) streaming STATE frames."""

    def __init__(self) -> None:
        self.ctx = zmq.Context()
        self.sockets = ServerSockets(self.ctx, "tcp://127.0.0.1:*", "tcp://127.0.0.1:*")
        self.state_endpoint = self.sockets.pub.getsockopt_string(zmq.LAST_ENDPOINT)
        self.command_endpoint = self.sockets.pull.getsockopt_string(zmq.LAST_ENDPOINT)
        self.seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period_s = 1.0 / RATE_HZ
        next_s = time.monotonic()
        while not self._stop.is_set():
            self.seq += 1
            now = time.monotonic_ns()
            frame = StateFrame(session=0x5EED, seq=self.seq, sample_time_ns=now, tx_time_ns=now,
                               period_ns=round(period_s * 1e9), counts=np.zeros(8, dtype=np.int32),
                               analog=np.zeros(12), applied_v=np.zeros(12))
            try:
                self.sockets.pub.send(encode_state(frame), zmq.NOBLOCK)
            except zmq.Again:
                pass
            while True:  # drain commands, as the DAQ loop does
                try:
                    self.sockets.pull.recv(zmq.NOBLOCK)
                except zmq.Again:
                    break
            next_s += period_s
            delay = next_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_s = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sockets.close()
        self.ctx.term()


class _BoundedSub:
    """The SUB as it was before: RCVHWM 8 with heartbeats."""

    def __init__(self, ctx: zmq.Context, endpoint: str) -> None:
        self.sub = ctx.socket(zmq.SUB)
        for opt, val in ((zmq.LINGER, 0), (zmq.RECONNECT_IVL, transport.RECONNECT_IVL_MS),
                         (zmq.RECONNECT_IVL_MAX, transport.RECONNECT_IVL_MAX_MS),
                         (zmq.HEARTBEAT_IVL, transport.HEARTBEAT_IVL_MS),
                         (zmq.HEARTBEAT_TIMEOUT, transport.HEARTBEAT_TIMEOUT_MS), (zmq.RCVHWM, transport.HWM)):
            self.sub.setsockopt(opt, val)
        self.sub.setsockopt(zmq.SUBSCRIBE, b"")
        self.sub.connect(endpoint)

    def read(self, timeout_s: float) -> list[int]:
        seqs = []
        if self.sub.poll(timeout_s * 1e3):
            while True:
                try:
                    seqs.append(decode_state(self.sub.recv(zmq.NOBLOCK)).seq)
                except zmq.Again:
                    break
        return seqs

    def close(self) -> None:
        self.sub.close(0)


class _LinkSub:
    """The project's client: DaqLink over ClientSockets."""

    def __init__(self, pub: _Publisher) -> None:
        self.link = DaqLink(LinkConfig(pub.state_endpoint, pub.command_endpoint))

    def read(self, timeout_s: float) -> list[int]:
        out = []
        for r in self.link.poll(timeout_s):
            self.link.send_heartbeat(r.frame)
            out.append(r.frame.seq)
        return out

    def close(self) -> None:
        self.link.close()


def run_stalls(mode: str, cycles: int) -> int:
    """Stall, then read, ``cycles`` times; print a line per cycle. 0 if every read got fresh frames."""
    pub = _Publisher()
    ctx = zmq.Context()
    client = _LinkSub(pub) if mode == "link" else _BoundedSub(ctx, pub.state_endpoint)
    failures = 0
    try:
        deadline = time.monotonic() + 10.0
        while not client.read(0.05):  # connected and streaming
            assert time.monotonic() < deadline, "no first state"
        for k in range(cycles):
            seq0 = pub.seq
            time.sleep(STALL_S)  # not reading: hw_bridge still in __init__
            read_from = pub.seq
            seqs: list[int] = []
            end = time.monotonic() + READ_S
            while time.monotonic() < end:
                seqs.extend(client.read(0.02))
            fresh = [s for s in seqs if s > read_from]
            ok = len(fresh) >= 10
            failures += not ok
            print(f"cycle {k}: published {read_from - seq0} in the stall "
                  f"({(read_from - seq0) / STALL_S:.0f} Hz), read {len(seqs)}, fresh {len(fresh)}"
                  f"{'' if ok else ' NOT FRESH'}", flush=True)
        if mode == "link":
            s = client.link.stats
            print(f"link stats: received {s.received} lost {s.lost} old {s.old} rejected {s.rejected} "
                  f"reconnects {s.reconnects}", flush=True)
    finally:
        client.close()
        ctx.term()
        pub.close()
    return 1 if failures else 0


def _child(mode: str, cycles: int, timeout_s: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, __file__, mode, str(cycles)], capture_output=True, text=True,
                          timeout=timeout_s)


@pytest.mark.processes
@pytest.mark.slow
def test_link_survives_not_reading_longer_than_the_heartbeat_timeout():
    p = _child("link", 4, 120.0)
    out = p.stdout + p.stderr
    assert p.returncode != -signal.SIGABRT, f"the client aborted inside libzmq:\n{out}"
    assert p.returncode == 0, f"exit {p.returncode}:\n{out}"
    assert out.count(" fresh ") == 4 and "NOT FRESH" not in out, out
    assert "reconnects 0" in out, out  # the connection lived through every stall


def test_link_sub_queue_has_no_limit_and_keeps_its_other_options():
    ctx = zmq.Context()
    try:
        s = transport.ClientSockets(ctx, "tcp://127.0.0.1:1", "tcp://127.0.0.1:2")
        try:
            assert s.sub.getsockopt(zmq.RCVHWM) == 0 and s.sub.getsockopt(zmq.CONFLATE) == 0
            assert s.sub.getsockopt(zmq.HEARTBEAT_TIMEOUT) == transport.HEARTBEAT_TIMEOUT_MS
            assert s.push.getsockopt(zmq.SNDHWM) == transport.HWM
        finally:
            s.close()
    finally:
        ctx.term()


def test_poll_after_a_backlog_returns_the_newest_frames_and_counts_the_rest_lost():
    ctx = zmq.Context()
    sockets = ServerSockets(ctx, "tcp://127.0.0.1:*", "tcp://127.0.0.1:*")
    link = DaqLink(LinkConfig(sockets.pub.getsockopt_string(zmq.LAST_ENDPOINT),
                              sockets.pull.getsockopt_string(zmq.LAST_ENDPOINT)), ctx=ctx)

    def send(seq: int) -> None:
        sockets.pub.send(encode_state(StateFrame(session=7, seq=seq, sample_time_ns=seq, tx_time_ns=seq,
                                                 period_ns=1_000_000, counts=np.zeros(8, dtype=np.int32),
                                                 analog=np.zeros(12), applied_v=np.zeros(12))))

    try:
        seq = 0
        deadline = time.monotonic() + 10.0
        while not link.poll(0.02):  # subscribed
            seq += 1
            send(seq)
            assert time.monotonic() < deadline, "no first state"
        before = (link.stats.received, link.stats.lost)
        last = seq + 50
        for k in range(seq + 1, last + 1):
            send(k)
            time.sleep(0.001)  # the PUB's own queue is short too
        time.sleep(0.5)  # the 50 wait in the SUB's queue
        got = [r.frame.seq for r in link.poll(1.0)]
        assert len(got) == transport.HWM and got[-1] == last and got == sorted(got), got
        assert link.stats.received - before[0] == transport.HWM
        assert link.stats.received + link.stats.lost - sum(before) == 50  # the older ones count as lost
        assert link.stats.reconnects == 0
    finally:
        link.close()
        sockets.close()
        ctx.term()


if __name__ == "__main__":
    sys.exit(run_stalls(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 4))
