"""Cyclic joint-space tasks for the quadruped's legs: ``trot`` and ``orbit``.

Pure module (numpy only, no rclpy): the ``trajectory_generator`` node publishes a cycle of a
task built here, and the learner may build the same task in-process.

Every task is periodic with period ``period_s``. Each leg follows the same closed curve in its
(hip, knee) plane; the diagonal pairs of :data:`g2p_common.names.TROT_PAIRS` move in step and
the second pair runs half a cycle behind the first. Angles are in radians, positive = flexion
(the convention of every joint angle in the graph, the same for all legs).

``trot``
    hip(t)  = offset[0] + amplitude[0] * sin(w t + phi)
    knee(t) = offset[1] + amplitude[1] * sin(w t + phi - phase_lag)
    with w = 2 pi / period_s and phi = 0 for the first pair, pi for the second. Derivatives
    are analytic.

``orbit``
    Ten control points are placed at phases theta_k = 2 pi k / 10 (k = 0..9) on the trot's
    curve (an ellipse centred at ``offset`` with semi-axes ``amplitude``; axis-aligned when
    phase_lag = pi/2, tilted otherwise), and the radius of point k from the centre is scaled
    by ``features[k]``:
        p_k = offset + features[k] * (amplitude[0] sin theta_k, amplitude[1] sin(theta_k - phase_lag)).
    Point k is reached at t = k period_s / 10 and the curve through the ten points is a
    periodic cubic spline in time for each joint: exactly periodic, continuous in position,
    velocity and acceleration (C2). With all features 1 it approximates the trot.

A task whose angles leave the joint ranges (:class:`JointLimits`, by default the robot's hard
stops) anywhere on the cycle is rejected by :func:`make_task` with a :class:`TaskError` saying
which joint, by how much, and what to change.
"""
from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from g2p_common.names import JOINT_NAMES, LEGS, N_JOINTS, TROT_PAIRS, leg_joint_indices

TASK_KINDS: tuple[str, ...] = ("trot", "orbit")
N_FEATURES = 10
"""Number of orbit control points (and of ``features``)."""

HIP_LIMITS_RAD: tuple[float, float] = (-0.9, 0.9)
KNEE_LIMITS_RAD: tuple[float, float] = (-0.05, 1.8)
"""The robot's hard stops (rad; 0 = leg hanging straight down, positive = flexion)."""

DEFAULT_PERIOD_S = 3.6
DEFAULT_AMPLITUDE_RAD: tuple[float, float] = (0.5, 0.5)
DEFAULT_OFFSET_RAD: tuple[float, float] = (0.0, 0.8)
DEFAULT_PHASE_LAG_RAD = math.pi / 2
DEFAULT_FEATURES: tuple[float, ...] = (1.0,) * N_FEATURES

MAX_PERIOD_S = 600.0


class TaskError(ValueError):
    """A task's parameters are malformed or the task leaves the joint ranges."""


@dataclass(frozen=True)
class JointLimits:
    """Allowed (low, high) angle of the hip and of the knee (rad), the same for every leg.

    Raises:
        TaskError: if a range is not finite or low >= high.
    """

    hip_rad: tuple[float, float] = HIP_LIMITS_RAD
    knee_rad: tuple[float, float] = KNEE_LIMITS_RAD

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("hip", self.hip_rad), ("knee", self.knee_rad)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise TaskError(f"{name} limits must be finite with low < high, got ({lo}, {hi})")

    def as_array(self) -> np.ndarray:
        """(2, 2) array: row 0 hip (low, high), row 1 knee (low, high)."""
        return np.array([self.hip_rad, self.knee_rad], dtype=np.float64)

    def joint_range(self) -> np.ndarray:
        """(8, 2) array of (low, high) per joint, in the joint order (g2p_common.names)."""
        return np.tile(self.as_array(), (len(LEGS), 1))


