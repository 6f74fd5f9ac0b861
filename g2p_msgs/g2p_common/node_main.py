"""The one ``main()`` every node executable shares."""
from __future__ import annotations

import sys
from collections.abc import Callable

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
    and the process exits with status 2 instead of printing a traceback.

    Returns:
        the process exit status.
    """
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = make_node()
        executor = executor_factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr)
        status = 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status
