"""The recorder's take thread over real DDS: topics found after start, bursts on several topics,
a stop while messages flow, and no thread left behind after close."""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import wait_for
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosnode import TestNode

from g2p_learner import bag_format
from g2p_learner.bag_reader import Bag, decode
from g2p_msgs.msg import Activation

pytestmark = pytest.mark.ros

DEEP = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
BURST_TOPICS = ("/test/burst_a", "/test/burst_b", "/test/burst_c", "/test/burst_d")


def _recorder(procs, out: Path, topics: tuple[str, ...], *params: str):
    args = [sys.executable, "-m", "g2p_learner.recorder_node", "--ros-args", "-p", f"output:={out}",
            "-p", "flush_period:=0.2", "-p", "status_period:=0.0", "-p", f"topics:=[{', '.join(topics)}]"]
    for p in params:
        args += ["-p", p]
    return procs.start(args, name="recorder")


def _activation(i: int) -> Activation:
    return Activation(activation=[0.25] * 12, mode=Activation.BABBLE, trial=i)


def _wait_subscribed(pubs, timeout_s: float = 30.0) -> None:
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout_s, "the recorder to subscribe")
    time.sleep(1.0)  # the recorder's side of the match completes a little after the publisher's


def _trials(out: Path, topic: str) -> list[int]:
    return [decode(m).trial for m in Bag(out).messages([topic])]


def test_a_topic_that_appears_after_start_is_recorded_from_its_first_message(procs, tmp_path):
    out = tmp_path / "late"
    rec = _recorder(procs, out, ("/test/late",), "discovery_period:=0.05")
    wait_for(lambda: "recording" in procs.output(rec), 30, "the recorder to start")
    time.sleep(1.0)  # the take thread waits with no subscription at all
    with TestNode("late_publisher") as tn:
        pub = tn.node.create_publisher(Activation, "/test/late", DEEP)
        _wait_subscribed([pub])
        for i in range(50):
            pub.publish(_activation(i))
            time.sleep(0.002)
        wait_for(lambda: "first message on /test/late" in procs.output(rec), 10, "the first message line")
        time.sleep(0.5)
        assert procs.stop(rec) == 0, procs.output(rec)
    assert _trials(out, "/test/late") == list(range(50))
    assert bag_format.read_metadata(out).custom_data["g2p_recorder_lost"] == "0"


def test_a_burst_on_several_topics_arrives_whole_and_in_order(procs, tmp_path):
    out = tmp_path / "burst"
    n = 2000
    rec = _recorder(procs, out, BURST_TOPICS)
    with TestNode("burst_publisher") as tn:
        pubs = [tn.node.create_publisher(Activation, t, DEEP) for t in BURST_TOPICS]
        _wait_subscribed(pubs)
        for i in range(n):  # as fast as Python publishes, interleaved over the topics
            for pub in pubs:
                pub.publish(_activation(i))
        acked = Duration(seconds=0.1)
        wait_for(lambda: all(p.wait_for_all_acked(acked) for p in pubs), 30, "every message acknowledged")
        time.sleep(0.5)
        assert procs.stop(rec) == 0, procs.output(rec)
    meta = bag_format.read_metadata(out)
    assert {t.name: t.message_count for t in meta.topics} == {t: n for t in BURST_TOPICS}
    for topic in BURST_TOPICS:
        assert _trials(out, topic) == list(range(n)), topic
    assert meta.custom_data["g2p_recorder_received"] == str(len(BURST_TOPICS) * n)
    assert meta.custom_data["g2p_recorder_lost"] == "0"


def test_sigint_while_messages_flow_closes_a_complete_bag(procs, tmp_path):
    out = tmp_path / "flowing"
    topics = BURST_TOPICS[:2]
    rec = _recorder(procs, out, topics)
    with TestNode("flow_publisher") as tn:
        pubs = [tn.node.create_publisher(Activation, t, DEEP) for t in topics]
        _wait_subscribed(pubs)
        stop = threading.Event()
        sent = [0]

        def publish() -> None:
            while not stop.is_set():
                for pub in pubs:
                    pub.publish(_activation(sent[0]))
                sent[0] += 1
                time.sleep(0.001)

        publisher = threading.Thread(target=publish)
        publisher.start()
        try:
            time.sleep(1.5)
            assert procs.stop(rec, timeout_s=30) == 0, procs.output(rec)
        finally:
            stop.set()
            publisher.join()
    check = Bag(out).check()
    assert check.closed and check.warnings == [], check.warnings
    assert "bag " in procs.output(rec) and " closed: " in procs.output(rec)
    for topic in topics:
        got = _trials(out, topic)
        assert len(got) > 100, (topic, len(got))
        assert got == list(range(len(got))), f"{topic}: the recorded messages are not a prefix of those sent"
        assert check.metadata.topic(topic).message_count == len(got)


_IN_PROCESS = """
import sys, threading, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from g2p_learner.recorder_node import RecorderNode

rclpy.init()
node = RecorderNode(parameter_overrides=[Parameter("output", value=sys.argv[1]),
                                         Parameter("status_period", value=0.0)])
executor = SingleThreadedExecutor()
executor.add_node(node)
deadline = time.monotonic() + 10
while not any(t.name == "recorder-take" for t in threading.enumerate()) and time.monotonic() < deadline:
    executor.spin_once(timeout_sec=0.05)
print("running:", sorted(t.name for t in threading.enumerate()), flush=True)
if sys.argv[2] == "signal-order":  # as g2p_common.node_main stops a node
    node.before_shutdown()
    rclpy.try_shutdown()
    node.close()
    node.destroy_node()
else:  # closed and destroyed while the context is still up
    node.close()
    node.destroy_node()
    rclpy.try_shutdown()
print("after close:", sorted(t.name for t in threading.enumerate()), flush=True)
"""


@pytest.mark.parametrize("order", ["signal-order", "close-first"])
def test_no_thread_is_left_alive_after_close(ros_domain, tmp_path, order):
    out = tmp_path / "threads"
    r = subprocess.run([sys.executable, "-c", _IN_PROCESS, str(out), order], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = dict(line.split(": ", 1) for line in r.stdout.splitlines() if ": " in line)
    assert "'recorder-take'" in lines["running"] and "'bag-writer'" in lines["running"], r.stdout
    assert lines["after close"] == "['MainThread']", r.stdout
    assert Bag(out).check().closed
