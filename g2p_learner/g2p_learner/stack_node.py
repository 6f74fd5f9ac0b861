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

``use_sim_time`` is set by the stack itself (false for sim_driver, true for the others); a
``-p NAME:=VALUE`` on the command line would reach every node that declares NAME, so give
node-specific values in a parameter file instead. ``--nodes`` (before ``--ros-args``) picks a
subset, e.g. ``--nodes trajectory_generator,tension_controller,learner`` to run the learning
side in one process against a separate ``sim_driver`` or ``hw_bridge``.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from rclpy.node import Node
from rclpy.parameter import Parameter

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


def run_stack(nodes: tuple[str, ...], ros_args: list[str]) -> int:
    """Start ``nodes`` in this process on one SlicedEventsExecutor and spin until shutdown.

    Returns:
        the process exit status (2 when a node refused its parameters).
    """
    from g2p_common.executor import SlicedEventsExecutor

    # Every node but the driver runs on sim time; the driver's own override wins over this.
    return run_nodes([_FACTORIES[name] for name in nodes],
                     [sys.argv[0], *ros_args, "--ros-args", "-p", "use_sim_time:=true"], SlicedEventsExecutor)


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
