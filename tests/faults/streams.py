"""Garbage the fault tests send, and small helpers over the real nodes' parameter services."""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters

SEED = 38
"""Seed of every random choice of the suite (kill points, orders)."""

GARBAGE_KINDS = ("nan", "inf", "wrong_length", "stale")
"""Bad streams sent on every input topic: values NaN, values inf, one value short, a stamp 1 s old."""


def garbage_values(kind: str, good: Iterable[float]) -> list[float]:
    """The values of a message of ``kind`` in place of ``good`` (``stale`` keeps the values)."""
    good = [float(v) for v in good]
    if kind == "nan":
        return [math.nan] * len(good)
    if kind == "inf":
        return [math.inf] * len(good)
    if kind == "wrong_length":
        return good[:-1]
    if kind == "stale":
        return good
    raise ValueError(f"unknown garbage kind {kind!r}")


def garbage_stamp_ns(kind: str, now_ns: int) -> int:
    """A ``stale`` message is stamped 1 s in the past; the others now."""
    return now_ns - 1_000_000_000 if kind == "stale" else now_ns


def finite(values: Iterable[float]) -> bool:
    return bool(np.all(np.isfinite(np.asarray(list(values), dtype=float))))


def _value(value: Any) -> ParameterValue:
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    if isinstance(value, list | tuple):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(v) for v in value])
    raise TypeError(f"no parameter type for {value!r}")


def set_param(tn, node: str, name: str, value: Any, timeout_s: float = 20.0) -> tuple[bool, str]:
    """``ros2 param set NODE NAME VALUE`` over the node's service; (successful, reason)."""
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=_value(value))])
    res = tn.call(SetParameters, f"{node}/set_parameters", req, timeout_s=timeout_s)
    return res.results[0].successful, res.results[0].reason


def answers(tn, node: str, name: str = "use_sim_time", timeout_s: float = 20.0, attempt_s: float = 5.0) -> bool:
    """True if the node answers a parameter get within the timeout.

    The get is tried again, with a new client, every ``attempt_s``: after a node was killed and
    started again under the same name, a long-lived participant's first request to it can go
    unanswered for good (Fast DDS: ros2/ros2#502; a new process's request is answered at once),
    which says nothing about whether the node answers.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        try:
            res = tn.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=[name]),
                          timeout_s=max(0.5, min(attempt_s, left)))
            return len(res.values) == 1
        except TimeoutError:
            if left <= attempt_s:
                return False


BAD_PARAMETERS: dict[str, list[tuple[str, Any]]] = {
    "/tension_controller": [("kp_v_per_n", math.nan), ("kp_v_per_n", -1.0), ("watchdog_timeout", 0.0),
                            ("watchdog_timeout", math.inf), ("max_voltage_v", math.nan)],
    "/sim_driver": [("mass_scale", -1.0), ("mass_scale", math.nan), ("motor_strength", [1.0] * 11),
                    ("command_delay", -1.0), ("watchdog_timeout", 0.0)],
    "/hw_bridge": [("max_voltage", math.nan), ("slew_rate", -1.0), ("silence_timeout", 0.0)],
    "/learner": [("trial_duration", -1.0), ("trial_duration", math.nan), ("babbling.high", 2.0),
                 ("seed", "seven")],
}
"""Run-time parameter values every node must refuse, with a reason."""


def refuse_bad_parameters(tn, node: str, check: Callable[[str, bool, str], bool]) -> None:
    """Set each bad value of ``node``; ``check(what, held, detail)`` records that each was refused."""
    for name, value in BAD_PARAMETERS[node]:
        try:
            ok, reason = set_param(tn, node, name, value)
        except TimeoutError as exc:
            check(f"{name}={value!r}", False, f"no answer: {exc}")
            continue
        # Refused for its value, not because the node has no such parameter.
        refused = not ok and bool(reason) and "undeclared" not in reason.lower()
        check(f"{name}={value!r}", refused, f"successful={ok}, reason={reason!r}")
