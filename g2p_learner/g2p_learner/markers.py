"""The robot as ``visualization_msgs/MarkerArray``: legs, tendons coloured by tension, foot paths.

No rclpy here: :class:`MarkerScene` takes checked samples (joint angles, tensions, desired
angles, each with its stamp) and fills one preallocated ``MarkerArray``; the ``visualizer``
node (:mod:`g2p_learner.visualizer_node`) only wires it to topics. The same functions read
markers back (:func:`feet_of`, :func:`markers_by_key`) for the tests and the renderer.

Markers, by namespace (``ns``) and ``id``; every one has the scene's fixed frame and the
stamp of the joint state it shows; all have lifetime 0 (they stay until replaced):

==============  =====  ============  =====================================================
ns              ids    type          what
==============  =====  ============  =====================================================
chassis         0      CUBE          the chassis box
legs            0      LINE_LIST     thigh and shank of each leg (fl, fr, hl, hr): hip-knee,
                                     knee-foot; fore legs orange, hind legs blue
joints          0      SPHERE_LIST   hips then knees (8 points)
feet            0      SPHERE_LIST   the four feet, legs in order
tendons         0      LINE_LIST     every tendon's path, segment by segment, tendons in the
                                     interface's order; each vertex coloured by its tendon's
                                     tension (blue slack ... red at ``max_tension_n``)
desired_path    0..3   LINE_STRIP    each foot's desired path over the last cycle
actual_path     0..3   LINE_STRIP    each foot's measured path over the last cycle
==============  =====  ============  =====================================================

The two path namespaces come in every ``path_every``-th message only (they are the bulk of
the bytes); a desired path is deleted (``DELETE``) when no desired angles came for a cycle,
e.g. between trials.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from g2p_common.leg_geometry import LegGeometry, TendonRouting, leg_points
from g2p_common.names import LEGS, N_TENDONS

NS_CHASSIS = "chassis"
NS_LEGS = "legs"
NS_JOINTS = "joints"
NS_FEET = "feet"
NS_TENDONS = "tendons"
NS_DESIRED = "desired_path"
NS_ACTUAL = "actual_path"

LEG_RGBA = {"f": (0.85, 0.55, 0.2, 1.0), "h": (0.2, 0.55, 0.85, 1.0)}  # as the simulated model
DESIRED_RGBA = (0.1, 0.7, 0.25, 0.9)
SLACK_RGBA = (0.55, 0.55, 0.6, 1.0)
# Tension colour scale, evenly spaced from 0 N to max_tension_n: blue, cyan, yellow-green, orange, red.
_TENSION_STOPS = np.array([[0.15, 0.3, 1.0], [0.0, 0.75, 0.9], [0.6, 0.85, 0.1], [1.0, 0.55, 0.0],
                           [0.85, 0.05, 0.05]])


def tension_rgba(tension_n: float, max_tension_n: float) -> tuple[float, float, float, float]:
    """Colour of a tendon: blue when slack, through cyan, yellow-green and orange, red at ``max_tension_n``."""
    u = min(max(tension_n / max_tension_n, 0.0), 1.0) * (len(_TENSION_STOPS) - 1)
    i = min(int(u), len(_TENSION_STOPS) - 2)
    c = _TENSION_STOPS[i] + (u - i) * (_TENSION_STOPS[i + 1] - _TENSION_STOPS[i])
    return float(c[0]), float(c[1]), float(c[2]), 1.0


class PathBuffer:
    """The last ``capacity`` samples of the four feet, with their stamps (preallocated ring)."""

    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise ValueError(f"a path needs room for at least 2 points, got {capacity}")
        self.capacity = capacity
        self._stamps = np.zeros(capacity, dtype=np.int64)
        self._points = np.zeros((capacity, len(LEGS), 3))
        self._head = 0
        self.count = 0

    def clear(self) -> None:
        self._head = 0
        self.count = 0

    @property
    def last_stamp_ns(self) -> int | None:
        return int(self._stamps[(self._head - 1) % self.capacity]) if self.count else None

    def append(self, stamp_ns: int, feet_m: np.ndarray) -> None:
        """Add the four feet (4, 3) at ``stamp_ns``; the oldest sample goes when full."""
        self._stamps[self._head] = stamp_ns
        self._points[self._head] = feet_m
        self._head = (self._head + 1) % self.capacity
        self.count = min(self.count + 1, self.capacity)

    def since(self, start_ns: int) -> np.ndarray:
        """(n, 4, 3) samples stamped at or after ``start_ns``, oldest first."""
        idx = (self._head - self.count + np.arange(self.count)) % self.capacity
        keep = idx[self._stamps[idx] >= start_ns]
        return self._points[keep]


@dataclass(frozen=True)
class SceneSettings:
    """What the scene draws and how (lengths in m, times in s)."""

    frame_id: str = "quad"
    sample_period_s: float = 1.0 / 30.0
    path_every: int = 15
    path_capacity: int = 512
    path_points: int = 90
    max_tension_n: float = 4.0  # the tasks' tensions lie below 3 N (activation 1 is 10 N)
    segment_width_m: float = 0.012
    tendon_width_m: float = 0.003
    path_width_m: float = 0.003


def _rgba(c: Iterable[float]) -> ColorRGBA:
    r, g, b, a = c
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def _marker(settings: SceneSettings, ns: str, mid: int, kind: int, n_points: int, width_m: float,
            rgba: Iterable[float]) -> Marker:
    m = Marker()
    m.header.frame_id = settings.frame_id
    m.ns = ns
    m.id = mid
    m.type = kind
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = width_m
    m.color = _rgba(rgba)
    m.lifetime = Duration()
    m.points = [Point() for _ in range(n_points)]
    return m


def _set_points(points: list[Point], xyz: np.ndarray) -> None:
    for p, (x, y, z) in zip(points, xyz.tolist(), strict=True):
        p.x, p.y, p.z = x, y, z


class MarkerScene:
    """Keeps the robot's latest state and foot paths and fills one MarkerArray from them.

    Args:
        geometry: the robot's dimensions (checked).
        settings: what to draw.

    Raises:
        ValueError: for a geometry or settings that cannot be drawn.
    """

    def __init__(self, geometry: LegGeometry, settings: SceneSettings) -> None:
        geometry.validate()
        if not settings.frame_id:
            raise ValueError("frame_id must name a frame, e.g. quad")
        if not settings.max_tension_n > 0:
            raise ValueError(f"max_tension_n must be > 0 N, got {settings.max_tension_n}")
        self.geometry = geometry
        self.settings = settings
        self._sample_ns = max(1, round(settings.sample_period_s * 1e9))
        self.actual = PathBuffer(settings.path_capacity)
        self.desired = PathBuffer(settings.path_capacity)
        self._tension_n: np.ndarray | None = None
        self._published = 0
        if not 2 <= settings.path_points <= settings.path_capacity:
            raise ValueError(f"path_points must be in [2, path_capacity={settings.path_capacity}], "
                             f"got {settings.path_points}")
        if settings.path_every < 1:
            raise ValueError(f"path_every must be >= 1, got {settings.path_every}")
        self._pool = [Point() for _ in range(2 * len(LEGS) * settings.path_points)]
        s = settings
        cx, cy, cz = geometry.chassis_center_m
        chassis = _marker(s, NS_CHASSIS, 0, Marker.CUBE, 0, 1.0, (0.55, 0.55, 0.6, 0.5))
        chassis.pose.position.x, chassis.pose.position.y, chassis.pose.position.z = cx, cy, cz
        hx, hy, hz = geometry.chassis_half_size_m
        chassis.scale.x, chassis.scale.y, chassis.scale.z = 2 * hx, 2 * hy, 2 * hz
        self._legs = _marker(s, NS_LEGS, 0, Marker.LINE_LIST, 4 * len(LEGS), s.segment_width_m, LEG_RGBA["f"])
        self._legs.colors = [_rgba(LEG_RGBA[leg[0]]) for leg in LEGS for _ in range(4)]
        self._joints = _marker(s, NS_JOINTS, 0, Marker.SPHERE_LIST, 2 * len(LEGS), 1.6 * s.segment_width_m,
                               (0.3, 0.3, 0.32, 1.0))
        self._feet = _marker(s, NS_FEET, 0, Marker.SPHERE_LIST, len(LEGS), 1.9 * s.segment_width_m,
                             (0.15, 0.15, 0.15, 1.0))
        self.routing = TendonRouting(geometry)
        # LINE_LIST vertices: segment k of tendon t joins its points k and k + 1.
        seg = [(st + k, st + k + 1) for st, n in zip(self.routing.starts, self.routing.lengths, strict=True)
               for k in range(n - 1)]
        self._tendon_vertex = np.array(seg).reshape(-1)
        self._vertex_tendon = np.repeat(np.arange(N_TENDONS), [2 * (n - 1) for n in self.routing.lengths])
        self._tendons = _marker(s, NS_TENDONS, 0, Marker.LINE_LIST, len(self._tendon_vertex), s.tendon_width_m,
                                SLACK_RGBA)
        self._tendons.colors = [_rgba(SLACK_RGBA) for _ in self._tendon_vertex]
        self._tendon_rgba = [_rgba(SLACK_RGBA) for _ in range(N_TENDONS)]
        self._desired = [_marker(s, NS_DESIRED, i, Marker.LINE_STRIP, 0, s.path_width_m, DESIRED_RGBA)
                         for i in range(len(LEGS))]
        self._actual = [_marker(s, NS_ACTUAL, i, Marker.LINE_STRIP, 0, s.path_width_m,
                                (*LEG_RGBA[leg[0]][:3], 0.7)) for i, leg in enumerate(LEGS)]
        self._body = [chassis, self._legs, self._joints, self._feet, self._tendons]
        self._array = MarkerArray()
        self._next_sample_ns: int | None = None
        self._last_ns: int | None = None

    # ------------------------------------------------------------------ inputs
    def set_tensions(self, tension_n: np.ndarray) -> None:
        """The latest 12 tensions (N), interface order."""
        self._tension_n = tension_n

    def wants_desired(self, stamp_ns: int) -> bool:
        """Whether desired angles stamped ``stamp_ns`` would be kept (one per sample period)."""
        last = self.desired.last_stamp_ns
        return last is None or stamp_ns < last or stamp_ns - last >= self._sample_ns

    def add_desired(self, stamp_ns: int, q_desired: np.ndarray) -> None:
        """Desired angles (8, rad) of one control tick; kept at the scene's sample period."""
        if not self.wants_desired(stamp_ns):
            return
        last = self.desired.last_stamp_ns
        if last is not None and stamp_ns < last:
            self.desired.clear()  # time went back (a reset of the clock or a replay from the start)
        self.desired.append(stamp_ns, leg_points(q_desired, self.geometry)[:, 2])

    def due(self, stamp_ns: int) -> bool:
        """Whether a joint state at ``stamp_ns`` is the next one to draw (one per sample period)."""
        if self._last_ns is not None and stamp_ns < self._last_ns:
            self._next_sample_ns = None  # time went back: start the paths afresh
            self.actual.clear()
            self.desired.clear()
        self._last_ns = stamp_ns
        return self._next_sample_ns is None or stamp_ns >= self._next_sample_ns

    def update(self, stamp_ns: int, q: np.ndarray, window_s: float) -> MarkerArray:
        """Draw joint angles ``q`` (8, rad) stamped ``stamp_ns``; call when :meth:`due` says so.

        Args:
            stamp_ns: the joint state's stamp.
            q: the 8 joint angles in the interface's order.
            window_s: how far back the foot paths reach (the task's cycle).

        Returns:
            the scene's MarkerArray (the same object each call, refilled).
        """
        # On a grid of sample periods (30 Hz of 10 ms ticks is 30 Hz, not one every 4 ticks),
        # started afresh after a gap of more than a period.
        nxt = self._next_sample_ns
        nxt = stamp_ns if nxt is None or stamp_ns - nxt >= self._sample_ns else nxt
        self._next_sample_ns = nxt + self._sample_ns
        pts = leg_points(q, self.geometry)
        self.actual.append(stamp_ns, pts[:, 2])
        stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        _set_points(self._legs.points, pts[:, (0, 1, 1, 2)].reshape(-1, 3))
        _set_points(self._joints.points, np.concatenate([pts[:, 0], pts[:, 1]]))
        _set_points(self._feet.points, pts[:, 2])
        _set_points(self._tendons.points, self.routing.points(q)[self._tendon_vertex])
        if self._tension_n is not None:
            for c, tension_n in zip(self._tendon_rgba, self._tension_n.tolist(), strict=True):
                c.r, c.g, c.b, c.a = tension_rgba(tension_n, self.settings.max_tension_n)
            self._tendons.colors = [self._tendon_rgba[t] for t in self._vertex_tendon.tolist()]
        markers = self._body
        if self._published % self.settings.path_every == 0:
            start_ns = stamp_ns - round(window_s * 1e9)
            self._fill_path(self._actual, self.actual.since(start_ns), 0)
            last_desired = self.desired.last_stamp_ns
            fresh = last_desired is not None and last_desired >= start_ns
            self._fill_path(self._desired, self.desired.since(start_ns) if fresh else None, len(LEGS))
            markers = [*self._body, *self._actual, *self._desired]
        self._published += 1
        for m in markers:
            m.header.stamp = stamp
        self._array.markers = markers
        return self._array

    def _fill_path(self, markers: list[Marker], samples: np.ndarray | None, pool_offset: int) -> None:
        n = 0 if samples is None else len(samples)
        per_leg = self.settings.path_points
        if n > per_leg:  # keep every k-th sample so each leg's path fits its share of the pool
            samples = samples[np.linspace(0, n - 1, per_leg).round().astype(int)]
            n = per_leg
        for i, marker in enumerate(markers):
            if n < 2:
                marker.action = Marker.DELETE
                marker.points = []
                continue
            marker.action = Marker.ADD
            start = (pool_offset + i) * per_leg
            points = self._pool[start:start + n]
            _set_points(points, samples[:, i])
            marker.points = points


def markers_by_key(msg: MarkerArray) -> dict[tuple[str, int], Marker]:
    """The markers of a message by (ns, id) (works on rosbags' decoded messages too)."""
    return {(m.ns, int(m.id)): m for m in msg.markers}


def points_of(marker) -> np.ndarray:
    """(n, 3) points of a marker."""
    return np.array([[p.x, p.y, p.z] for p in marker.points], dtype=np.float64).reshape(-1, 3)


def feet_of(msg: MarkerArray) -> np.ndarray:
    """(4, 3) foot positions drawn in a message, legs in order.

    Raises:
        KeyError: if the message has no feet marker.
    """
    return points_of(markers_by_key(msg)[(NS_FEET, 0)])
