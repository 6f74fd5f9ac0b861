"""An executor with little per-callback overhead that still stops on Ctrl-C.

``rclpy.experimental.EventsExecutor`` (this rclpy) dispatches callbacks from C++ with much
less Python work per message than ``SingleThreadedExecutor``, which matters in lockstep
where every control tick is a chain of messages. Its ``spin()`` does not return when
rclpy's signal handler shuts the context down; spinning in slices does.

A slice is ``spin_until_future_complete`` on a future that never completes, with the slice
as its timeout: the C++ loop then runs every callback that comes within the slice, instead
of returning to Python after each one as ``spin_once`` does (a lockstep tick of the stack is
about eight callbacks).
"""
from __future__ import annotations

from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.task import Future


class SlicedEventsExecutor:
    """What ``g2p_common.node_main.run_node`` needs of an executor: ``add_node``, ``spin_once`` and ``spin``.

    Args:
        slice_s: longest time one ``spin_once`` blocks; shutdown is noticed within it.
    """

    def __init__(self, slice_s: float = 0.1) -> None:
        self._executor = EventsExecutor()
        self._slice_s = slice_s
        self._slice: Future | None = None

    def add_node(self, node: Node) -> None:
        self._executor.add_node(node)
        self._context = node.context

    def spin(self) -> None:
        """Spin until the context shuts down (raises ExternalShutdownException then)."""
        while self._context.ok():
            self.spin_once(self._slice_s)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Run every callback that comes within one slice (``timeout_sec``, else ``slice_s``).

        Raises:
            ExternalShutdownException: if the context was shut down under a callback.
        """
        # A new future each slice: the executor adds a done-callback to it and never removes it.
        # wake() completes it, which ends the slice at once.
        self._slice = Future()
        try:
            self._executor.spin_until_future_complete(
                self._slice, timeout_sec=self._slice_s if timeout_sec is None else timeout_sec)
        except _rclpy.RCLError:
            # A callback that ran while another thread shut the context down: stop, do not crash.
            if self._context.ok():
                raise
            raise ExternalShutdownException() from None

    def wake(self) -> None:
        """End the slice under way now (from a signal handler or a callback of this thread).

        While callbacks keep coming (a lockstep graph ticks without pause) the C++ loop does not
        return at the end of its slice; it does return once the slice's future is done.
        """
        if self._slice is not None and not self._slice.done():
            self._slice.set_result(None)

    def shutdown(self) -> None:
        self._executor.shutdown()


def spin_once_guarded(executor: Executor, timeout_sec: float) -> bool:
    """One ``executor.spin_once`` that survives an entity another thread destroyed meanwhile.

    rclpy's executor (this Jazzy) first lists a node's waitables, then adds each to its wait
    set. A subscription or client that another thread destroys in between leaves its QoS event
    handlers in that list, and adding them raises ``InvalidHandle`` (ros2/rclpy#1284), which ends
    a thread that spins the node for a caller who creates and destroys entities as it goes. The
    node no longer holds the entity by then, so the next turn does not see it.

    Returns:
        False for a turn that met a destroyed entity (and ran no callback), True otherwise.
    """
    try:
        executor.spin_once(timeout_sec=timeout_sec)
    except InvalidHandle:
        return False
    return True
