"""An rclpy node living in the test process, on the test's own domain and context."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from g2p_common.executor import spin_once_guarded


class TestNode:
    """A node spun in a background thread; use as a context manager.

    Example:
        with TestNode("probe") as tn:
            msgs = tn.collect("/quad/joint_states", JointState, n=10, timeout_s=10)
    """

    __test__ = False  # not a pytest test class

    def __init__(self, name: str = "test_probe", use_sim_time: bool = False) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context,
                         parameter_overrides=[rclpy.parameter.Parameter("use_sim_time", value=use_sim_time)])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.context.ok():
            # collect() and call() destroy their entities from the test's thread while this one spins.
            spin_once_guarded(self.executor, 0.05)

    def __enter__(self) -> TestNode:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._running = False
        # The node is destroyed only once the spinning thread has left the executor: destroying
        # it under a wait can crash the test process.
        self._thread.join(30)
        if self._thread.is_alive():
            raise RuntimeError(f"{self.node.get_name()}: the spinning thread did not stop within 30 s")
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def collect(self, topic: str, msg_type: Any, n: int, timeout_s: float, qos: Any = 10) -> list:
        """Subscribe, wait for ``n`` messages (or the timeout), return at most ``n`` of them."""
        got: list = []
        sub = self.node.create_subscription(msg_type, topic, got.append, qos)
        deadline = time.monotonic() + timeout_s
        while len(got) < n and time.monotonic() < deadline:
            time.sleep(0.01)
        self.node.destroy_subscription(sub)
        # A message may land between the length check and the unsubscribe.
        return list(got[:n])

    def call(self, srv_type: Any, name: str, request: Any, timeout_s: float) -> Any:
        """Call a service, waiting for it to appear; raise TimeoutError if it does not answer."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise TimeoutError(f"service {name} did not appear within {timeout_s} s")
            future = client.call_async(request)
            deadline = time.monotonic() + timeout_s
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if not future.done():
                raise TimeoutError(f"service {name} did not answer within {timeout_s} s")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def wait_until(self, predicate: Callable[[], Any], timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(0.02)
        return None