@dataclass(frozen=True)
class Cycle:
    """One period of a task, sampled at ``n`` equally spaced times.

    Attributes:
        kind: task kind (``trot`` or ``orbit``).
        period_s: the period (s).
        times_s: (n,) sample times in [0, period_s), the first 0.
        q, qd, qdd: (n, 8) joint angles (rad), velocities (rad/s), accelerations (rad/s^2),
            columns in the joint order (g2p_common.names).
    """

    kind: str
    period_s: float
    times_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def _leg_phase_shifts_s(period_s: float) -> np.ndarray:
    """Time shift (s) of each leg: 0 for the first trot pair, half a period for the second."""
    first_pair = TROT_PAIRS[0]
    return np.array([0.0 if leg in first_pair else 0.5 * period_s for leg in LEGS])


class Task(abc.ABC):
    """A periodic joint-space task: one closed (hip, knee) curve per leg, legs phase-shifted."""

    kind: str = ""

    def __init__(self, period_s: float, amplitude: Sequence[float], offset: Sequence[float],
                 phase_lag: float) -> None:
        self.period_s = _check_period(period_s)
        self.amplitude = _check_pair(amplitude, "amplitude", nonnegative=True)
        self.offset = _check_pair(offset, "offset", nonnegative=False)
        if not math.isfinite(phase_lag):
            raise TaskError(f"phase_lag must be finite (rad), got {phase_lag}")
        self.phase_lag = float(phase_lag)
        self._shifts_s = _leg_phase_shifts_s(self.period_s)

    @abc.abstractmethod
    def _leg_curve(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The unshifted leg curve at times ``t_s`` (m,): three (m, 2) arrays (hip, knee)."""

    @abc.abstractmethod
    def leg_extremes(self) -> np.ndarray:
        """(2, 2) exact (min, max) over a cycle of the hip (row 0) and the knee (row 1)."""

    def sample(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint angles, velocities and accelerations at time(s) ``t_s``.

        Args:
            t_s: a time (s) or an array of times; any real value (the task is periodic).

        Returns:
            (q, qd, qdd): each (8,) for a scalar time, (m, 8) for m times, in the joint order.

        Raises:
            TaskError: if a time is NaN or infinite.
        """
        t = np.asarray(t_s, dtype=np.float64)
        scalar = t.ndim == 0
        t = t.reshape(-1)
        if not np.all(np.isfinite(t)):
            raise TaskError("sample times must be finite")
        out = [np.empty((t.size, N_JOINTS)) for _ in range(3)]
        for leg, shift in zip(LEGS, self._shifts_s, strict=True):
            cols = list(leg_joint_indices(leg))
            for arr, part in zip(out, self._leg_curve(t - shift), strict=True):
                arr[:, cols] = part
        if scalar:
            return out[0][0], out[1][0], out[2][0]
        return out[0], out[1], out[2]

    def cycle(self, n_points: int) -> Cycle:
        """One period sampled at ``n_points`` equally spaced times from 0 (the end excluded).

        Raises:
            TaskError: if ``n_points`` < 4.
        """
        if int(n_points) != n_points or n_points < 4:
            raise TaskError(f"a cycle needs at least 4 points, got {n_points}")
        times = np.arange(int(n_points)) * (self.period_s / int(n_points))
        q, qd, qdd = self.sample(times)
        return Cycle(self.kind, self.period_s, times, q, qd, qdd)

    def check_limits(self, limits: JointLimits) -> None:
        """Raise TaskError if the cycle leaves ``limits`` anywhere (checked exactly, not sampled)."""
        ext = self.leg_extremes()
        lim = limits.as_array()
        for row, joint in enumerate(("hip", "knee")):
            lo, hi = ext[row]
            if lo < lim[row, 0] or hi > lim[row, 1]:
                raise TaskError(
                    f"{self.kind} task leaves the {joint} range [{lim[row, 0]:g}, {lim[row, 1]:g}] rad: "
                    f"it spans [{lo:.4f}, {hi:.4f}] rad; reduce amplitude or features, or move offset"
                )


class TrotTask(Task):
    """Sinusoidal hip and knee, the knee ``phase_lag`` behind the hip (see the module doc).

    Args:
        period_s: cycle period (s, > 0).
        amplitude: (hip, knee) amplitudes (rad, >= 0).
        offset: (hip, knee) centre angles (rad).
        phase_lag: knee phase behind the hip (rad).

    Raises:
        TaskError: on a malformed parameter.
    """

    kind = "trot"

    def _leg_curve(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = 2.0 * math.pi / self.period_s
        phase = w * t_s[:, None] - np.array([0.0, self.phase_lag])
        s, c = np.sin(phase), np.cos(phase)
        a = self.amplitude
        return self.offset + a * s, a * w * c, -a * w * w * s

    def leg_extremes(self) -> np.ndarray:
        return np.stack([self.offset - self.amplitude, self.offset + self.amplitude], axis=1)


class PeriodicCubicSpline:
    """Periodic cubic spline through values at equally spaced knots, for several channels.

    Args:
        values: (n, c) values at knots t_k = k * period_s / n, k = 0..n-1; the curve returns
            to values[0] at t = period_s.
        period_s: the period (s, > 0).

    The second derivatives at the knots solve the cyclic system
    M[k-1] + 4 M[k] + M[k+1] = 6 (y[k-1] - 2 y[k] + y[k+1]) / h^2, which makes position,
    velocity and acceleration continuous everywhere, the wrap-around included.
    """

    def __init__(self, values: np.ndarray, period_s: float) -> None:
        y = np.asarray(values, dtype=np.float64)
        if y.ndim != 2 or y.shape[0] < 3:
            raise TaskError(f"a periodic spline needs an (n>=3, c) array of knot values, got shape {y.shape}")
        n = y.shape[0]
        h = period_s / n
        system = 4.0 * np.eye(n) + np.roll(np.eye(n), 1, axis=1) + np.roll(np.eye(n), -1, axis=1)
        rhs = 6.0 * (np.roll(y, 1, axis=0) - 2.0 * y + np.roll(y, -1, axis=0)) / (h * h)
        m = np.linalg.solve(system, rhs)
        y1, m1 = np.roll(y, -1, axis=0), np.roll(m, -1, axis=0)
        # Segment k on s = t - t_k in [0, h]: y = c0 + c1 s + c2 s^2 + c3 s^3.
        self._coef = np.stack([
            y,
            (y1 - y) / h - h * (2.0 * m + m1) / 6.0,
            0.5 * m,
            (m1 - m) / (6.0 * h),
        ])  # (4, n, c)
        self.n = n
        self.h = h
        self.period_s = period_s

    def __call__(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second derivative at times ``t_s`` (m,): three (m, c) arrays."""
        phase = np.mod(np.asarray(t_s, dtype=np.float64), self.period_s)
        k = np.minimum((phase // self.h).astype(np.int64), self.n - 1)
        s = (phase - k * self.h)[:, None]
        c0, c1, c2, c3 = (self._coef[i, k] for i in range(4))
        pos = c0 + s * (c1 + s * (c2 + s * c3))
        vel = c1 + s * (2.0 * c2 + 3.0 * s * c3)
        acc = 2.0 * c2 + 6.0 * s * c3
        return pos, vel, acc

    def extremes(self) -> np.ndarray:
        """(c, 2) exact (min, max) of each channel over a period."""
        c0, c1, c2, c3 = self._coef
        lo = c0.min(axis=0)  # knot values
        hi = c0.max(axis=0)
        # Interior stationary points of each segment: c1 + 2 c2 s + 3 c3 s^2 = 0.
        a, b, c = 3.0 * c3, 2.0 * c2, c1
        disc = b * b - 4.0 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
            quad = np.abs(a) > 1e-12 * (np.abs(b) + np.abs(c) + 1e-300)
            cands = [
                np.where(quad, (-b + root) / (2.0 * a), np.nan),
                np.where(quad, (-b - root) / (2.0 * a), -c / b),
            ]
        for s in cands:
            ok = np.isfinite(s) & (s > 0.0) & (s < self.h)
            s = np.where(ok, s, 0.0)
            val = c0 + s * (c1 + s * (c2 + s * c3))
            lo = np.minimum(lo, np.where(ok, val, np.inf).min(axis=0))
            hi = np.maximum(hi, np.where(ok, val, -np.inf).max(axis=0))
        return np.stack([lo, hi], axis=1)


class OrbitTask(Task):
    """A closed C2 curve through ten feature-scaled points around an ellipse (see the module doc).

    Args:
        features: 10 radius scales (>= 0) of the control points.
        period_s, amplitude, offset, phase_lag: as for :class:`TrotTask`; they place the
            ellipse the control points sit on.

    Raises:
        TaskError: on a malformed parameter.
    """

    kind = "orbit"

    def __init__(self, features: Sequence[float], period_s: float, amplitude: Sequence[float],
                 offset: Sequence[float], phase_lag: float) -> None:
        super().__init__(period_s, amplitude, offset, phase_lag)
        f = np.asarray(features, dtype=np.float64).reshape(-1)
        if f.size != N_FEATURES:
            raise TaskError(f"orbit needs {N_FEATURES} features, got {f.size}")
        if not np.all(np.isfinite(f)) or np.any(f < 0.0):
            raise TaskError(f"orbit features must be finite and >= 0, got {f.tolist()}")
        self.features = f
        self.control_points = self._control_points()
        self._spline = PeriodicCubicSpline(self.control_points, self.period_s)

    def _control_points(self) -> np.ndarray:
        """(10, 2) control points (hip, knee) in rad, point k reached at t = k period / 10."""
        theta = 2.0 * math.pi * np.arange(N_FEATURES) / N_FEATURES
        unit = np.stack([np.sin(theta), np.sin(theta - self.phase_lag)], axis=1)
        return self.offset + self.features[:, None] * self.amplitude * unit

    def _leg_curve(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._spline(t_s)

    def leg_extremes(self) -> np.ndarray:
        return self._spline.extremes()


def make_task(kind: str, period_s: float = DEFAULT_PERIOD_S,
              amplitude: Sequence[float] = DEFAULT_AMPLITUDE_RAD,
              offset: Sequence[float] = DEFAULT_OFFSET_RAD,
              phase_lag: float = DEFAULT_PHASE_LAG_RAD,
              features: Sequence[float] = DEFAULT_FEATURES,
              limits: JointLimits | None = None) -> Task:
    """Build a task from the generator's parameters and check it against the joint ranges.

    Args:
        kind: ``trot`` or ``orbit``.
        period_s: cycle period (s).
        amplitude: (hip, knee) amplitudes (rad).
        offset: (hip, knee) centre angles (rad).
        phase_lag: knee phase behind the hip (rad).
        features: 10 radius scales, used by ``orbit`` only.
        limits: joint ranges to respect; the robot's hard stops if None.

    Returns:
        The task, inside the limits over its whole cycle.

    Raises:
        TaskError: on an unknown kind, a malformed parameter, or a task that leaves the limits.
    """
    if kind == "trot":
        task: Task = TrotTask(period_s, amplitude, offset, phase_lag)
    elif kind == "orbit":
        task = OrbitTask(features, period_s, amplitude, offset, phase_lag)
    else:
        raise TaskError(f"unknown task {kind!r}; choose one of {', '.join(TASK_KINDS)}")
    task.check_limits(limits if limits is not None else JointLimits())
    return task


def _check_period(period_s: float) -> float:
    if not (math.isfinite(period_s) and 0.0 < period_s <= MAX_PERIOD_S):
        raise TaskError(f"period must be in (0, {MAX_PERIOD_S:g}] s, got {period_s}")
    return float(period_s)


def _check_pair(values: Sequence[float], what: str, nonnegative: bool) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size != 2:
        raise TaskError(f"{what} needs 2 values [hip, knee] (rad), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise TaskError(f"{what} must be finite, got {arr.tolist()}")
    if nonnegative and np.any(arr < 0.0):
        raise TaskError(f"{what} must be >= 0, got {arr.tolist()}")
    return arr


__all__ = [
    "DEFAULT_AMPLITUDE_RAD", "DEFAULT_FEATURES", "DEFAULT_OFFSET_RAD", "DEFAULT_PERIOD_S",
    "DEFAULT_PHASE_LAG_RAD", "HIP_LIMITS_RAD", "JOINT_NAMES", "KNEE_LIMITS_RAD", "N_FEATURES",
    "TASK_KINDS", "Cycle", "JointLimits", "OrbitTask", "PeriodicCubicSpline", "Task", "TaskError",
    "TrotTask", "make_task",
]
