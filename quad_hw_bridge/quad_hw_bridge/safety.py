"""Safety pieces used on both sides of the link: voltage and slew limits, a command
watchdog, and the joint-range guard. Pure; times are seconds of a monotonic clock.

Going to zero (watchdog, e-stop, link loss, range trip) is immediate and bypasses the
slew limit: a tendon whose motor gets no current just goes slack, which is safe; a slow
ramp-down of a runaway command is not.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g2p_common.names import N_JOINTS, N_TENDONS


@dataclass(frozen=True)
class VoltageLimits:
    """Amplifier input limits.

    Attributes:
        max_abs_v: |voltage| never exceeds this (the amplifier's range is +-10 V).
        slew_v_per_s: largest change of one motor's voltage per second (inf: no limit).

    Raises:
        ValueError: on a non-positive or non-finite limit, or one above 10 V.
    """

    max_abs_v: float = 10.0
    slew_v_per_s: float = 2000.0

    def __post_init__(self) -> None:
        if not 0.0 < float(self.max_abs_v) <= 10.0:
            raise ValueError(f"max_abs_v must be in (0, 10] V (the amplifier's input range), got {self.max_abs_v}")
        if not float(self.slew_v_per_s) > 0.0:
            raise ValueError(f"slew_v_per_s must be > 0 V/s (use inf for no limit), got {self.slew_v_per_s}")


class VoltageLimiter:
    """Clamp to +-max and limit the rate of change of each motor's voltage.

    The change allowed between two outputs is ``slew_v_per_s * min(elapsed, max_dt_s)``, so
    a command after a long pause or after a stop still ramps instead of jumping.

    Args:
        limits: the limits.
        n: number of motors.
        max_dt_s: the longest interval credited to one step (about one control period).
    """

    def __init__(self, limits: VoltageLimits, n: int = N_TENDONS, max_dt_s: float = 0.01) -> None:
        self.limits = limits
        self.n = n
        self.max_dt_s = max_dt_s
        self.output = np.zeros(n)
        self._t_s: float | None = None
        self.clamped = 0  # commands in which at least one value hit the +-max clamp
        self.slewed = 0  # commands in which at least one value was slew-limited

    def zero(self, t_s: float | None = None) -> np.ndarray:
        """Go to zero at once (safety stop); the next command slews from zero."""
        self.output = np.zeros(self.n)
        self._t_s = t_s
        return self.output.copy()

    def apply(self, voltage: np.ndarray, t_s: float) -> np.ndarray:
        """Limit ``voltage`` (finite, n values) applied at time ``t_s``; return what to output."""
        lim = float(self.limits.max_abs_v)
        target = np.clip(voltage, -lim, lim)
        if np.any(target != voltage):
            self.clamped += 1
        if np.isfinite(self.limits.slew_v_per_s):
            elapsed = self.max_dt_s if self._t_s is None else min(max(0.0, t_s - self._t_s), self.max_dt_s)
            dv = float(self.limits.slew_v_per_s) * elapsed
            limited = np.clip(target, self.output - dv, self.output + dv)
            if np.any(limited != target):
                self.slewed += 1
            target = limited
        self.output = target
        self._t_s = t_s
        return target.copy()


class Watchdog:
    """Expires when ``feed`` was not called within ``timeout_s``.

    Raises:
        ValueError: on a non-positive timeout.
    """

    def __init__(self, timeout_s: float) -> None:
        if not float(timeout_s) > 0:
            raise ValueError(f"watchdog timeout must be > 0 s, got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self._last_s: float | None = None
        self.trips = 0
        self._expired = True

    def feed(self, t_s: float) -> None:
        self._last_s = t_s
        self._expired = False

    def check(self, t_s: float) -> bool:
        """True if expired at ``t_s``; counts each transition from fed to expired once."""
        if self._last_s is None:
            return True
        if not self._expired and t_s - self._last_s > self.timeout_s:
            self._expired = True
            self.trips += 1
        return self._expired

    def expire(self) -> None:
        """Expire now (e.g. the peer disconnected); not counted as a trip."""
        self._expired = True

    @property
    def expired(self) -> bool:
        return self._expired

    @property
    def last_fed_s(self) -> float | None:
        """When ``feed`` was last called (None: never)."""
        return self._last_s


@dataclass(frozen=True)
class JointRange:
    """Allowed joint angles for the DAQ side's range trip, rad, 8 x (low, high).

    The defaults are the hard stops plus a 0.15 rad margin: a joint past them means a
    broken tendon, a slipped encoder or a wrong calibration, and the motors stop.
    """

    low_rad: tuple[float, ...] = (-1.05, -0.2) * (N_JOINTS // 2)
    high_rad: tuple[float, ...] = (1.05, 1.95) * (N_JOINTS // 2)

    def __post_init__(self) -> None:
        if len(self.low_rad) != N_JOINTS or len(self.high_rad) != N_JOINTS:
            raise ValueError(f"joint range needs {N_JOINTS} low and {N_JOINTS} high values")
        if not all(lo < hi for lo, hi in zip(self.low_rad, self.high_rad, strict=True)):
            raise ValueError(f"every joint range needs low < high, got low {list(self.low_rad)}, "
                             f"high {list(self.high_rad)}")

    def violations(self, angle_rad: np.ndarray) -> np.ndarray:
        """Indices of the joints outside their range (NaN counts as outside)."""
        a = np.asarray(angle_rad, dtype=np.float64)
        bad = ~((a >= np.asarray(self.low_rad)) & (a <= np.asarray(self.high_rad)))
        return np.flatnonzero(bad)
