"""Pure tests of the bag layout: message definitions, QoS YAML, metadata, info text, playback timing."""
from __future__ import annotations

import math

import pytest
import yaml
from mcap_ros2._dynamic import generate_dynamic
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_types_from_msg

from g2p_learner import bag_format, msg_defs, playback

GRAPH_MESSAGE_TYPES = (
    "sensor_msgs/msg/JointState", "g2p_msgs/msg/TendonState", "g2p_msgs/msg/Activation",
    "g2p_msgs/msg/MotorCommand", "trajectory_msgs/msg/JointTrajectory", "g2p_msgs/msg/QuadKinematics",
    "g2p_msgs/msg/TrialResult", "rosgraph_msgs/msg/Clock", "rcl_interfaces/msg/ParameterEvent",
)


@pytest.mark.parametrize("type_name", GRAPH_MESSAGE_TYPES)
def test_definitions_parse_in_both_outside_readers(type_name):
    text = msg_defs.message_definition(type_name)
    assert generate_dynamic(type_name, text)[type_name] is not None  # mcap-ros2-support
    parsed = get_types_from_msg(text, type_name)                       # rosbags
    assert type_name in parsed
    sections = text.split(msg_defs.SEPARATOR + "\n")
    deps = [s.splitlines()[0] for s in sections[1:]]
    assert all(d.startswith("MSG: ") for d in deps)
    assert deps == sorted(set(deps)), "dependencies must appear once each, sorted"
    # Every dependency rosbags found is in the text, in the pkg/Type form.
    for dep in parsed:
        if dep != type_name:
            pkg, _, name = dep.split("/")
            assert f"MSG: {pkg}/{name}" in deps


def test_definition_keeps_constants_and_nested_dependencies():
    text = msg_defs.message_definition("g2p_msgs/msg/Activation")
    assert "uint8 REPLAY=3" in text
    assert "MSG: std_msgs/Header" in text and "MSG: builtin_interfaces/Time" in text
    traj = msg_defs.message_definition("trajectory_msgs/JointTrajectory")  # short form accepted
    assert "MSG: trajectory_msgs/JointTrajectoryPoint" in traj and "MSG: builtin_interfaces/Duration" in traj


def test_field_types_resolve_header_and_same_package_names():
    text = "Header header\nPoint[3] pts\nstring<=5 s\nfloat64[<=4] f\ngeometry_msgs/msg/Pose p\nint32 X=1\n# Foo f\n"
    assert msg_defs.field_types("my_pkg", text) == [
        "std_msgs/msg/Header", "my_pkg/msg/Point", "geometry_msgs/msg/Pose"]


def test_unknown_types_give_a_clear_error():
    with pytest.raises(msg_defs.UnknownTypeError, match="not installed"):
        msg_defs.import_message_type("no_such_pkg/msg/Thing")
    with pytest.raises(msg_defs.UnknownTypeError, match="has no message"):
        msg_defs.import_message_type("sensor_msgs/msg/NoSuchThing")
    with pytest.raises(msg_defs.UnknownTypeError, match="not a message type name"):
        msg_defs.normalize_type("std_srvs/srv/Trigger")
    with pytest.raises(msg_defs.UnknownTypeError):
        msg_defs.message_definition("no_such_pkg/msg/Thing")
    assert msg_defs.type_description_hash("no_such_pkg/msg/Thing") == ""


def test_type_hash_is_the_one_rosidl_generated():
    h = msg_defs.type_description_hash("g2p_msgs/msg/Activation")
    assert h.startswith("RIHS01_") and len(h) == 7 + 64
    assert msg_defs.type_description_hash("sensor_msgs/msg/JointState") != h


