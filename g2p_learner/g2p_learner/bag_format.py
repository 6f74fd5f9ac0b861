"""The rosbag2 bag layout: ``metadata.yaml`` (version 9), QoS profiles, the info summary.

A bag is a folder holding ``metadata.yaml`` and one or more MCAP files. This module builds
and parses the metadata as rosbag2 (Jazzy) writes it, turns QoS profiles into the YAML that
goes both into ``metadata.yaml`` and into each MCAP channel's ``offered_qos_profiles``
metadata (``rosbags`` pairs the two by it), and prints the summary ``ros2 bag info`` prints.

QoS profiles are plain dicts here (keys as in rosbag2's YAML); the recorder node converts
rclpy profiles with :func:`qos_dict`. No rclpy import here.
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
TOP_KEY = "rosbag2_bagfile_information"
NS_PER_S = 1_000_000_000

# Enum values of rmw's QoS policies, as rclpy gives them, and their rosbag2 YAML names.
HISTORY_NAMES = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY_NAMES = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
DURABILITY_NAMES = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
LIVELINESS_NAMES = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}

class _Dumper(yaml.SafeDumper):
    """Plain YAML without anchors and aliases (rosbag2 writes none; shared dicts must not make them)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _dump(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, default_flow_style=False, sort_keys=False)


INFINITE_NS = 2**63 - 1
"""rmw's infinite duration, as rclpy reports it; rosbag2 writes it as 9223372036 s 854775807 ns."""


class MetadataError(ValueError):
    """A ``metadata.yaml`` that is not a rosbag2 bag's metadata."""


# --------------------------------------------------------------------------------- QoS
def _duration(ns: int) -> dict[str, int]:
    ns = max(0, int(ns))
    return {"sec": ns // NS_PER_S, "nsec": ns % NS_PER_S}


def qos_dict(history: int, depth: int, reliability: int, durability: int, deadline_ns: int = 0,
             lifespan_ns: int = 0, liveliness: int = 1, liveliness_lease_ns: int = 0,
             avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One QoS profile as rosbag2 v9 writes it (enum values as rmw numbers them).

    Args:
        history, reliability, durability, liveliness: rmw enum values (rclpy's policy ints).
        depth: history depth (0 when unknown, as for a remote publisher).
        deadline_ns, lifespan_ns, liveliness_lease_ns: durations in ns (0 = default,
            2**63-1 = infinite).
    """
    return {
        "history": HISTORY_NAMES.get(int(history), "unknown"),
        "depth": int(depth),
        "reliability": RELIABILITY_NAMES.get(int(reliability), "unknown"),
        "durability": DURABILITY_NAMES.get(int(durability), "unknown"),
        "deadline": _duration(deadline_ns),
        "lifespan": _duration(lifespan_ns),
        "liveliness": LIVELINESS_NAMES.get(int(liveliness), "unknown"),
        "liveliness_lease_duration": _duration(liveliness_lease_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def qos_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The profiles as the YAML string of an MCAP channel's ``offered_qos_profiles``."""
    return _dump([dict(p) for p in profiles])


def parse_qos_profiles(value: Any) -> list[dict[str, Any]]:
    """Offered QoS profiles from metadata: a list (version 9) or a YAML string (older)."""
    if value is None or value == "":
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise MetadataError(f"offered_qos_profiles is not valid YAML ({_yaml_problem(exc)})") from None
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(p, dict) for p in value):
        raise MetadataError("offered_qos_profiles must be a list of QoS profiles")
    return [dict(p) for p in value]


def _policy_name(value: Any, names: Mapping[int, str]) -> str:
    if isinstance(value, int):
        return names.get(value, "unknown")
    return str(value).lower()


def profile_policy(profile: Mapping[str, Any], key: str) -> str:
    """A policy of a profile by name (``reliable``, ``transient_local``...), whatever its encoding."""
    table = {"history": HISTORY_NAMES, "reliability": RELIABILITY_NAMES, "durability": DURABILITY_NAMES,
             "liveliness": LIVELINESS_NAMES}[key]
    return _policy_name(profile.get(key, "unknown"), table)


# ---------------------------------------------------------------------------- metadata
@dataclasses.dataclass
class TopicInfo:
    """One topic of a bag (``topic_metadata`` plus its message count)."""

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    type_description_hash: str = ""
    serialization_format: str = "cdr"
    message_count: int = 0


@dataclasses.dataclass
class FileInfo:
    """One storage file of a bag."""

    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


@dataclasses.dataclass
class BagMetadata:
    """What ``metadata.yaml`` says about a bag."""

    topics: list[TopicInfo] = dataclasses.field(default_factory=list)
    files: list[FileInfo] = dataclasses.field(default_factory=list)
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    storage_identifier: str = "mcap"
    version: int = METADATA_VERSION
    ros_distro: str = "jazzy"
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict[str, str] = dataclasses.field(default_factory=dict)

    @property
    def relative_file_paths(self) -> list[str]:
        return [f.path for f in self.files]

    def topic(self, name: str) -> TopicInfo | None:
        return next((t for t in self.topics if t.name == name), None)

    def to_dict(self) -> dict[str, Any]:
        """The metadata as rosbag2 v9 YAML maps."""
        return {TOP_KEY: {
            "version": METADATA_VERSION,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": int(self.duration_ns)},
            "starting_time": {"nanoseconds_since_epoch": int(self.starting_time_ns)},
            "message_count": int(self.message_count),
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [dict(p) for p in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash,
                },
                 "message_count": int(t.message_count)}
                for t in self.topics
            ],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": self.relative_file_paths,
            "files": [
                {"path": f.path,
                 "starting_time": {"nanoseconds_since_epoch": int(f.starting_time_ns)},
                 "duration": {"nanoseconds": int(f.duration_ns)},
                 "message_count": int(f.message_count)}
                for f in self.files
            ],
            "custom_data": {str(k): str(v) for k, v in self.custom_data.items()},
            "ros_distro": self.ros_distro,
        }}

    def to_yaml(self) -> str:
        return _dump(self.to_dict())


