"""Real-time settings of a loop thread, and a deadline wait with a busy tail. No rclpy.

A DAQ computer keeps its control period by running the loop thread at a real-time
priority (``SCHED_FIFO``), with its memory locked (no page faults in the loop), pinned to a
CPU, and without the cyclic garbage collector pausing it at random. :func:`apply_realtime`
asks the operating system for each of these for the *calling thread*; what is refused (no
permission, no such CPU, a platform without the call) is returned as a list of refusals,
which the caller logs and counts. Nothing here raises for a refusal: a loop without real-time
priority still runs, only with more jitter.

:func:`wait_until` sleeps in ``poll`` until shortly before a deadline, then spins (polling
without a timeout) for the last ``busy_wait_s``: ``zmq.Poller.poll`` takes whole
milliseconds and the kernel wakes a sleeper late by its timer slack, so a sleep-only wait
wakes up to a millisecond early or late.

Measured on the 2-core machine (``bench/bench_link.py``): see the package README.
"""
from __future__ import annotations

import gc
import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import zmq

log = logging.getLogger("quad_hw_bridge.realtime")

#: Settings for which the OS has no call on this platform.
_HAS_SCHED = hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")
_HAS_AFFINITY = hasattr(os, "sched_setaffinity")
_MCL_CURRENT, _MCL_FUTURE = 1, 2  # <sys/mman.h> on Linux
#: :meth:`RealtimeState.collect` collects every generation on every FULL_EVERY-th call.
FULL_EVERY = 100


@dataclass(frozen=True)
class RealtimeRequest:
    """What a loop thread asks for.

    Attributes:
        priority: ``SCHED_FIFO`` priority 1-99 of the calling thread; 0 = leave the policy alone.
        cpu: CPU to pin the calling thread to; -1 = any.
        lock_memory: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` for the whole process.
        gc_freeze: move every object alive now out of the collector's reach (``gc.freeze``) and
            turn automatic collection off; the loop then calls :meth:`RealtimeState.collect`
            in its slack time.
    """

    priority: int = 0
    cpu: int = -1
    lock_memory: bool = False
    gc_freeze: bool = False

    def validate(self) -> None:
        """Raises ValueError naming the bad field."""
        if not 0 <= self.priority <= 99:
            raise ValueError(f"rt_priority must be 0 (off) or a SCHED_FIFO priority 1-99, got {self.priority}")
        if self.cpu < -1:
            raise ValueError(f"rt_cpu must be -1 (any) or a CPU number, got {self.cpu}")


@dataclass
class RealtimeState:
    """What :func:`apply_realtime` obtained.

    Attributes:
        applied: short descriptions of the settings in force (``"SCHED_FIFO 80"``, ...).
        refused: one reason per setting the OS refused; ``len(refused)`` is the count.
        gc_frozen: automatic garbage collection is off (the loop must call :meth:`collect`).
    """

    applied: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    gc_frozen: bool = False
    collections: int = 0

    def collect(self) -> None:
        """If automatic gc is off: collect the youngest generation, and every ``FULL_EVERY``-th
        call all of them (cheap too: the frozen objects are not scanned)."""
        if self.gc_frozen:
            self.collections += 1
            gc.collect(2 if self.collections % FULL_EVERY == 0 else 0)

    def summary(self) -> str:
        on = ", ".join(self.applied) or "none"
        off = "; ".join(self.refused)
        return f"real-time: {on}" + (f"; REFUSED ({len(self.refused)}): {off}" if off else "")


def _mlockall() -> None:
    import ctypes
    import ctypes.util

    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def apply_realtime(req: RealtimeRequest, who: str = "loop", logger: logging.Logger | None = None) -> RealtimeState:
    """Apply ``req`` to the calling thread (and, for memory locking, the process).

    Args:
        req: the settings wanted.
        who: the thread's name, for the log.
        logger: where to log what was applied (info) and what was refused (warning).

    Returns:
        what was applied and what was refused; never raises for a refusal.
    """
    logger = logger or log
    st = RealtimeState()
    if req.cpu >= 0:
        if not _HAS_AFFINITY:
            st.refused.append(f"CPU affinity {req.cpu}: not supported on this platform")
        else:
            try:
                os.sched_setaffinity(0, {req.cpu})
                st.applied.append(f"CPU {req.cpu}")
            except OSError as exc:
                st.refused.append(f"CPU affinity {req.cpu}: {exc.strerror or exc}")
    if req.priority:
        why = fifo_refusal(req.priority)
        if why is not None:
            st.refused.append(why)
        else:
            # RESET_ON_FORK: threads and processes started from this thread get the normal policy.
            policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
            os.sched_setscheduler(0, policy, os.sched_param(req.priority))
            st.applied.append(f"SCHED_FIFO {req.priority}")
    if req.lock_memory:
        try:
            _mlockall()
            st.applied.append("memory locked")
        except (OSError, AttributeError) as exc:
            st.refused.append(f"mlockall: {getattr(exc, 'strerror', None) or exc} (needs root or a memlock limit)")
    if req.gc_freeze:
        gc.collect()
        gc.freeze()
        gc.disable()
        st.gc_frozen = True
        st.applied.append("gc frozen")
    logger.info("%s %s", who, st.summary())
    for why in st.refused:
        logger.warning("%s: real-time setting refused: %s", who, why)
    return st


