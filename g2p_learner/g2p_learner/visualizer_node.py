"""``visualizer``: the robot on ``/quad/markers`` for Foxglove's 3D panel and RViz.

    ros2 run g2p_learner visualizer [--ros-args --params-file config/visualizer.yaml]

Subscribes to ``/quad/joint_states``, ``/quad/tendon_state``, ``/g2p/desired`` and (for the
task's period) ``/trajectory/cycle``, and publishes ``visualization_msgs/MarkerArray`` on
``/quad/markers``: each leg's segments from forward kinematics
(:mod:`g2p_common.leg_geometry`), its three tendons coloured by tension, each foot's
desired path over the last cycle and the trail of its measured path over the same time
(the markers are listed in :mod:`g2p_learner.markers`). Every marker is in the one fixed
frame ``frame_id`` (default ``quad``; there is no TF: set the viewer's fixed frame to it).

Markers are paced by robot time, the stamps of the joint states: one message per
``1 / rate_hz`` s of robot time, stamped with the joint state it shows, whatever the wall
clock does (lockstep runs faster than real time, a bag replayed through ``replay`` as
recorded). The node never reads its own clock, so ``use_sim_time`` does not matter. A stamp
that goes back (a replay started again) starts the paths afresh.

The node reads each message's stamp from its bytes and decodes only the messages it draws:
one joint state and one desired state per sample period, the latest tendon state when it draws.
Bad input among them (wrong joint names, arrays of the wrong length, NaN or infinite values, bytes
that do not decode) is refused: each refusal is counted per topic and logged (throttled) with the
count so far, and the node goes on with the next message (the next joint state is then drawn);
the counts are logged again at shutdown.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from g2p_common.executor import SlicedEventsExecutor
from g2p_common.leg_geometry import LegGeometry
from g2p_common.names import JOINT_NAMES, N_JOINTS, N_TENDONS
from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_common.qos import LATCHED
from g2p_common.validate import BadArrayError, finite_array
from g2p_learner.markers import MarkerScene, SceneSettings
from g2p_msgs.msg import QuadKinematics, TendonState

MARKERS_TOPIC = "/quad/markers"
_STAMP_LE, _STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")
DEFAULT_CYCLE_S = 3.6
"""Reach of the foot paths (s) until a task's cycle arrives (the trot's period in config/)."""
_WARN_THROTTLE_S = 2.0
_MIN_PATH_CAPACITY = 512

# Viewers and the recorder subscribe reliably; a short history is enough for a drawing.
MARKERS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
# The node only draws: best effort, so it never makes the control loop's writers wait or resend.
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)

_G = LegGeometry()
_S = SceneSettings()


@dataclass(frozen=True)
class VisualizerConfig:
    """Parameters of the visualizer (fixed at start). Geometry defaults: the simulated model's."""

    rate_hz: float = field(default=30.0, metadata={"doc": "marker messages per second of robot time"})
    frame_id: str = field(default=_S.frame_id, metadata={"doc": "the fixed frame of every marker"})
    trail_s: float = field(default=0.0, metadata={
        "doc": "s of robot time the foot paths reach back; 0 = the task's period from /trajectory/cycle"})
    path_every: int = field(default=_S.path_every, metadata={
        "doc": "the foot paths go in every n-th message (they are most of the bytes)"})
    path_points: int = field(default=_S.path_points, metadata={"doc": "at most this many points per foot path"})
    max_tension_n: float = field(default=_S.max_tension_n, metadata={
        "doc": "N drawn red (a trot's tensions: median 1.2 N, 99% below 2.6 N); 0 N is blue"})
    hip_positions_m: tuple[float, ...] = field(default=_G.hip_positions_m, metadata={
        "doc": "x, y, z of each hip in the frame, legs fl, fr, hl, hr (12 values)"})
    thigh_length_m: float = field(default=_G.thigh_length_m, metadata={"doc": "hip to knee (m)"})
    shank_length_m: float = field(default=_G.shank_length_m, metadata={"doc": "knee to foot (m)"})

    def geometry(self) -> LegGeometry:
        return LegGeometry(hip_positions_m=self.hip_positions_m, thigh_length_m=self.thigh_length_m,
                           shank_length_m=self.shank_length_m)

    def scene_settings(self) -> SceneSettings:
        longest_s = self.trail_s if self.trail_s > 0 else 60.0
        return SceneSettings(
            frame_id=self.frame_id, sample_period_s=1.0 / self.rate_hz, path_every=self.path_every,
            path_capacity=max(_MIN_PATH_CAPACITY, self.path_points, math.ceil(1.2 * longest_s * self.rate_hz)),
            path_points=self.path_points, max_tension_n=self.max_tension_n)


