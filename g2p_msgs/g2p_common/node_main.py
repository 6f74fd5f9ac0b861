"""The one ``main()`` every node executable shares.

Stopping: SIGINT (Ctrl-C) and SIGTERM end the process the same way, with status 0. The
signal only sets a flag; the spinning thread notices it between two slices of spinning (at
most ``_SLICE_S`` later), outside any callback, and then stops in order: each node's
``before_shutdown()`` (where it has one) while the graph is still up, so that it can still
publish (zero volts, say) and log; then the ROS context is shut down (its logging to
``/rosout`` is closed with it, so later lines go to the console only); then each node's
``close()`` and ``destroy_node()``, in reverse order. rclpy's own signal handlers are not
installed: they shut the context down from another thread at any moment, in the middle of a
callback that then fails on its dead publishers, and every log line after that is refused by
the dead ``/rosout`` publisher ("Failed to publish log message to rosout"). A second signal
while stopping raises KeyboardInterrupt in the main thread, for a callback that does not return.
"""
from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

_SLICE_S = 0.1
"""Longest time one slice of spinning blocks: how soon a stop signal is acted on (s)."""

_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """SIGINT and SIGTERM handlers that ask the spinning loop to stop.

    While ``starting`` the handler also raises KeyboardInterrupt, so that a node that takes a
    while to build (or waits for something in its constructor) is interrupted as by Ctrl-C.
    Installed only in the main thread (Python delivers signals there alone).
    """

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.starting = True
        self.signal_name: str | None = None
        self.wake: Callable[[], None] | None = None
        self._previous: dict[int, object] = {}

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in _STOP_SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _handle(self, signum: int, frame) -> None:
        again = self.stop.is_set()
        self.stop.set()
        self.signal_name = signal.Signals(signum).name
        if self.starting or again:
            raise KeyboardInterrupt
        if self.wake is not None:
            self.wake()  # an executor whose slice does not end while callbacks keep coming


def run_node(
    make_node: Callable[[], Node],
    args: list[str] | None = None,
    executor_factory: Callable[[], Executor] = SingleThreadedExecutor,
) -> int:
    """Init rclpy, build the node, spin it until shutdown, then clean up.

    A node that raises ValueError while starting (a bad parameter) is reported in one line
    and the process exits with status 2 instead of printing a traceback. Ctrl-C or SIGTERM
    while a node is starting ends the process quietly like one later (see the module
    docstring), and whatever the half-built node raises because of it is not an error.

    Returns:
        the process exit status.
    """
    return run_nodes([make_node], args, executor_factory)


def run_nodes(
    factories: Sequence[Callable[[], Node]],
    args: list[str] | None = None,
    executor_factory: Callable[[], Executor] = SingleThreadedExecutor,
    prepare: Callable[[Sequence[Node]], None] | None = None,
) -> int:
    """:func:`run_node` for several nodes in one process, on one executor, built in order.

    The nodes built before one that fails to start are closed and destroyed (in reverse order),
    as all of them are at shutdown; a node's ``close()`` is called first where it has one.
    ``prepare``, if given, gets the built nodes before they spin.

    Returns:
        the process exit status.
    """
    signals = StopSignals()
    signals.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    context = rclpy.get_default_context()
    started: list[Node] = []
    status = 0
    try:
        # The executor first: an executor built on a dead context fails half-way in its
        # constructor (rclpy then prints a traceback from its __del__).
        executor = executor_factory()
        for make_node in factories:
            started.append(make_node())
        if prepare is not None:
            prepare(started)
        for node in started:
            executor.add_node(node)
        signals.wake = getattr(executor, "wake", None)
        signals.starting = False
        while context.ok() and not signals.stop.is_set():
            executor.spin_once(timeout_sec=_SLICE_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not context.ok() or signals.stop.is_set():
            pass  # stopped while a node was starting: what the half-built node raised is no error
        elif isinstance(exc, ValueError):
            print(f"[ERROR] {exc}", file=sys.stderr)
            status = 2
        else:
            raise
    finally:
        signals.starting = False  # only a second signal interrupts the clean-up
        try:
            if context.ok():
                for node in reversed(started):
                    before = getattr(node, "before_shutdown", None)
                    if callable(before):
                        before()
            rclpy.try_shutdown()
            for node in reversed(started):
                close = getattr(node, "close", None)
                if callable(close):
                    close()
                node.destroy_node()
        finally:
            signals.restore()
    return status


def spin_until_shutdown(executor: Executor, context, on_error: Callable[[str], None],
                        stop: threading.Event | None = None) -> None:
    """Spin ``executor`` in the calling thread (a service thread) until ``context`` shuts down or ``stop`` is set.

    An exception from a callback is reported through ``on_error`` and the spinning goes on;
    one raised because the context is shutting down ends it. The owner stops the thread with
    ``stop`` and joins it before it shuts ``executor`` down: an executor shut down while another
    thread waits in it can crash the process.
    """
    while context.ok() and not (stop is not None and stop.is_set()):
        try:
            executor.spin_once(timeout_sec=0.1)
        except Exception as exc:  # keep serving; a shut-down context ends the loop
            if not context.ok():
                return
            on_error(f"service thread: {type(exc).__name__}: {exc}")
