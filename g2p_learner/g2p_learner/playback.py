"""Timing of a bag's playback: when each message is due, and the bag time at any moment.

The replay publishes a message recorded at log time ``t`` at wall time
``wall_start + (t - bag_start) / rate``, so the original spacing is kept, scaled by ``rate``
(2.0 plays twice as fast). ``/clock`` carries the bag time of the moment,
``bag_start + (wall - wall_start) * rate``, held inside the bag's time range. The QoS a topic
is played with is derived from the profiles its publishers offered when it was recorded.

No rclpy import here.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

from g2p_learner import bag_format

NS_PER_S = 1_000_000_000


@dataclasses.dataclass(frozen=True)
class PlaybackClock:
    """Maps bag time (ns) to wall time (s, monotonic) and back, at a rate.

    Args:
        bag_start_ns: the bag time that plays at ``wall_start_s``.
        wall_start_s: the monotonic wall time at which playback starts.
        rate: playback speed factor (> 0).
        bag_end_ns: last bag time; :meth:`bag_time_ns` never goes past it.

    Raises:
        ValueError: for a rate that is not a positive finite number.
    """

    bag_start_ns: int
    wall_start_s: float
    rate: float = 1.0
    bag_end_ns: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a positive number, got {self.rate}")

    def due_wall_s(self, log_time_ns: int) -> float:
        """Wall time at which a message logged at ``log_time_ns`` is published."""
        return self.wall_start_s + (log_time_ns - self.bag_start_ns) / NS_PER_S / self.rate

    def bag_time_ns(self, wall_s: float) -> int:
        """Bag time at wall time ``wall_s`` (held at the start before it, at the end after)."""
        t = self.bag_start_ns + round(max(0.0, wall_s - self.wall_start_s) * self.rate * NS_PER_S)
        if self.bag_end_ns is not None:
            t = min(t, self.bag_end_ns)
        return t


@dataclasses.dataclass(frozen=True)
class PlayQos:
    """The QoS a topic is published with on playback (policy names as in rosbag2 metadata)."""

    reliability: str
    durability: str
    depth: int


def play_qos(profiles: Sequence[Mapping[str, Any]], default_depth: int = 100) -> PlayQos:
    """QoS for playing a topic, from the profiles its publishers offered.

    Reliable if every recorded publisher was reliable, transient local (latched) if every one
    was; the depth is the recorded one where known, else 1 for latched topics and
    ``default_depth`` for streams (remote publishers do not reveal their depth).
    """
    if not profiles:
        return PlayQos("reliable", "volatile", default_depth)
    reliable = all(bag_format.profile_policy(p, "reliability") == "reliable" for p in profiles)
    latched = all(bag_format.profile_policy(p, "durability") == "transient_local" for p in profiles)
    depths = [int(p.get("depth") or 0) for p in profiles]
    depth = max(depths) if all(d > 0 for d in depths) else (1 if latched else default_depth)
    return PlayQos("reliable" if reliable else "best_effort", "transient_local" if latched else "volatile", depth)


def select_topics(available: Sequence[str], wanted: Sequence[str]) -> tuple[list[str], list[str]]:
    """The topics to play and the wanted ones missing from the bag.

    Args:
        available: topics in the bag.
        wanted: topics asked for; empty means all.
    """
    if not wanted:
        return list(available), []
    have = set(available)
    return [t for t in available if t in set(wanted)], [t for t in wanted if t not in have]