def validate_visualizer_config(cfg: VisualizerConfig) -> None:
    """Raises ValueError with the reason for a bad setting."""
    if not (math.isfinite(cfg.rate_hz) and 0.1 <= cfg.rate_hz <= 1000.0):
        raise ValueError(f"rate_hz must be in [0.1, 1000] Hz of robot time, got {cfg.rate_hz}")
    if not (math.isfinite(cfg.trail_s) and 0.0 <= cfg.trail_s <= 600.0):
        raise ValueError(f"trail_s must be in [0, 600] s (0: the task's period), got {cfg.trail_s}")
    if not 2 <= cfg.path_points <= 10_000:
        raise ValueError(f"path_points must be in [2, 10000], got {cfg.path_points}")
    if not 1 <= cfg.path_every <= 10_000:
        raise ValueError(f"path_every must be in [1, 10000], got {cfg.path_every}")
    if not (math.isfinite(cfg.max_tension_n) and cfg.max_tension_n > 0):
        raise ValueError(f"max_tension_n must be > 0 N, got {cfg.max_tension_n}")
    if not cfg.frame_id.strip():
        raise ValueError("frame_id must name a frame, e.g. quad")
    cfg.geometry().validate()


def cycle_period_s(msg: JointTrajectory) -> float:
    """Period (s) of a task cycle whose n points sit at t_k = k * period / n.

    Raises:
        ValueError: if the cycle has fewer than two points or does not advance in time.
    """
    n = len(msg.points)
    if n < 2:
        raise ValueError(f"a cycle needs at least 2 points, got {n}")
    last = msg.points[-1].time_from_start
    t_last = last.sec + 1e-9 * last.nanosec
    period = t_last * n / (n - 1)
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"the cycle's last point is at {t_last} s; it must be > 0")
    return period


