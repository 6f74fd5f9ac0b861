"""The one ``main()`` every node executable shares."""
from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def run_node(
    make_node: Callable[[], Node],
    args: list[str] | None = None,
    executor_factory: Callable[[], Executor] = SingleThreadedExecutor,
) -> int:
    """Init rclpy, build the node, spin it until shutdown, then clean up.

    A node that raises ValueError while starting (a bad parameter) is reported in one line
    and the process exits with status 2 instead of printing a traceback. Ctrl-C while a node
    is starting ends the process quietly like Ctrl-C later: rclpy's signal handler shuts the
    context down, and whatever the half-built node raises because of that is not an error.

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
    rclpy.init(args=args)
    started: list[Node] = []
    status = 0
    try:
        # The executor first: a Ctrl-C while a node starts shuts the context down, and an executor
        # built on a dead context fails half-way in its constructor (rclpy then prints a traceback
        # from its __del__).
        executor = executor_factory()
        for make_node in factories:
            started.append(make_node())
        if prepare is not None:
            prepare(started)
        for node in started:
            executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not rclpy.ok():
            pass  # Ctrl-C while a node was starting: rclpy shut the context down under it
        elif isinstance(exc, ValueError):
            print(f"[ERROR] {exc}", file=sys.stderr)
            status = 2
        else:
            raise
    finally:
        for node in reversed(started):
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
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
