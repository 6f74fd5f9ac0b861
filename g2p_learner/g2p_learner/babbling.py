"""Motor babbling as in G2P: random activations, each held for a random duration.

Every motor draws its activation independently and uniformly from ``[low, high]`` (0..1 by
default) and holds it for a random time drawn from the hold distribution; then it draws
again. The schedule lives on the robot's clock: :meth:`BabbleSchedule.activation` is asked
for the activation at a time (seconds since the babbling started), and switch times are
drawn from the schedule's own generator, not from the times it is asked at, so the same
seed gives the same activations at the same tick times on any machine.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HOLD_DISTRIBUTIONS = ("uniform", "exponential")


@dataclass(frozen=True)
class BabbleConfig:
    """Settings of the babbling schedule.

    Attributes:
        low: smallest activation drawn (fraction of maximal tension, >= 0).
        high: largest activation drawn (<= 1, > low).
        hold: hold-time distribution: ``uniform`` in [hold_min_s, hold_max_s], or
            ``exponential`` with mean hold_mean_s, clipped to [hold_min_s, hold_max_s].
        hold_min_s: shortest hold (s, > 0).
        hold_max_s: longest hold (s, >= hold_min_s).
        hold_mean_s: mean of the exponential hold (s, > 0); unused for ``uniform``.
    """

    low: float = 0.0
    high: float = 1.0
    hold: str = "uniform"
    hold_min_s: float = 0.05
    hold_max_s: float = 0.5
    hold_mean_s: float = 0.2
    scale: tuple[float, ...] = ()

    def ranges(self, n_motors: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-motor (low, high): [low, high] times the motor's scale (scales repeat per leg)."""
        scale = np.ones(n_motors) if not self.scale else np.resize(np.asarray(self.scale, float), n_motors)
        return self.low * scale, self.high * scale

    def validate(self) -> None:
        """Raise ValueError with the reason if the settings make no sense."""
        if not 0.0 <= self.low < self.high <= 1.0:
            raise ValueError(f"babble range must satisfy 0 <= low < high <= 1, got [{self.low}, {self.high}]")
        if self.scale and not all(0.0 < s and self.high * s <= 1.0 for s in self.scale):
            raise ValueError(f"babble scales must be > 0 and keep high * scale <= 1, got {self.scale}")
        if self.hold not in HOLD_DISTRIBUTIONS:
            raise ValueError(f"babble hold distribution must be one of {HOLD_DISTRIBUTIONS}, got {self.hold!r}")
        if not 0.0 < self.hold_min_s <= self.hold_max_s:
            raise ValueError(
                f"babble holds must satisfy 0 < hold_min_s <= hold_max_s, got {self.hold_min_s}, {self.hold_max_s}")
        if not self.hold_mean_s > 0.0:
            raise ValueError(f"babble hold_mean_s must be > 0, got {self.hold_mean_s}")


class BabbleSchedule:
    """Piecewise-constant random activations for ``n_motors`` motors.

    Args:
        n_motors: number of motors (12 for the quadruped).
        config: range and hold distribution.
        seed: seed of the schedule's own random generator.

    Raises:
        ValueError: if the configuration is invalid.
    """

    def __init__(self, n_motors: int, config: BabbleConfig, seed: int) -> None:
        config.validate()
        self.n_motors = int(n_motors)
        self.config = config
        # One generator per motor, so that each motor's sequence of (value, hold) depends on the
        # seed alone, not on when (or how often) the schedule is asked.
        self._rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(self.n_motors)]
        self._low, self._high = config.ranges(self.n_motors)
        self._value = np.array([self._draw_value(r, m) for m, r in enumerate(self._rngs)])
        self._next_switch_s = np.array([self._draw_hold(r) for r in self._rngs])
        self._last_t_s = 0.0

    def _draw_value(self, rng: np.random.Generator, m: int) -> float:
        return float(rng.uniform(self._low[m], self._high[m]))

    def _draw_hold(self, rng: np.random.Generator) -> float:
        c = self.config
        if c.hold == "uniform":
            return float(rng.uniform(c.hold_min_s, c.hold_max_s))
        return float(np.clip(rng.exponential(c.hold_mean_s), c.hold_min_s, c.hold_max_s))

    def activation(self, t_s: float) -> np.ndarray:
        """The activations at ``t_s`` seconds after the start of babbling.

        Args:
            t_s: time since the start (s); calls must not go back in time.

        Returns:
            a new array of ``n_motors`` activations in [low, high].

        Raises:
            ValueError: if ``t_s`` is earlier than a previous call's time.
        """
        if t_s < self._last_t_s:
            raise ValueError(f"babble time went back from {self._last_t_s} s to {t_s} s")
        self._last_t_s = t_s
        for m in np.flatnonzero(self._next_switch_s <= t_s):
            rng = self._rngs[m]
            while self._next_switch_s[m] <= t_s:
                self._value[m] = self._draw_value(rng, m)
                self._next_switch_s[m] += self._draw_hold(rng)
        return self._value.copy()
