"""Turn one published cycle of a task back into a periodic sampler of (q, q', q'').

Pure module (numpy only): the learner imports :class:`CycleSampler` to follow the task it
receives on ``/trajectory/cycle`` (a ``trajectory_msgs/JointTrajectory``), without knowing
how the task was made:

    from g2p_common.cycle import CycleSampler, arrays_from_msg
    sampler = CycleSampler.from_msg(msg)            # or from_msg_arrays(times, q, qd, qdd)
    q, qd, qdd = sampler.sample(t_s)                # any t_s; periodic with sampler.period_s

What the generator publishes (and this module expects): joint_names in the joint order (g2p_common.names)
(other orders are reordered, missing or extra names refused); points with positions,
velocities and accelerations (8 each) at time_from_start t_k = k * period / n, k = 0..n-1, so
the first point is at 0 and the last at period - period / n. The period is not a field of the
message: it is inferred from the equal spacing (n times the step), or given explicitly.
``header.frame_id`` carries the task kind (``trot`` or ``orbit``).

Between points the sampler uses quintic Hermite interpolation: each segment matches position,
velocity and acceleration at both ends, so the result is C2, passes exactly through every
point, wraps from the last point to the first at t = period, and has an error of order h^6.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from g2p_common.names import JOINT_NAMES, N_JOINTS

_SPACING_TOL_S = 2e-6  # time_from_start is quantised to 1 ns; allow a little more


class CycleError(ValueError):
    """A cycle's arrays are malformed: wrong shapes, non-finite values, bad times."""


@dataclass(frozen=True)
class CycleArrays:
    """The numbers of one cycle message: times (n,), q, qd, qdd (n, 8), and the task kind."""

    times_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    kind: str = ""


def arrays_from_msg(msg: Any) -> CycleArrays:
    """Read a ``trajectory_msgs/JointTrajectory`` cycle into arrays in the joint order (g2p_common.names).

    Args:
        msg: the message (any object with the JointTrajectory fields).

    Returns:
        The cycle's arrays.

    Raises:
        CycleError: if joint names do not match the eight joints of g2p_common.names, or a point lacks
            positions, velocities or accelerations of the right length.
    """
    names = list(msg.joint_names)
    if sorted(names) != sorted(JOINT_NAMES) or len(names) != N_JOINTS:
        raise CycleError(
            f"cycle joint_names must be the 8 joints {', '.join(JOINT_NAMES)}; got {names}"
        )
    order = [names.index(j) for j in JOINT_NAMES]
    n = len(msg.points)
    if n < 2:
        raise CycleError(f"a cycle needs at least 2 points, got {n}")
    times = np.empty(n)
    fields = {"positions": np.empty((n, N_JOINTS)), "velocities": np.empty((n, N_JOINTS)),
              "accelerations": np.empty((n, N_JOINTS))}
    for i, point in enumerate(msg.points):
        d = point.time_from_start
        times[i] = int(d.sec) + int(d.nanosec) * 1e-9
        for field, arr in fields.items():
            values = np.asarray(getattr(point, field), dtype=np.float64)
            if values.size != N_JOINTS:
                raise CycleError(f"cycle point {i}: {field} has {values.size} values, expected {N_JOINTS}")
            arr[i] = values[order]
    return CycleArrays(times, fields["positions"], fields["velocities"], fields["accelerations"],
                       str(getattr(msg.header, "frame_id", "")))


