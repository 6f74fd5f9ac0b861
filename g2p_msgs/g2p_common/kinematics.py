"""Causal estimates of joint velocity and acceleration from measured angles.

The same estimator serves the simulated driver, the hardware bridge and the learner, so
that a quantised encoder angle turns into q' and q'' the same way on either backend.
Each derivative is a backward difference passed through a first-order low-pass filter.
"""
from __future__ import annotations

import math

import numpy as np


class CausalDifferentiator:
    """Estimate (q, q', q'') online from samples of q taken every ``dt_s`` seconds.

    Args:
        n: number of channels (joints).
        dt_s: sample period in seconds (> 0).
        cutoff_hz: corner frequency of the low-pass filter applied to each derivative
            (> 0, below the Nyquist frequency 1 / (2 dt_s)).

    Raises:
        ValueError: on a non-positive period or a cutoff outside (0, Nyquist).
    """

    def __init__(self, n: int, dt_s: float, cutoff_hz: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        nyquist = 0.5 / dt_s
        if not 0 < cutoff_hz < nyquist:
            raise ValueError(f"cutoff_hz must be in (0, {nyquist:g}) for dt_s={dt_s}, got {cutoff_hz}")
        self.n = n
        self.dt_s = dt_s
        self.cutoff_hz = cutoff_hz
        # Discrete first-order low-pass: y += alpha (x - y), alpha from the exact pole.
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
        self.reset()

    def reset(self, q: np.ndarray | None = None) -> None:
        """Forget the history; the next sample starts at rest (or at ``q`` if given)."""
        self._q = None if q is None else np.asarray(q, dtype=np.float64).copy()
        self._v = np.zeros(self.n)
        self._a = np.zeros(self.n)

    def update(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feed one sample; return copies of (q, q', q'')."""
        q = np.asarray(q, dtype=np.float64)
        if self._q is None:
            self._q = q.copy()
            return q.copy(), self._v.copy(), self._a.copy()
        v_raw = (q - self._q) / self.dt_s
        v_new = self._v + self._alpha * (v_raw - self._v)
        a_raw = (v_new - self._v) / self.dt_s
        self._a = self._a + self._alpha * (a_raw - self._a)
        self._v = v_new
        self._q = q.copy()
        return q.copy(), self._v.copy(), self._a.copy()
