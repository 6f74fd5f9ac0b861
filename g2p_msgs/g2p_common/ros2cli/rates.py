"""Receive-rate statistics of ``ros2 topic hz`` (pure: no rclpy).

Arrival times go in as integer nanoseconds of whatever clock the caller uses (wall time, or
simulation time with ``--use-sim-time``). As in ros2cli, a report is due once per second of
that clock, over the intervals of the last ``window_size`` messages, and a clock that jumps
back starts the statistics again.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

NS_PER_S = 1_000_000_000
DEFAULT_WINDOW_SIZE = 10000


@dataclass(frozen=True)
class RateReport:
    rate_hz: float
    min_s: float
    max_s: float
    std_dev_s: float
    window: int

    def format(self) -> str:
        """The text ``ros2 topic hz`` prints for one report."""
        return (
            f"average rate: {self.rate_hz:.3f}\n"
            f"\tmin: {self.min_s:.3f}s max: {self.max_s:.3f}s std dev: {self.std_dev_s:.5f}s "
            f"window: {self.window}"
        )


class RateMeter:
    """Intervals between arrivals, and a report at most once per second of the clock.

    Args:
        window_size: number of most recent intervals the statistics use (> 0).
    """

    def __init__(self, window_size: int = DEFAULT_WINDOW_SIZE) -> None:
        if window_size <= 0:
            raise ValueError("window_size must be a positive integer")
        self._intervals: deque[int] = deque(maxlen=window_size)
        self._last_ns: int | None = None
        self._last_report_ns: int | None = None

    def add(self, t_ns: int) -> bool:
        """Record one arrival at ``t_ns``; return True if the clock went back (counters reset)."""
        if self._last_ns is None or t_ns < self._last_ns:
            reset = self._last_ns is not None
            self._intervals.clear()
            self._last_ns = t_ns
            self._last_report_ns = None
            return reset
        self._intervals.append(t_ns - self._last_ns)
        self._last_ns = t_ns
        return False

    def report(self) -> RateReport | None:
        """The statistics, if a second of the clock passed since the last report; else None.

        The first call with data only starts the one-second period, as ros2cli does.
        """
        if not self._intervals or self._last_ns is None:
            return None
        if self._last_report_ns is None:
            self._last_report_ns = self._last_ns
            return None
        if self._last_ns < self._last_report_ns + NS_PER_S:
            return None
        n = len(self._intervals)
        mean = sum(self._intervals) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in self._intervals) / n)
        self._last_report_ns = self._last_ns
        return RateReport(
            rate_hz=NS_PER_S / mean if mean > 0 else 0.0,
            min_s=min(self._intervals) / NS_PER_S,
            max_s=max(self._intervals) / NS_PER_S,
            std_dev_s=std / NS_PER_S,
            window=n,
        )
