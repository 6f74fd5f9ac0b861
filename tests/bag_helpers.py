"""Helpers of the bag tests: exact CDR bytes, and reading bags with the two outside readers.

CDR bytes for pure tests come from ``rosbags``' serializer (an encoder independent of ours);
``rclpy.serialization.serialize_message`` of this rclpy appends stray bytes that strict
readers reject, while what the middleware sends on the wire is exact.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from g2p_learner import msg_defs

G2P_TYPES = ("g2p_msgs/msg/Activation", "g2p_msgs/msg/TendonState", "g2p_msgs/msg/MotorCommand",
             "g2p_msgs/msg/QuadKinematics", "g2p_msgs/msg/TrialResult")


def typestore():
    """rosbags' Jazzy type store plus the project's messages (from their installed definitions)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    for t in G2P_TYPES:
        ts.register(get_types_from_msg(msg_defs.message_definition(t), t))
    return ts


_TS = None


def _ts():
    global _TS
    if _TS is None:
        _TS = typestore()
    return _TS


def header(ts, stamp_ns: int, frame: str = ""):
    T = ts.types
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=frame)


def joint_state_cdr(i: int) -> bytes:
    """Exact CDR of a JointState whose stamp is i ms and whose positions are i."""
    ts = _ts()
    msg = ts.types["sensor_msgs/msg/JointState"](
        header=header(ts, i * 1_000_000), name=[f"j{k}" for k in range(8)],
        position=np.full(8, float(i)), velocity=np.zeros(8), effort=np.zeros(8))
    return bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def activation_cdr(i: int) -> bytes:
    """Exact CDR of an Activation of trial i."""
    ts = _ts()
    msg = ts.types["g2p_msgs/msg/Activation"](header=header(ts, i * 1_000_000), activation=np.full(12, 0.5),
                                              mode=1, trial=i)
    return bytes(ts.serialize_cdr(msg, "g2p_msgs/msg/Activation"))


def read_rosbags(folder: Path) -> tuple[dict[str, list[Any]], dict[str, int], dict[str, str]]:
    """Every message decoded by rosbags: by topic; plus rosbags' per-topic counts and types."""
    ts = typestore()
    out: dict[str, list[Any]] = defaultdict(list)
    with Reader(folder) as reader:
        for conn in reader.connections:
            if conn.msgtype not in ts.types:
                ts.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn, _t, raw in reader.messages():
            out[conn.topic].append(ts.deserialize_cdr(raw, conn.msgtype))
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    return dict(out), counts, types


def read_mcap(path: Path) -> dict[str, list[tuple[str, Any]]]:
    """Every message decoded by mcap + mcap-ros2-support: by topic, (schema name, decoded)."""
    out: dict[str, list[tuple[str, Any]]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            out[channel.topic].append((schema.name, decoded))
    return dict(out)


def raw_message_count(path: Path) -> int:
    """Complete message records of an MCAP file, read as a stream up to where it stops."""
    n = 0
    try:
        for rec in StreamReader(str(path), validate_crcs=True).records:
            if isinstance(rec, Message):
                n += 1
    except Exception:  # the stream reader raises at a cut or a corrupt record: count what came before
        pass
    return n
