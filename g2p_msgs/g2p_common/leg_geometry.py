"""Forward kinematics of the quadruped's planar two-link legs, and where its tendons run.

Pure numpy, no rclpy and no simulator: the visualizer, the report and a user's scripts share
it, and the learner never needs the MuJoCo package to draw a leg.

Frame: one fixed frame for the whole robot (the visualizer calls it ``quad``), x towards the
front of the body, y to its left, z up. The defaults are the simulated model's
(``quad_sim_driver/assets/quad.xml``): its world frame, floor at z = 0, hips 0.35 m above
it; a test checks every default point against MuJoCo. For the real robot give the measured
hip positions and segment lengths.

Joint convention (the interface's: positive = flexion, radians). Each leg swings in the
x-z plane through its hip. The thigh hangs at angle ``hip`` from straight down, swung towards
the body's middle by flexion; knee flexion swings the shank the other way, so the shank's
angle from straight down is ``hip - knee``. The fore legs' middle lies behind the hip (-x),
the hind legs' in front of it (+x). In MuJoCo terms: a rotation by ``phi`` about +y maps
(x, z) to (x cos phi + z sin phi, -x sin phi + z cos phi); the thigh turns by
``phi_thigh = -inward * hip`` and the shank by ``phi_shank = -inward * (hip - knee)``, with
``inward`` the sign of x from the hip to the body's middle.

Tendons (m0 extends the hip and flexes the knee, m1 flexes the hip, m2 extends both): each
runs from its motor spool on the chassis down through an eyelet, past one side of the hip
wrap, and, for the two-joint tendons, a guide on the thigh and one side of the knee wrap, to
its attachment. :func:`tendon_paths` gives those points; the points on the wraps are where
the cable meets each wrap with the leg straight (a drawing, not the exact tangent).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from g2p_common.names import LEGS, N_JOINTS, TENDONS_PER_LEG

POINTS_PER_LEG = 3
"""Points of a leg from :func:`leg_points`: hip, knee, foot."""

_HIP_SIDE = {"m0": -1.0, "m1": 1.0, "m2": -1.0}  # x side of the hip wrap, times ``inward``
_KNEE_SIDE = {"m0": -1.0, "m2": 1.0}  # x side of the knee wrap, times ``inward``


def leg_inward_sign(leg: str) -> float:
    """Sign of x from a leg's hip to the body's middle: -1 for fore legs, +1 for hind legs.

    Raises:
        KeyError: for a leg name not in LEGS.
    """
    if leg not in LEGS:
        raise KeyError(f"unknown leg {leg!r}; legs are {', '.join(LEGS)}")
    return -1.0 if leg.startswith("f") else 1.0


def leg_side_sign(leg: str) -> float:
    """+1 for the left legs (+y), -1 for the right legs."""
    if leg not in LEGS:
        raise KeyError(f"unknown leg {leg!r}; legs are {', '.join(LEGS)}")
    return 1.0 if leg.endswith("l") else -1.0


@dataclass(frozen=True)
class LegGeometry:
    """Dimensions of the robot in metres, in the fixed frame (see the module docstring).

    The defaults are the simulated model's (``quad_sim_driver.model.QuadDimensions``).
    """

    hip_positions_m: tuple[float, ...] = (
        0.09, 0.075, 0.35,
        0.09, -0.075, 0.35,
        -0.09, 0.075, 0.35,
        -0.09, -0.075, 0.35,
    )
    """x, y, z of each leg's hip axis, legs in the order fl, fr, hl, hr (12 values)."""
    thigh_length_m: float = 0.10
    shank_length_m: float = 0.11
    chassis_center_m: tuple[float, float, float] = (0.0, 0.0, 0.35)
    chassis_half_size_m: tuple[float, float, float] = (0.12, 0.05, 0.02)
    # Tendon routing, relative to the hip (chassis points) or to the segment (leg points).
    hip_wrap_radius_m: float = 0.012
    knee_wrap_radius_m: float = 0.010
    attach_offset_m: float = 0.011
    m1_attach_depth_m: float = 0.035
    shank_attach_depth_m: float = 0.03
    via_depth_m: float = 0.04
    tendon_spacing_m: float = 0.007
    eyelet_height_m: float = 0.03
    spool_height_m: float = 0.11

    def validate(self) -> None:
        """Raises ValueError with the reason for a dimension that cannot describe a leg."""
        if len(self.hip_positions_m) != 3 * len(LEGS):
            raise ValueError(f"hip_positions_m needs {3 * len(LEGS)} values (x, y, z of {', '.join(LEGS)}), "
                             f"got {len(self.hip_positions_m)}")
        if not all(math.isfinite(v) and abs(v) < 100.0 for v in self.hip_positions_m):
            raise ValueError(f"hip_positions_m must be finite metres (|v| < 100), got {list(self.hip_positions_m)}")
        for name in ("thigh_length_m", "shank_length_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 < v < 10.0):
                raise ValueError(f"{name} must be a length in (0, 10) m, got {v}")

    def hips(self) -> np.ndarray:
        """(4, 3) hip positions (m), legs in LEGS order."""
        return np.asarray(self.hip_positions_m, dtype=np.float64).reshape(len(LEGS), 3)


def _rotate_y(p: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Points ``p`` (..., 3) rotated by ``phi`` (...) about +y."""
    c, s = np.cos(phi), np.sin(phi)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    return np.stack([x * c + z * s, np.broadcast_to(y, c.shape), -x * s + z * c], axis=-1)


def _inward() -> np.ndarray:
    return np.array([leg_inward_sign(leg) for leg in LEGS])


def segment_angles(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations about +y (rad) of each thigh and shank.

    Args:
        q: (..., 8) joint angles in the interface's order.

    Returns:
        (phi_thigh, phi_shank), each (..., 4), legs in LEGS order.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != N_JOINTS:
        raise ValueError(f"joint angles: expected {N_JOINTS} per sample, got {q.shape[-1]}")
    hip, knee = q[..., 0::2], q[..., 1::2]
    inward = _inward()
    return -inward * hip, -inward * (hip - knee)


def leg_points(q: np.ndarray, geom: LegGeometry | None = None) -> np.ndarray:
    """Hip, knee and foot of every leg.

    Args:
        q: (..., 8) joint angles (rad) in the interface's order.
        geom: the robot's dimensions; default the simulated model's.

    Returns:
        (..., 4, 3, 3): legs in LEGS order; points hip, knee, foot; x, y, z in metres.

    Raises:
        ValueError: if the last axis of ``q`` is not 8 long.
    """
    geom = geom or LegGeometry()
    phi_t, phi_s = segment_angles(q)
    hips = np.broadcast_to(geom.hips(), (*phi_t.shape, 3))
    down_t = np.array([0.0, 0.0, -geom.thigh_length_m])
    down_s = np.array([0.0, 0.0, -geom.shank_length_m])
    knee = hips + _rotate_y(down_t, phi_t)
    foot = knee + _rotate_y(down_s, phi_s)
    return np.stack([hips, knee, foot], axis=-2)


def foot_positions(q: np.ndarray, geom: LegGeometry | None = None) -> np.ndarray:
    """(..., 4, 3) foot positions (m) of joint angles ``q`` (..., 8); see :func:`leg_points`."""
    return leg_points(q, geom)[..., 2, :]


class TendonRouting:
    """The tendons' path points of one geometry, tabulated once and placed per pose with numpy.

    Every tendon's points are, in order: the spool (at rest), the eyelet, the hip wrap (all
    fixed to the chassis), then for m0 and m2 the thigh guide and the knee wrap (on the
    thigh), and last the attachment (on the thigh for m1, on the shank for m0 and m2).

    Args:
        geom: the robot's dimensions; default the simulated model's.
    """

    FIXED, THIGH, SHANK = 0, 1, 2

    def __init__(self, geom: LegGeometry | None = None) -> None:
        geom = geom or LegGeometry()
        self.geometry = geom
        a, lt = geom.attach_offset_m, geom.thigh_length_m
        hips = geom.hips()
        local, frame, leg_of, lengths = [], [], [], []
        for i, leg in enumerate(LEGS):
            inward, side = leg_inward_sign(leg), leg_side_sign(leg)
            for j, m in enumerate(TENDONS_PER_LEG):
                dy = side * (j - 1) * geom.tendon_spacing_m
                x_wrap = _HIP_SIDE[m] * inward * geom.hip_wrap_radius_m
                pts = [(hips[i] + (x_wrap, dy, z), self.FIXED)
                       for z in (geom.spool_height_m, geom.eyelet_height_m, 0.0)]
                if m in _KNEE_SIDE:
                    kx = _KNEE_SIDE[m] * inward
                    pts.append((np.array([-inward * a, dy, -geom.via_depth_m]), self.THIGH))
                    pts.append((np.array([kx * geom.knee_wrap_radius_m, dy, -lt]), self.THIGH))
                    pts.append((np.array([kx * a, dy, -geom.shank_attach_depth_m]), self.SHANK))
                else:
                    pts.append((np.array([inward * a, dy, -geom.m1_attach_depth_m]), self.THIGH))
                for xyz, f in pts:
                    local.append(xyz)
                    frame.append(f)
                    leg_of.append(i)
                lengths.append(len(pts))
        self._local = np.array(local, dtype=np.float64)
        self._frame = np.array(frame)
        self._leg = np.array(leg_of)
        self._thigh = self._frame == self.THIGH
        self._shank = self._frame == self.SHANK
        self._thigh_leg, self._shank_leg = self._leg[self._thigh], self._leg[self._shank]
        self.lengths = tuple(lengths)
        """Points of each tendon, in the interface's tendon order."""
        self.starts = tuple(int(v) for v in np.cumsum((0, *lengths[:-1])))

    @property
    def n_points(self) -> int:
        return len(self._local)

    def points(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """(n_points, 3) path points (m) of all twelve tendons for 8 joint angles ``q`` (rad).

        Tendon k's points are rows ``starts[k] : starts[k] + lengths[k]``.

        Raises:
            ValueError: if ``q`` is not 8 values.
        """
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        pts = leg_points(q, self.geometry)
        phi_t, phi_s = segment_angles(q)
        out = self._local.copy()
        th, sh = self._thigh, self._shank
        out[th] = pts[self._thigh_leg, 0] + _rotate_y(self._local[th], phi_t[self._thigh_leg])
        out[sh] = pts[self._shank_leg, 1] + _rotate_y(self._local[sh], phi_s[self._shank_leg])
        return out


def tendon_paths(q: Sequence[float] | np.ndarray, geom: LegGeometry | None = None) -> list[np.ndarray]:
    """The points each tendon runs through, for one pose (see :class:`TendonRouting`).

    Args:
        q: 8 joint angles (rad) in the interface's order.
        geom: the robot's dimensions; default the simulated model's.

    Returns:
        12 arrays in the interface's tendon order, each (k, 3) metres (k = 6 for m0 and m2,
        4 for m1).

    Raises:
        ValueError: if ``q`` is not 8 values.
    """
    routing = TendonRouting(geom)
    pts = routing.points(q)
    return [pts[s:s + n] for s, n in zip(routing.starts, routing.lengths, strict=True)]