def _ns(value: Any, key: str, what: str) -> int:
    if isinstance(value, Mapping):
        value = value.get(key, 0)
    try:
        return int(value or 0)
    except (TypeError, ValueError):
        raise MetadataError(f"{what} is not a number of nanoseconds: {value!r}") from None


def metadata_from_dict(data: Any, source: str = METADATA_FILE) -> BagMetadata:
    """Parse rosbag2 metadata (versions 4 to 9).

    Raises:
        MetadataError: if the content is not a rosbag2 bag's metadata.
    """
    if not isinstance(data, Mapping) or not isinstance(data.get(TOP_KEY), Mapping):
        raise MetadataError(f"{source} is not a rosbag2 metadata file (no {TOP_KEY} key)")
    info = data[TOP_KEY]
    try:
        version = int(info.get("version", 0))
        topics = []
        for entry in info.get("topics_with_message_count") or []:
            tm = entry["topic_metadata"]
            topics.append(TopicInfo(
                name=str(tm["name"]), type=str(tm["type"]),
                offered_qos_profiles=parse_qos_profiles(tm.get("offered_qos_profiles")),
                type_description_hash=str(tm.get("type_description_hash") or ""),
                serialization_format=str(tm.get("serialization_format") or "cdr"),
                message_count=int(entry.get("message_count") or 0)))
        files = []
        for entry in info.get("files") or []:
            files.append(FileInfo(
                path=str(entry["path"]),
                starting_time_ns=_ns(entry.get("starting_time"), "nanoseconds_since_epoch", "file starting_time"),
                duration_ns=_ns(entry.get("duration"), "nanoseconds", "file duration"),
                message_count=int(entry.get("message_count") or 0)))
        if not files:
            files = [FileInfo(path=str(p)) for p in info.get("relative_file_paths") or []]
        custom = info.get("custom_data") or {}
        return BagMetadata(
            topics=topics, files=files,
            starting_time_ns=_ns(info.get("starting_time"), "nanoseconds_since_epoch", "starting_time"),
            duration_ns=_ns(info.get("duration"), "nanoseconds", "duration"),
            message_count=int(info.get("message_count") or 0),
            storage_identifier=str(info.get("storage_identifier") or ""),
            version=version,
            ros_distro=str(info.get("ros_distro") or ""),
            compression_format=str(info.get("compression_format") or ""),
            compression_mode=str(info.get("compression_mode") or ""),
            custom_data={str(k): str(v) for k, v in custom.items()} if isinstance(custom, Mapping) else {})
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        if isinstance(exc, MetadataError):
            raise
        raise MetadataError(f"{source}: malformed rosbag2 metadata ({type(exc).__name__}: {exc})") from None