def test_qos_yaml_is_what_rosbags_parses_and_pairs():
    reliable = bag_format.qos_dict(history=1, depth=10, reliability=1, durability=2)
    latched = bag_format.qos_dict(history=3, depth=0, reliability=1, durability=1,
                                  deadline_ns=bag_format.INFINITE_NS, lifespan_ns=bag_format.INFINITE_NS)
    assert latched["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert reliable["reliability"] == "reliable" and latched["durability"] == "transient_local"
    text = bag_format.qos_yaml([reliable, latched])
    assert "&" not in text and "*" not in text, "no YAML anchors/aliases"
    # rosbags compares the channel's YAML string with metadata.yaml's list: they must agree.
    assert parse_qos(text) == parse_qos([reliable, latched])
    assert bag_format.parse_qos_profiles(text) == [reliable, latched]
    assert bag_format.profile_policy({"reliability": 2}, "reliability") == "best_effort"


def test_metadata_round_trip_and_older_versions():
    q = [bag_format.qos_dict(1, 10, 1, 2)]
    meta = bag_format.BagMetadata(
        topics=[bag_format.TopicInfo("/a", "std_msgs/msg/String", q, "RIHS01_x", message_count=3)],
        files=[bag_format.FileInfo("b_0.mcap", 5, 10, 3)], starting_time_ns=5, duration_ns=10, message_count=3,
        custom_data={"k": "v"})
    data = yaml.safe_load(meta.to_yaml())
    info = data["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["b_0.mcap"]
    assert info["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"] == q
    back = bag_format.metadata_from_dict(data)
    assert back == meta
    # Version 5-8 style: offered_qos_profiles as a YAML string, no type hash.
    info["version"] = 5
    tm = info["topics_with_message_count"][0]["topic_metadata"]
    tm["offered_qos_profiles"] = bag_format.qos_yaml(q)
    del tm["type_description_hash"]
    old = bag_format.metadata_from_dict(data)
    assert old.topics[0].offered_qos_profiles == q and old.topics[0].type_description_hash == ""


@pytest.mark.parametrize("bad", [None, [], {"other": 1}, {"rosbag2_bagfile_information": {
    "topics_with_message_count": [{"no_topic_metadata": 1}]}}])
def test_metadata_that_is_not_rosbag2_is_refused(bad):
    with pytest.raises(bag_format.MetadataError):
        bag_format.metadata_from_dict(bad)


def test_info_text_has_rosbag2s_layout():
    meta = bag_format.BagMetadata(
        topics=[bag_format.TopicInfo("/a", "std_msgs/msg/String", message_count=2),
                bag_format.TopicInfo("/b", "std_msgs/msg/Int32", message_count=1)],
        files=[bag_format.FileInfo("x_0.mcap")], starting_time_ns=1_500_000_000, duration_ns=2_000_000_001,
        message_count=3)
    lines = bag_format.format_info(meta, 2048).splitlines()
    assert lines[0] == ""
    assert lines[1] == "Files:             x_0.mcap"
    assert lines[2] == "Bag size:          2.0 KiB"
    assert lines[5] == "Duration:          2.000000001s"
    assert lines[6].startswith("Start:             ") and lines[6].endswith("(1.500000000)")
    assert lines[8] == "Messages:          3"
    assert lines[9] == "Topic information: Topic: /a | Type: std_msgs/msg/String | Count: 2 | Serialization Format: cdr"
    assert lines[10] == " " * 19 + "Topic: /b | Type: std_msgs/msg/Int32 | Count: 1 | Serialization Format: cdr"
    assert bag_format.format_size(100) == "100 B"


def test_playback_clock_scales_and_holds_the_range():
    clock = playback.PlaybackClock(bag_start_ns=10_000_000_000, wall_start_s=100.0, rate=2.0,
                                   bag_end_ns=12_000_000_000)
    assert clock.due_wall_s(10_000_000_000) == 100.0
    assert math.isclose(clock.due_wall_s(11_000_000_000), 100.5)
    assert clock.bag_time_ns(99.0) == 10_000_000_000          # before start: held at start
    assert clock.bag_time_ns(100.25) == 10_500_000_000
    assert clock.bag_time_ns(200.0) == 12_000_000_000          # after the end: held at the end
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            playback.PlaybackClock(0, 0.0, bad)


def test_play_qos_follows_the_recorded_publishers():
    rel = bag_format.qos_dict(3, 0, 1, 2)
    best = bag_format.qos_dict(3, 0, 2, 2)
    latched = bag_format.qos_dict(3, 0, 1, 1)
    assert playback.play_qos([rel]) == playback.PlayQos("reliable", "volatile", 100)
    assert playback.play_qos([rel, best]).reliability == "best_effort"
    assert playback.play_qos([latched]) == playback.PlayQos("reliable", "transient_local", 1)
    assert playback.play_qos([bag_format.qos_dict(1, 7, 1, 2)]).depth == 7
    assert playback.play_qos([]) == playback.PlayQos("reliable", "volatile", 100)
    assert playback.select_topics(["/a", "/b"], []) == (["/a", "/b"], [])
    assert playback.select_topics(["/a", "/b"], ["/b", "/c"]) == (["/b"], ["/c"])
