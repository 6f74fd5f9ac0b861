"""g2p_stack: the four nodes of the simulated graph in one process, over real DDS."""
from __future__ import annotations

import re
import sys
import threading
import time

import pytest
import rclpy
from builtin_interfaces.msg import Time as RosTime
from conftest import REPO, wait_for
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from rosnode import TestNode
from sensor_msgs.msg import JointState

from g2p_common.qos import CONTROL, EVENTS
from g2p_common.timeutil import stamp_to_ns
from g2p_learner.stack_node import STACK_NODES, parse_nodes, share_clock
from g2p_msgs.msg import Activation, TrialResult
from g2p_msgs.srv import Babble, Refine

PY = sys.executable
CONFIG = REPO / "config"
PARAMS = [a for n in STACK_NODES for a in ("--params-file", str(CONFIG / f"{n}.yaml"))]


def test_parse_nodes_keeps_start_order_and_refuses_unknown_names():
    assert parse_nodes("learner,sim_driver") == ("sim_driver", "learner")
    assert parse_nodes(",".join(reversed(STACK_NODES))) == STACK_NODES
    with pytest.raises(ValueError, match="unknown node"):
        parse_nodes("learner,planner")
    with pytest.raises(ValueError, match="empty"):
        parse_nodes(" , ")


@pytest.mark.ros
def test_share_clock_feeds_every_node_on_sim_time_from_one_subscription(ros_domain):
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        def node(name: str, sim: bool) -> Node:
            n = Node(name, context=context, parameter_overrides=[Parameter("use_sim_time", value=sim)])
            executor.add_node(n)
            return n

        wall, a, b, c = node("wall", False), node("a", True), node("b", True), node("c", True)
        assert share_clock([wall, a]) is None  # one node on sim time keeps its own subscription
        sub = share_clock([wall, a, b, c])
        clock_subs = {n.get_name(): [s for s in n.subscriptions if s.topic_name == "/clock"]
                      for n in (wall, a, b, c)}
        assert clock_subs == {"wall": [], "a": [], "b": [], "c": [sub]}
        pub = wall.create_publisher(Clock, "/clock", 10)
        assert [n.get_clock().now().nanoseconds for n in (a, b, c)] == [0] * 3  # no /clock yet
        t = 123_450_000_000
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not all(n.get_clock().now().nanoseconds == t for n in (a, b, c)):
            pub.publish(Clock(clock=RosTime(sec=123, nanosec=450_000_000)))
            executor.spin_once(timeout_sec=0.05)
        assert [n.get_clock().now().nanoseconds for n in (a, b, c)] == [t] * 3
        assert wall.get_clock().now().nanoseconds > 1e18  # the system's clock
        # use_sim_time still switches a node's clock; the shared feed goes on for the others.
        b.set_parameters([Parameter("use_sim_time", value=False)])
        assert b.get_clock().now().nanoseconds > 1e18
        pub.publish(Clock(clock=RosTime(sec=124)))
        wait_for(lambda: executor.spin_once(timeout_sec=0.05) or a.get_clock().now().nanoseconds == 124e9,
                 20, "the next clock message")
        assert c.get_clock().now().nanoseconds == 124e9
        b.set_parameters([Parameter("use_sim_time", value=True)])
        assert b.get_clock().now().nanoseconds == 124e9
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)


@pytest.mark.ros
def test_stack_runs_babble_and_a_trial_with_the_documented_names(procs, tmp_path):
    run = tmp_path / "run.yaml"
    run.write_text("sim_driver:\n  ros__parameters:\n    seed: 4\n"
                   f"learner:\n  ros__parameters:\n    seed: 4\n    checkpoint_dir: {tmp_path / 'ck'}\n"
                   # Small maps and short trainings: this is about the stack, not how well the maps learn.
                   "    maps: {ensemble: 1, hidden: 16}\n"
                   "    training: {epochs_babble: 5, min_steps_babble: 200, epochs_refine: 2, min_steps_refine: 50,"
                   " max_steps_refine: 100}\n")
    stack = procs.start([PY, "-m", "g2p_learner.stack_node", "--ros-args", *PARAMS, "--params-file", str(run)],
                        name="g2p_stack")
    with TestNode("stack_probe") as tn:
        lock = threading.Lock()
        stamps: list[tuple[int, float]] = []
        acts: dict[int, int] = {}
        results: list[TrialResult] = []

        def joint(msg: JointState) -> None:
            with lock:
                stamps.append((stamp_to_ns(msg.header.stamp), time.monotonic()))

        def act(msg: Activation) -> None:
            with lock:
                acts[stamp_to_ns(msg.header.stamp)] = msg.mode

        tn.node.create_subscription(JointState, "/quad/joint_states", joint, CONTROL)
        tn.node.create_subscription(Activation, "/quad/activation", act, CONTROL)
        tn.node.create_subscription(TrialResult, "/g2p/trial_result", results.append, EVENTS)
        wait_for(lambda: {"sim_driver", "trajectory_generator", "tension_controller", "learner",
                          "learner_services"} <= set(tn.node.get_node_names()), 30, "the stack's five nodes")
        # One /clock reader in the stack (share_clock), however many of its nodes are on sim time.
        wait_for(lambda: [i.node_name for i in tn.node.get_subscriptions_info_by_topic("/clock")] == ["learner"],
                 30, "the stack's one /clock subscription")
        babble = tn.call(Babble, "/g2p/babble", Babble.Request(duration=10.0, seed=4), timeout_s=300)
        assert babble.success, babble.message
        assert babble.samples > 900
        refine = tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=4.0), timeout_s=300)
        assert refine.success, refine.message
        wait_for(lambda: len(results) >= 1, 30, "a /g2p/trial_result")
        with lock:
            seen, answered = list(stamps), dict(acts)

    assert [r.trial for r in refine.results] == [1] and refine.results[0].kind == "trot"
    assert results[0].rmse_mean == refine.rmse_mean[0]
    # Lockstep through the one process: every tick answered with one activation of its stamp.
    assert len(seen) > 1400
    assert sum(s in answered for s, _ in seen) > 0.99 * len(seen)
    assert {Activation.BABBLE, Activation.REFINE} <= set(answered.values())
    # pause_while_training: the tick that ends babbling paused the driver, so the next tick came
    # only after the maps were trained (without the pause it follows within milliseconds).
    train_s = float(re.search(r"in ([0-9.]+) s$", babble.message).group(1))
    last_babble = max(i for i, (s, _) in enumerate(seen) if answered.get(s) == Activation.BABBLE)
    end, after = seen[last_babble + 1], seen[last_babble + 2]
    assert answered[end[0]] == Activation.IDLE
    assert after[1] - end[1] >= 0.9 * train_s > 0, (after[1] - end[1], train_s)
    assert procs.stop(stack) == 0
    log = procs.output(stack)
    assert "'lockstep_timeouts': 0" in log, log[-2000:]