class CycleSampler:
    """Periodic C2 interpolation of a sampled cycle (quintic Hermite between points).

    Args:
        times_s: (n,) strictly increasing sample times, the first 0, the last < period_s.
        q, qd, qdd: (n, c) positions, velocities and accelerations at those times.
        period_s: the period (s), > times_s[-1].
        kind: the task kind, if known.

    Raises:
        CycleError: on malformed arrays or times.
    """

    def __init__(self, times_s: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                 period_s: float, kind: str = "") -> None:
        t = np.asarray(times_s, dtype=np.float64).reshape(-1)
        arrays = [np.asarray(a, dtype=np.float64) for a in (q, qd, qdd)]
        n = t.size
        if n < 2:
            raise CycleError(f"a cycle needs at least 2 points, got {n}")
        for name, a in zip(("q", "qd", "qdd"), arrays, strict=True):
            if a.ndim != 2 or a.shape[0] != n:
                raise CycleError(f"{name} must be ({n}, channels), got shape {a.shape}")
            if a.shape[1] != arrays[0].shape[1]:
                raise CycleError(f"q, qd and qdd must have the same channels, got {[x.shape for x in arrays]}")
            if not np.all(np.isfinite(a)):
                raise CycleError(f"{name} holds NaN or infinite values")
        if not (np.all(np.isfinite(t)) and np.isfinite(period_s)):
            raise CycleError("cycle times and period must be finite")
        if abs(t[0]) > _SPACING_TOL_S:
            raise CycleError(f"a cycle must start at t = 0, got {t[0]} s")
        if np.any(np.diff(t) <= 0.0):
            raise CycleError("cycle times must be strictly increasing")
        if not period_s > t[-1]:
            raise CycleError(f"period {period_s} s must exceed the last point's time {t[-1]} s")
        self.period_s = float(period_s)
        self.kind = kind
        self.times_s = t - t[0]
        self.n = n
        self.channels = arrays[0].shape[1]
        self._coef, self._h = self._segments(*arrays)
        # For one time at a time (the learner samples twice per control tick): the knot times as
        # floats for bisect, and per segment the rows of the three Horner schemes of sample()
        # stacked level by level (position, velocity, acceleration), their constant factors applied.
        c0, c1, c2, c3, c4, c5 = self._coef
        self._knots = self.times_s.tolist()
        self._horner = [np.ascontiguousarray(np.stack(rows, axis=1)) for rows in (
            (c4, 4.0 * c4, 12.0 * c4),  # innermost: + (s, 5 s, 20 s) * c5
            (c3, 3.0 * c3, 6.0 * c3),
            (c2, 2.0 * c2, 2.0 * c2),  # the acceleration's last level
            (c1, c1),  # the velocity's last level
            (c0,),
        )]  # each (n, rows, c)
        self._c5 = c5

    @classmethod
    def from_msg_arrays(cls, times_s: Sequence[float] | np.ndarray, q: np.ndarray, qd: np.ndarray,
                        qdd: np.ndarray, period_s: float | None = None, kind: str = "") -> CycleSampler:
        """Build a sampler from a cycle's arrays, inferring the period from equal spacing.

        Args:
            times_s: (n,) point times (time_from_start, s).
            q, qd, qdd: (n, c) arrays.
            period_s: the period; if None, n times the (equal) spacing of ``times_s``.
            kind: the task kind, if known.

        Raises:
            CycleError: on malformed arrays, or unequal spacing when ``period_s`` is None.
        """
        t = np.asarray(times_s, dtype=np.float64).reshape(-1)
        if period_s is None:
            if t.size < 2:
                raise CycleError(f"a cycle needs at least 2 points, got {t.size}")
            steps = np.diff(t)
            step = (t[-1] - t[0]) / (t.size - 1)
            if not np.all(np.abs(steps - step) <= _SPACING_TOL_S):
                raise CycleError(
                    "cycle points are not equally spaced, so the period cannot be inferred; pass period_s"
                )
            period_s = step * t.size
        return cls(t, q, qd, qdd, float(period_s), kind)

    @classmethod
    def from_msg(cls, msg: Any, period_s: float | None = None) -> CycleSampler:
        """Build a sampler from a received ``/trajectory/cycle`` message (see :func:`arrays_from_msg`)."""
        a = arrays_from_msg(msg)
        return cls.from_msg_arrays(a.times_s, a.q, a.qd, a.qdd, period_s, a.kind)

    def _segments(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Quintic coefficients (6, n, c) in s = (t - t_k) / h_k, and the segment lengths h (n,)."""
        ends = np.append(self.times_s[1:], self.period_s)
        h = (ends - self.times_s)[:, None]
        p0, v0, a0 = q, qd * h, qdd * h * h
        # The end of segment k is point k+1 (point 0 for the last), scaled by segment k's h.
        p1 = np.roll(q, -1, axis=0)
        v1 = np.roll(qd, -1, axis=0) * h
        a1 = np.roll(qdd, -1, axis=0) * h * h
        d = p1 - p0
        coef = np.stack([
            p0,
            v0,
            0.5 * a0,
            10.0 * d - 6.0 * v0 - 4.0 * v1 - 0.5 * (3.0 * a0 - a1),
            -15.0 * d + 8.0 * v0 + 7.0 * v1 + 0.5 * (3.0 * a0 - 2.0 * a1),
            6.0 * d - 3.0 * v0 - 3.0 * v1 - 0.5 * (a0 - a1),
        ])
        return coef, h[:, 0]

    def sample(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at time(s) ``t_s`` (any real value; wrapped into the period).

        Returns:
            Three arrays of shape (c,) for a scalar time, (m, c) for m times.

        Raises:
            CycleError: if a time is NaN or infinite.
        """
        if isinstance(t_s, (float, int, np.floating, np.integer)):
            return self._sample_one(float(t_s))
        t = np.asarray(t_s, dtype=np.float64)
        scalar = t.ndim == 0
        t = t.reshape(-1)
        if not np.all(np.isfinite(t)):
            raise CycleError("sample times must be finite")
        phase = np.mod(t, self.period_s)
        k = np.clip(np.searchsorted(self.times_s, phase, side="right") - 1, 0, self.n - 1)
        h = self._h[k][:, None]
        s = (phase - self.times_s[k])[:, None] / h
        c0, c1, c2, c3, c4, c5 = (self._coef[i, k] for i in range(6))
        pos = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        vel = (c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))) / h
        acc = (2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))) / (h * h)
        if scalar:
            return pos[0], vel[0], acc[0]
        return pos, vel, acc

    def _sample_one(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample` for one time, by the same operations on (c,) rows instead of (1, c) arrays
        (so the same values, to the bit), without the array set-up that dominates for one time."""
        if not math.isfinite(t_s):
            raise CycleError("sample times must be finite")
        phase = np.mod(t_s, self.period_s)
        k = min(max(bisect.bisect_right(self._knots, phase) - 1, 0), self.n - 1)
        h = self._h[k]
        s = (phase - self.times_s[k]) / h
        l4, l3, l2, l1, l0 = (level[k] for level in self._horner)
        # The three polynomials of sample() evaluated together, each element by the same
        # operations in the same order: (c4 + s c5, 4 c4 + (5 s) c5, 12 c4 + (20 s) c5), then
        # (c3, 3 c3, 6 c3) + s * that, and so on.
        inner = l4 + np.array([[s], [s * 5.0], [s * 20.0]]) * self._c5[k]
        inner = l3 + s * inner
        inner = l2 + s * inner
        acc = inner[2] / (h * h)
        inner = l1 + s * inner[:2]
        vel = inner[1] / h
        pos = l0[0] + s * inner[0]
        return pos, vel, acc
