"""g2p_common.executor: spinning a node whose entities another thread destroys."""
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Empty

from g2p_common.executor import spin_once_guarded


@pytest.fixture
def node_and_executor(ros_domain):
    context = Context()
    rclpy.init(context=context)
    node = Node("executor_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


@pytest.mark.ros
def test_a_turn_that_meets_a_destroyed_event_handler_is_skipped_and_spinning_goes_on(node_and_executor):
    node, executor = node_and_executor
    got = []
    sub = node.create_subscription(Empty, "/probe", lambda m: None, 10)
    pub = node.create_publisher(Empty, "/probe", 10)
    # What a destroy_subscription() from another thread leaves for a turn already under way: the
    # subscription's QoS event handler destroyed while the executor still lists it.
    handler = sub.event_handlers[0]
    handler.destroy()
    with pytest.raises(InvalidHandle):
        executor.spin_once(timeout_sec=0.01)  # what ended the spinning threads
    assert spin_once_guarded(executor, 0.01) is False
    node.destroy_subscription(sub)  # the rest of what the other thread does
    node.create_subscription(Empty, "/probe", got.append, 10)
    deadline = time.monotonic() + 10.0
    while not got and time.monotonic() < deadline:
        pub.publish(Empty())
        assert spin_once_guarded(executor, 0.05) is True
    assert got, "no message came through after the skipped turn"
