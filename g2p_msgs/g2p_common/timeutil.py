"""Conversions between ROS time stamps and seconds or nanoseconds."""
from __future__ import annotations

from builtin_interfaces.msg import Time

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_to_s(stamp: Time) -> float:
    return stamp_to_ns(stamp) / NS_PER_S


def ns_to_stamp(ns: int) -> Time:
    ns = int(ns)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def s_to_stamp(t_s: float) -> Time:
    return ns_to_stamp(round(t_s * NS_PER_S))
