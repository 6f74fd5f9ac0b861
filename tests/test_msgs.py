"""The interface's messages and services: they import, have the documented fields and
constants, and survive a round trip through rclpy.serialization with every field set."""
from __future__ import annotations

import array
import importlib
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser.definition import (
    AbstractGenericString,
    AbstractNestedType,
    Array,
    BasicType,
    BoundedSequence,
    NamespacedType,
)

# Every message and service named in docs/interfaces.md, with the fields it must have at least.
MESSAGE_FIELDS = {
    "g2p_msgs/msg/QuadKinematics": ["header", "joint_names", "position", "velocity", "acceleration"],
    "g2p_msgs/msg/TendonState": ["header", "names", "tension", "command"],
    "g2p_msgs/msg/Activation": ["header", "activation", "mode", "trial"],
    "g2p_msgs/msg/MotorCommand": ["header", "voltage"],
    "g2p_msgs/msg/TrialResult": ["header", "trial", "kind", "start", "end", "rmse", "rmse_mean",
                                 "dataset_size", "train_loss", "train_seconds"],
    "sensor_msgs/msg/JointState": ["header", "name", "position", "velocity", "effort"],
    "trajectory_msgs/msg/JointTrajectory": ["header", "joint_names", "points"],
    "rosgraph_msgs/msg/Clock": ["clock"],
}
SERVICE_FIELDS = {
    "g2p_msgs/srv/Babble": (["duration", "seed"], ["success", "message", "samples", "train_loss"]),
    "g2p_msgs/srv/Refine": (["trials", "trial_duration"], ["success", "message", "rmse_mean", "results"]),
    "std_srvs/srv/Trigger": ([], ["success", "message"]),
}


def _load(name: str):
    pkg, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


def _sample(t, k: int):
    """A value of rosidl type ``t`` that differs from the default (seeded by ``k``)."""
    if isinstance(t, NamespacedType):
        cls = getattr(importlib.import_module(".".join(t.namespaces)), t.name)
        return _filled(cls(), k)
    if isinstance(t, AbstractNestedType):
        n = t.size if isinstance(t, Array) else min(3, t.maximum_size) if isinstance(t, BoundedSequence) else 3
        return [_sample(t.value_type, k + i) for i in range(n)]
    if isinstance(t, AbstractGenericString):
        return f"s{k}"
    name = t.typename
    if name == "boolean":
        return k % 2 == 0
    if name in ("float", "double"):
        return 0.5 + k
    if name == "octet":
        return bytes([k % 256])
    assert isinstance(t, BasicType)
    return (k % 100) + 1


def _filled(msg, k: int = 1):
    """``msg`` with every field set to a non-default value."""
    cls = type(msg)
    for i, (name, t) in enumerate(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True)):
        value = _sample(t, k + i)
        current = getattr(msg, name)
        if isinstance(current, np.ndarray):
            value = np.array(value, dtype=current.dtype)
        elif isinstance(current, array.array):
            value = array.array(current.typecode, value)
        setattr(msg, name, value)
    return msg


@pytest.mark.parametrize("name", sorted(MESSAGE_FIELDS))
def test_message_fields_and_round_trip(name):
    cls = _load(name)
    fields = cls.get_fields_and_field_types()
    missing = [f for f in MESSAGE_FIELDS[name] if f not in fields]
    assert not missing, f"{name} lacks the fields {missing} of docs/interfaces.md"
    msg = _filled(cls())
    assert msg != cls(), "the sample must differ from the default message"
    back = deserialize_message(serialize_message(msg), cls)
    assert back == msg


@pytest.mark.parametrize("name", sorted(SERVICE_FIELDS))
def test_service_fields_and_round_trip(name):
    srv = _load(name)
    request_fields, response_fields = SERVICE_FIELDS[name]
    for part, wanted in ((srv.Request, request_fields), (srv.Response, response_fields)):
        fields = part.get_fields_and_field_types()
        assert [f for f in wanted if f not in fields] == [], f"{name} {part.__name__}"
        msg = _filled(part())
        assert deserialize_message(serialize_message(msg), part) == msg


def test_activation_mode_constants():
    from g2p_msgs.msg import Activation

    assert (Activation.IDLE, Activation.BABBLE, Activation.REFINE, Activation.REPLAY) == (0, 1, 2, 3)


def test_field_types_of_docs_interfaces():
    from g2p_msgs.msg import Activation, MotorCommand, TrialResult
    from g2p_msgs.srv import Babble, Refine

    assert Activation.get_fields_and_field_types()["activation"] == "sequence<double>"
    assert Activation.get_fields_and_field_types()["mode"] == "uint8"
    assert Activation.get_fields_and_field_types()["trial"] == "uint32"
    assert MotorCommand.get_fields_and_field_types()["voltage"] == "sequence<double>"
    tr = TrialResult.get_fields_and_field_types()
    assert tr["start"] == tr["end"] == "builtin_interfaces/Time"
    assert tr["rmse"] == "sequence<double>" and tr["dataset_size"] == "uint32"
    assert Babble.Request.get_fields_and_field_types() == {"duration": "double", "seed": "uint32"}
    assert Refine.Response.get_fields_and_field_types()["results"] == "sequence<g2p_msgs/TrialResult>"


def test_round_trip_keeps_nan_and_large_values():
    from g2p_msgs.msg import TendonState

    msg = TendonState(names=["fl_m0"], tension=[math.nan], command=[1e300])
    back = deserialize_message(serialize_message(msg), TendonState)
    assert math.isnan(back.tension[0]) and back.command[0] == 1e300 and list(back.names) == ["fl_m0"]
