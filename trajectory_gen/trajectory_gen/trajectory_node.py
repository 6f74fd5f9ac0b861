"""The ``trajectory_generator`` node: publishes one cycle of the current task, latched.

Parameters (those of docs/interfaces.md first, then the node's own):
    task (string, ``trot`` | ``orbit``), period (s), amplitude ([hip, knee] rad),
    offset ([hip, knee] rad), phase_lag (rad, knee behind hip), features (10, orbit only);
    points_per_cycle (int, >= 200), hip_limits and knee_limits ([low, high] rad, the
    robot's hard stops by default). All but the limits can be set at run time.

Topic: ``/trajectory/cycle`` (``trajectory_msgs/JointTrajectory``, QoS g2p_common.qos.LATCHED):
joint_names in the joint order (g2p_common.names); ``points_per_cycle`` points at t_k = k period / n,
k = 0..n-1, with positions, velocities and accelerations; ``header.frame_id`` = the task kind;
``header.stamp`` = when the cycle was made. Republished after every accepted parameter change.
A change that makes the task malformed or leave the joint ranges is refused with the reason
(and a node started with such parameters exits with status 2 and the reason).
See :mod:`g2p_common.cycle` to turn a received cycle back into a sampler.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from builtin_interfaces.msg import Duration
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from g2p_common.names import JOINT_NAMES
from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_common.qos import LATCHED
from trajectory_gen.tasks import (
    DEFAULT_AMPLITUDE_RAD,
    DEFAULT_FEATURES,
    DEFAULT_OFFSET_RAD,
    DEFAULT_PERIOD_S,
    DEFAULT_PHASE_LAG_RAD,
    HIP_LIMITS_RAD,
    KNEE_LIMITS_RAD,
    Cycle,
    JointLimits,
    Task,
    TaskError,
    make_task,
)

CYCLE_TOPIC = "/trajectory/cycle"
MIN_POINTS_PER_CYCLE = 200
MAX_POINTS_PER_CYCLE = 100_000


def _dyn(doc: str) -> dict:
    return {"doc": doc, "dynamic": True}


@dataclass(frozen=True)
class GeneratorConfig:
    """The node's parameters (names as docs/interfaces.md gives them where it names them)."""

    task: str = field(default="trot", metadata=_dyn("task kind: trot or orbit"))
    period: float = field(default=DEFAULT_PERIOD_S, metadata=_dyn("cycle period (s)"))
    amplitude: tuple[float, ...] = field(default=DEFAULT_AMPLITUDE_RAD, metadata=_dyn("[hip, knee] amplitude (rad)"))
    offset: tuple[float, ...] = field(default=DEFAULT_OFFSET_RAD, metadata=_dyn("[hip, knee] centre angle (rad)"))
    phase_lag: float = field(default=DEFAULT_PHASE_LAG_RAD, metadata=_dyn("knee phase behind the hip (rad)"))
    features: tuple[float, ...] = field(
        default=DEFAULT_FEATURES, metadata=_dyn("orbit: 10 radius scales (>= 0) of the control points")
    )
    points_per_cycle: int = field(default=360, metadata=_dyn("points published over one period"))
    hip_limits: tuple[float, ...] = field(default=HIP_LIMITS_RAD, metadata={"doc": "[low, high] hip range (rad)"})
    knee_limits: tuple[float, ...] = field(default=KNEE_LIMITS_RAD, metadata={"doc": "[low, high] knee range (rad)"})


def build_task(cfg: GeneratorConfig) -> Task:
    """The task a configuration describes, checked against its joint limits.

    Raises:
        TaskError: (a ValueError) with the reason if the configuration is not acceptable.
    """
    if not MIN_POINTS_PER_CYCLE <= cfg.points_per_cycle <= MAX_POINTS_PER_CYCLE:
        raise TaskError(
            f"points_per_cycle must be in [{MIN_POINTS_PER_CYCLE}, {MAX_POINTS_PER_CYCLE}], got {cfg.points_per_cycle}"
        )
    for name in ("hip_limits", "knee_limits"):
        if len(getattr(cfg, name)) != 2:
            raise TaskError(f"{name} needs 2 values [low, high] (rad), got {list(getattr(cfg, name))}")
    limits = JointLimits(tuple(cfg.hip_limits), tuple(cfg.knee_limits))
    return make_task(cfg.task, cfg.period, cfg.amplitude, cfg.offset, cfg.phase_lag, cfg.features, limits)


def cycle_to_msg(cycle: Cycle) -> JointTrajectory:
    """A JointTrajectory holding one cycle (stamp left for the caller)."""
    msg = JointTrajectory()
    msg.header.frame_id = cycle.kind
    msg.joint_names = list(JOINT_NAMES)
    points = []
    for t, q, qd, qdd in zip(cycle.times_s, cycle.q.tolist(), cycle.qd.tolist(), cycle.qdd.tolist(), strict=True):
        ns = round(float(t) * 1e9)
        points.append(JointTrajectoryPoint(
            positions=q, velocities=qd, accelerations=qdd,
            time_from_start=Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
        ))
    msg.points = points
    return msg


class TrajectoryGenerator(Node):
    """Publishes the current task's cycle on /trajectory/cycle, latched; republishes on change."""

    def __init__(self) -> None:
        super().__init__("trajectory_generator")
        self._pub = self.create_publisher(JointTrajectory, CYCLE_TOPIC, LATCHED)
        self.published = 0
        self._params = ParamBinder(self, GeneratorConfig(), validate=self._validate, on_change=self._publish)
        self._publish(self._params.config)

    @staticmethod
    def _validate(cfg: GeneratorConfig) -> None:
        build_task(cfg)

    def _publish(self, cfg: GeneratorConfig) -> None:
        task = build_task(cfg)
        cycle = task.cycle(cfg.points_per_cycle)
        msg = cycle_to_msg(cycle)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub.publish(msg)
        self.published += 1
        ext = task.leg_extremes()
        self.get_logger().info(
            f"published {cfg.task} cycle #{self.published}: period {cfg.period:g} s, {cfg.points_per_cycle} points, "
            f"hip [{ext[0, 0]:.3f}, {ext[0, 1]:.3f}] rad, knee [{ext[1, 0]:.3f}, {ext[1, 1]:.3f}] rad, "
            f"phase_lag {math.degrees(cfg.phase_lag):.1f} deg"
        )


def _executor():
    # The node publishes only when its task changes, but with use_sim_time it takes every /clock
    # message; the events executor does that with far less Python work per message.
    from g2p_common.executor import SlicedEventsExecutor

    return SlicedEventsExecutor()


def main(args: list[str] | None = None) -> int:
    return run_node(TrajectoryGenerator, args, executor_factory=_executor)


if __name__ == "__main__":
    raise SystemExit(main())