class VisualizerNode(Node):
    """Publishes the robot's markers from its joint states, tensions and desired angles.

    Args:
        parameter_overrides: parameters given in code.

    Raises:
        ValueError: on bad parameters (the message says which and why).
    """

    def __init__(self, parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__("visualizer", parameter_overrides=parameter_overrides or [])
        self._params = ParamBinder(self, VisualizerConfig(), validate_visualizer_config)
        cfg = self.config = self._params.config
        self.scene = MarkerScene(cfg.geometry(), cfg.scene_settings())
        self._window_s = cfg.trail_s if cfg.trail_s > 0 else DEFAULT_CYCLE_S
        self.rejected = {"joint_states": 0, "tendon_state": 0, "desired": 0, "cycle": 0}
        self.published = 0
        self._orders: dict[tuple[str, ...], np.ndarray] = {}
        self._pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, MARKERS_QOS)
        self._tension_raw: bytes | None = None
        # Raw subscriptions: a message is decoded only if it is drawn (its stamp is read from the bytes).
        self.create_subscription(JointState, "/quad/joint_states", self._on_joint_state, INPUT_QOS, raw=True)
        self.create_subscription(TendonState, "/quad/tendon_state", self._on_tendon_state, INPUT_QOS, raw=True)
        self.create_subscription(QuadKinematics, "/g2p/desired", self._on_desired, INPUT_QOS, raw=True)
        self.create_subscription(JointTrajectory, "/trajectory/cycle", self._on_cycle, LATCHED)
        self.get_logger().info(
            f"publishing {MARKERS_TOPIC} in frame '{cfg.frame_id}' at {cfg.rate_hz:g} Hz of robot time; "
            f"foot paths over {'the task period' if cfg.trail_s == 0 else f'{cfg.trail_s:g} s'}")

    # --------------------------------------------------------------- callbacks
    def _on_joint_state(self, data: bytes) -> None:
        stamp_ns = self._stamp_ns("joint_states", data)
        if stamp_ns is None or not self.scene.due(stamp_ns):
            return
        msg = self._decode("joint_states", data, JointState)
        q = None if msg is None else self._angles("joint_states", msg.name, msg.position)
        if q is None:
            return
        self._update_tensions()
        self._pub.publish(self.scene.update(stamp_ns, q, self._window_s))
        self.published += 1

    def _on_tendon_state(self, data: bytes) -> None:
        self._tension_raw = data  # decoded when the next markers are drawn

    def _update_tensions(self) -> None:
        data, self._tension_raw = self._tension_raw, None
        msg = None if data is None else self._decode("tendon_state", data, TendonState)
        if msg is None:
            return
        try:
            self.scene.set_tensions(finite_array(msg.tension, N_TENDONS, "tendon tensions"))
        except BadArrayError as exc:
            self._reject("tendon_state", str(exc))

    def _on_desired(self, data: bytes) -> None:
        stamp_ns = self._stamp_ns("desired", data)
        if stamp_ns is None or not self.scene.wants_desired(stamp_ns):
            return
        msg = self._decode("desired", data, QuadKinematics)
        q = None if msg is None else self._angles("desired", msg.joint_names, msg.position)
        if q is not None:
            self.scene.add_desired(stamp_ns, q)

    def _on_cycle(self, msg: JointTrajectory) -> None:
        if self.config.trail_s > 0:
            return
        try:
            self._window_s = cycle_period_s(msg)
        except ValueError as exc:
            self._reject("cycle", str(exc))

    # ----------------------------------------------------------------- helpers
    def _stamp_ns(self, topic: str, data: bytes) -> int | None:
        """The header stamp of a serialized message (CDR: 4 bytes of encapsulation, then sec, nanosec)."""
        if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
            self._reject(topic, f"not a CDR message with a header ({len(data)} bytes)")
            return None
        sec, nanosec = (_STAMP_LE if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)
        return sec * 1_000_000_000 + nanosec

    def _decode(self, topic: str, data: bytes, cls: type):
        try:
            return deserialize_message(data, cls)
        except Exception as exc:  # the C deserializer raises assorted errors on bad bytes
            self._reject(topic, f"cannot decode {len(data)} bytes as {cls.__name__}: {exc}")
            return None

    def _angles(self, topic: str, names, position) -> np.ndarray | None:
        """The 8 angles in the interface's order, or None (counted and logged) if the message is bad."""
        key = tuple(names)
        order = self._orders.get(key)
        if order is None:
            if sorted(key) != sorted(JOINT_NAMES):
                self._reject(topic, f"joint names must be the 8 joints {', '.join(JOINT_NAMES)}, got {list(key)}")
                return None
            order = np.array([key.index(j) for j in JOINT_NAMES])
            self._orders[key] = order
        try:
            return finite_array(position, N_JOINTS, "joint positions")[order]
        except BadArrayError as exc:
            self._reject(topic, str(exc))
            return None

    def _reject(self, topic: str, why: str) -> None:
        self.rejected[topic] += 1
        self.get_logger().warning(f"{topic} message refused ({self.rejected[topic]} so far): {why}",
                                  throttle_duration_sec=_WARN_THROTTLE_S)

    def close(self) -> None:
        """Log what was published and refused (called by the shared main at shutdown)."""
        refused = ", ".join(f"{k} {v}" for k, v in self.rejected.items() if v)
        self.get_logger().info(f"published {self.published} marker messages; refused: {refused or 'none'}")


def main(args: list[str] | None = None) -> int:
    # The events executor: three streams at the control rate cost far less Python per message.
    return run_node(VisualizerNode, args, executor_factory=SlicedEventsExecutor)


if __name__ == "__main__":
    raise SystemExit(main())