def fifo_refusal(priority: int) -> str | None:
    """Why ``SCHED_FIFO priority`` would be refused to a thread of this process (None: it is permitted).

    Probes by switching the calling thread to it and straight back.
    """
    if not _HAS_SCHED:
        return "SCHED_FIFO: not supported on this platform"
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return (f"SCHED_FIFO {priority}: {exc.strerror or exc} (needs root or CAP_SYS_NICE / an rtprio limit, "
                "e.g. in /etc/security/limits.conf)")
    os.sched_setscheduler(0, policy, param)
    return None


def realtime_context(priority: int, who: str = "ZeroMQ", logger: logging.Logger | None = None
                     ) -> tuple[zmq.Context, list[str]]:
    """A ZeroMQ context whose I/O threads (they move every frame) run at ``SCHED_FIFO priority``.

    libzmq aborts the process if the OS refuses the priority when it starts its threads, so
    the priority is probed first and, if refused, left off (the refusal is returned).

    Args:
        priority: 1-99; 0 = a plain context.
        who: name for the log.
        logger: where refusals are logged.

    Returns:
        (the context, refusals: empty or one reason).
    """
    ctx = zmq.Context()
    if not priority:
        return ctx, []
    why = fifo_refusal(priority)
    if why is not None:
        (logger or log).warning("%s I/O threads: real-time setting refused: %s", who, why)
        return ctx, [f"ZeroMQ I/O threads {why}"]
    ctx.set(zmq.THREAD_SCHED_POLICY, os.SCHED_FIFO)
    ctx.set(zmq.THREAD_PRIORITY, priority)
    return ctx, []


def fifo_argv(priority: int, argv: list[str]) -> tuple[list[str], str | None]:
    """``argv`` started under ``chrt -f priority`` (every thread of the process at that priority).

    Returns:
        (the command line, None) or, if the OS would refuse the priority or there is no
        ``chrt``, (``argv`` unchanged, the reason); priority 0 gives (``argv``, None).
    """
    if not priority:
        return list(argv), None
    why = fifo_refusal(priority)
    if why is None and shutil.which("chrt") is None:
        why = "no chrt command (util-linux) to start the process with SCHED_FIFO"
    if why is not None:
        return list(argv), why
    return ["chrt", "-f", str(priority), *argv], None


def release_realtime(st: RealtimeState) -> None:
    """Put the calling thread back on the normal policy and automatic gc on (memory stays locked)."""
    if any(a.startswith("SCHED_FIFO") for a in st.applied):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if st.gc_frozen:
        gc.enable()
        gc.unfreeze()
        st.gc_frozen = False


def wait_until(poller: zmq.Poller, deadline_ns: int, busy_wait_ns: int,
               clock_ns: Callable[[], int] = time.monotonic_ns, max_sleep_ms: float = 100.0) -> dict:
    """Wait for socket events or the deadline, whichever comes first.

    Until 1 ms before the tail: ``poller.poll`` (whole ms, rounded down so it never
    oversleeps). Then, until the tail: a non-blocking poll between short ``time.sleep``
    naps of at most ``NAP_S`` (high-resolution sleeps; an event waits at most one nap).
    Then, for the last ``busy_wait_ns``: polls without a timeout, spinning.

    Args:
        poller: the sockets to wait on.
        deadline_ns: the instant to return by (``clock_ns`` clock).
        busy_wait_ns: length of the spinning tail (0: no spinning).
        clock_ns: the clock of ``deadline_ns``.
        max_sleep_ms: the longest wait in one call (so the caller sees a stop request).

    Returns:
        socket -> event mask of the sockets that are ready (empty: the deadline or
        ``max_sleep_ms`` passed; the caller checks the clock).
    """
    now = clock_ns()
    tail_start = deadline_ns - max(0, busy_wait_ns)
    sleep_ms = (tail_start - now) / 1e6
    if sleep_ms >= 1.0:
        return dict(poller.poll(timeout=min(int(sleep_ms), max_sleep_ms)))
    while True:
        events = poller.poll(timeout=0)
        if events:
            return dict(events)
        now = clock_ns()
        if now >= deadline_ns:
            return {}
        if now < tail_start:
            time.sleep(min(NAP_S, (tail_start - now) * 1e-9))


#: Longest nap between non-blocking polls in the last millisecond before a deadline (s).
NAP_S = 0.0002
