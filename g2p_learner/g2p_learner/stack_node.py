"""``g2p_stack``: the simulated learning graph's nodes in one process, on one executor.

The same four nodes as the per-node executables, with the same names, topics, services and
parameters: ``sim_driver`` (lockstep or realtime, the /clock source, wall time),
``trajectory_generator``, ``tension_controller`` and ``learner`` (and its ``learner_services``
helper), all on sim time. They still talk only over their topics and services (rclpy over
DDS, delivered inside the process), so the graph seen from outside (``ros2 node list``,
``ros2 topic echo``, a recorder) is the same. What changes is the cost of a control tick:
one process and one thread run the whole chain joint state -> activation -> motor command
-> physics, without the process wake-ups and inter-process deliveries of four processes
on a 2-core machine (``bench/bench_learning.py --layout`` compares both).

Parameters come as for the single nodes, in parameter files keyed by node name (the files
in config/ are)::

    ros2 run g2p_learner g2p_stack --ros-args \
        --params-file config/sim_driver.yaml --params-file config/trajectory_generator.yaml \
        --params-file config/tension_controller.yaml --params-file config/learner.yaml

``use_sim_time`` is set by the stack itself (false for sim_driver, true for the others), and
the nodes on sim time take it from one /clock subscription between them (:func:`share_clock`); a
``-p NAME:=VALUE`` on the command line would reach every node that declares NAME, so give
node-specific values in a parameter file instead. ``--nodes`` (before ``--ros-args``) picks a
subset, e.g. ``--nodes trajectory_generator,tension_controller,learner`` to run the learning
side in one process against a separate ``sim_driver`` or ``hw_bridge``.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.time import Time
from rclpy.time_source import CLOCK_TOPIC
from rosgraph_msgs.msg import Clock

from g2p_common.node_main import run_nodes

STACK_NODES = ("sim_driver", "trajectory_generator", "tension_controller", "learner")


def _make_sim_driver() -> Node:
    from quad_sim_driver.sim_driver_node import SimDriverNode

    return SimDriverNode(parameter_overrides=[Parameter("use_sim_time", value=False)])


def _make_trajectory_generator() -> Node:
    from trajectory_gen.trajectory_node import TrajectoryGenerator

    return TrajectoryGenerator()


def _make_tension_controller() -> Node:
    from quad_hw_bridge.tension_controller_node import TensionControllerNode

    return TensionControllerNode()


def _make_learner() -> Node:
    from g2p_learner.learner_node import LearnerNode

    return LearnerNode()


_FACTORIES: dict[str, Callable[[], Node]] = {
    "sim_driver": _make_sim_driver,
    "trajectory_generator": _make_trajectory_generator,
    "tension_controller": _make_tension_controller,
    "learner": _make_learner,
}


def parse_nodes(text: str) -> tuple[str, ...]:
    """The node names of a ``--nodes`` value, in start order (driver first, learner last).

    Raises:
        ValueError: naming an unknown node, or if none is given.
    """
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in STACK_NODES]
    if unknown:
        raise ValueError(f"unknown node(s) {', '.join(unknown)}: choose from {', '.join(STACK_NODES)}")
    if not names:
        raise ValueError(f"--nodes is empty: choose from {', '.join(STACK_NODES)}")
    return tuple(n for n in STACK_NODES if n in names)


def share_clock(nodes: Sequence[Node]) -> Subscription | None:
    """Feed the clocks of every node on sim time from one /clock subscription.

    Each node on sim time would otherwise take every tick's /clock message itself, and each
    reader inside the process costs a delivery, a take and a callback per tick. The nodes keep
    their own ``use_sim_time`` parameter and what it switches (whether their clock follows sim
    time or the system's); only the source of the sim time value is shared. The subscription
    lives on the last of these nodes (with rclpy's own QoS for /clock).

    Returns:
        the shared subscription, or None when fewer than two nodes are on sim time.
    """
    on_sim = [n for n in nodes if n.get_parameter("use_sim_time").value]
    if len(on_sim) < 2:
        return None
    clocks = [n.get_clock() for n in on_sim]
    for node in on_sim:
        for sub in [s for s in node.subscriptions if s.topic_name == CLOCK_TOPIC]:
            node.destroy_subscription(sub)

    def on_clock(msg: Clock) -> None:
        now = Time.from_msg(msg.clock)
        for clock in clocks:
            clock.set_ros_time_override(now)

    return on_sim[-1].create_subscription(Clock, CLOCK_TOPIC, on_clock,
                                          QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))


def run_stack(nodes: tuple[str, ...], ros_args: list[str]) -> int:
    """Start ``nodes`` in this process on one SlicedEventsExecutor and spin until shutdown.

    Returns:
        the process exit status (2 when a node refused its parameters).
    """
    from g2p_common.executor import SlicedEventsExecutor

    # Every node but the driver runs on sim time; the driver's own override wins over this.
    # Their clocks take sim time from one /clock subscription (share_clock).
    return run_nodes([_FACTORIES[name] for name in nodes],
                     [sys.argv[0], *ros_args, "--ros-args", "-p", "use_sim_time:=true"], SlicedEventsExecutor,
                     prepare=share_clock)


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if args is None else args[1:])
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    parser = argparse.ArgumentParser(prog="g2p_stack", description=__doc__.split("\n\n")[0])
    parser.add_argument("--nodes", default=",".join(STACK_NODES),
                        help=f"comma-separated subset of {','.join(STACK_NODES)} (default: all)")
    opts = parser.parse_args(argv[:split])
    try:
        nodes = parse_nodes(opts.nodes)
    except ValueError as exc:
        parser.error(str(exc))
    return run_stack(nodes, argv[split:])


if __name__ == "__main__":
    raise SystemExit(main())