def read_metadata(folder: Path) -> BagMetadata:
    """Read ``folder/metadata.yaml``.

    Raises:
        FileNotFoundError: if the file is missing.
        MetadataError: if it is not rosbag2 metadata.
    """
    path = Path(folder) / METADATA_FILE
    text = path.read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MetadataError(f"{path} is not valid YAML ({_yaml_problem(exc)})") from None
    return metadata_from_dict(data, str(path))


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: what and where."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or " ".join(str(exc).split())
    return f"{problem} at line {mark.line + 1}" if mark is not None else problem


def write_metadata(folder: Path, meta: BagMetadata) -> None:
    """Write ``folder/metadata.yaml`` atomically (a reader never sees half a file)."""
    path = Path(folder) / METADATA_FILE
    tmp = path.with_name(f".{METADATA_FILE}.tmp")
    tmp.write_text(meta.to_yaml())
    tmp.replace(path)


# -------------------------------------------------------------------------------- info
def format_size(n_bytes: int) -> str:
    """Bytes as ``ros2 bag info`` prints them (B, KiB, MiB, ...)."""
    size = float(n_bytes)
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    i = 0
    while size >= 1024 and i < len(units) - 1:
        size /= 1024
        i += 1
    return f"{size:.0f} {units[i]}" if i == 0 else f"{size:.1f} {units[i]}"


def _fmt_seconds(ns: int) -> str:
    ns = int(ns)
    sign = "-" if ns < 0 else ""
    ns = abs(ns)
    return f"{sign}{ns // NS_PER_S}.{ns % NS_PER_S:09d}"


def _fmt_time_point(ns: int) -> str:
    t = time.localtime(int(ns) // NS_PER_S)
    day = f"{t.tm_mday:2d}"
    return f"{time.strftime('%b', t)} {day} {t.tm_year} {time.strftime('%H:%M:%S', t)}.{int(ns) % NS_PER_S:09d} " \
           f"({_fmt_seconds(ns)})"


def format_info(meta: BagMetadata, bag_size_bytes: int) -> str:
    """The summary ``ros2 bag info`` (Jazzy) prints for a bag."""
    indent = " " * 19
    lines = [""]
    files = meta.relative_file_paths
    lines.append("Files:             " + (files[0] if files else ""))
    lines.extend(indent + f for f in files[1:])
    lines.append(f"Bag size:          {format_size(bag_size_bytes)}")
    lines.append(f"Storage id:        {meta.storage_identifier}")
    lines.append(f"ROS Distro:        {meta.ros_distro or 'unknown'}")
    lines.append(f"Duration:          {_fmt_seconds(meta.duration_ns)}s")
    lines.append(f"Start:             {_fmt_time_point(meta.starting_time_ns)}")
    lines.append(f"End:               {_fmt_time_point(meta.starting_time_ns + meta.duration_ns)}")
    lines.append(f"Messages:          {meta.message_count}")
    topic_lines = [f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
                   f"Serialization Format: {t.serialization_format}" for t in meta.topics]
    lines.append("Topic information: " + (topic_lines[0] if topic_lines else ""))
    lines.extend(indent + t for t in topic_lines[1:])
    lines.append("Service:           0")
    lines.append("Service information: ")
    return "\n".join(lines) + "\n"


def topics_summary(topics: Iterable[TopicInfo]) -> dict[str, int]:
    """Message count by topic name."""
    return {t.name: t.message_count for t in topics}
