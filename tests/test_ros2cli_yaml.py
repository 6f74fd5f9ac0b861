"""Fallback ros2: YAML -> message filling, message -> YAML, and type names (pure, no rclpy.init)."""
from __future__ import annotations

import array
import math

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Header, String, UInt8MultiArray
from trajectory_msgs.msg import JointTrajectory

from g2p_common.ros2cli.errors import CliError
from g2p_common.ros2cli.fill import FieldError, build_message, fill_message
from g2p_common.ros2cli.interfaces import constants_of, load_message, load_service, type_name
from g2p_common.ros2cli.to_yaml import message_to_dict, message_to_yaml
from g2p_msgs.msg import Activation, TrialResult
from g2p_msgs.srv import Babble, Refine

# --- types ---------------------------------------------------------------------------------


def test_type_names_full_and_short_forms():
    assert load_message("g2p_msgs/msg/Activation") is Activation
    assert load_message("g2p_msgs/Activation") is Activation
    assert load_service("g2p_msgs/srv/Babble") is Babble
    assert load_service("g2p_msgs/Babble") is Babble
    assert type_name(Babble.Request) == "g2p_msgs/srv/Babble_Request"
    assert type_name(JointState) == "sensor_msgs/msg/JointState"


@pytest.mark.parametrize(("loader", "name", "expected"), [
    (load_message, "g2p_msgs", "expected pkg/msg/Type or pkg/Type"),
    (load_message, "a/b/c/d", "expected pkg/msg/Type"),
    (load_message, "no_such_pkg/msg/X", "no interface package no_such_pkg.msg"),
    (load_message, "std_msgs/msg/Strin", "std_msgs/msg has no Strin (it has: Bool"),
    (load_service, "g2p_msgs/srv/Babl", "has no Babl (it has: Babble, Refine)"),
    (load_service, "std_msgs/msg/String", "is not a service"),
])
def test_bad_type_names_say_why(loader, name, expected):
    with pytest.raises(CliError) as err:
        loader(name)
    assert expected in str(err.value)
    assert str(err.value).startswith(("The passed", "The passed type"))


def test_constants_of_a_message():
    assert constants_of(Activation) == {"IDLE": 0, "BABBLE": 1, "REFINE": 2, "REPLAY": 3}
    assert constants_of(String) == {}


# --- YAML -> message -----------------------------------------------------------------------


def test_nested_fields_arrays_and_int_to_float():
    msg = Activation()
    setters = fill_message(msg, yaml.safe_load(
        "{header: {frame_id: base, stamp: {sec: 3, nanosec: 5}}, activation: [0, 0.5, 1], mode: 2, trial: 7}"))
    assert setters == []
    assert msg.header.frame_id == "base" and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 5)
    assert isinstance(msg.activation, array.array) and list(msg.activation) == [0.0, 0.5, 1.0]
    assert all(isinstance(v, float) for v in msg.activation)
    assert msg.mode == Activation.REFINE and msg.trial == 7
    request = Babble.Request()
    fill_message(request, {"duration": 10, "seed": 3})
    assert isinstance(request.duration, float) and request.duration == 10.0


def test_unset_fields_keep_their_defaults():
    msg = Activation(trial=4)
    fill_message(msg, {"mode": 1})
    assert msg.trial == 4 and msg.mode == 1 and list(msg.activation) == []


def test_numpy_backed_fixed_array():
    msg = CameraInfo()
    fill_message(msg, {"k": [1, 0, 2, 0, 1, 3, 0, 0, 1]})
    assert isinstance(msg.k, np.ndarray) and msg.k.dtype == np.float64
    assert list(msg.k) == [1.0, 0.0, 2.0, 0.0, 1.0, 3.0, 0.0, 0.0, 1.0]


def test_sequences_of_messages_and_strings():
    response = Refine.Response()
    fill_message(response, {"success": True, "rmse_mean": [0.2, 0.1],
                            "results": [{"trial": 1, "kind": "trot", "rmse": [0.2] * 8},
                                        {"trial": 2, "start": {"sec": 4}}]})
    assert [r.trial for r in response.results] == [1, 2]
    assert isinstance(response.results[0], TrialResult) and list(response.results[0].rmse) == [0.2] * 8
    assert response.results[1].start.sec == 4 and response.results[1].kind == ""
    traj = JointTrajectory()
    fill_message(traj, {"joint_names": ["fl_hip", "fl_knee"],
                        "points": [{"positions": [0.1, 0.2], "time_from_start": {"sec": 1}}]})
    assert list(traj.joint_names) == ["fl_hip", "fl_knee"]
    assert list(traj.points[0].positions) == [0.1, 0.2] and traj.points[0].time_from_start.sec == 1


def test_byte_sequences():
    msg = UInt8MultiArray()
    fill_message(msg, {"data": [0, 255, 7]})
    assert list(msg.data) == [0, 255, 7]
    with pytest.raises(FieldError, match=r"data\[1\]' \(uint8\) cannot take 256: out of the range \[0, 255\]"):
        fill_message(UInt8MultiArray(), {"data": [0, 256]})


def test_constants_by_value_and_by_name():
    msg = Activation()
    fill_message(msg, {"mode": Activation.REPLAY})
    assert msg.mode == 3
    notes: list[str] = []
    fill_message(msg, {"mode": "BABBLE"}, notes=notes)
    assert msg.mode == Activation.BABBLE
    assert len(notes) == 1 and "Activation.BABBLE" in notes[0] and "takes only the number" in notes[0]
    with pytest.raises(FieldError) as err:
        fill_message(Activation(), {"mode": "BABLE"})
    assert "field 'mode' (uint8) cannot take 'BABLE'" in str(err.value)
    assert "IDLE=0, BABBLE=1, REFINE=2, REPLAY=3" in str(err.value)


def test_header_auto_and_time_now_are_stamped_by_the_setters():
    msg = Activation()
    setters = fill_message(msg, {"header": "auto"}, expand_header_auto=True)
    assert len(setters) == 1
    setters[0](Time(sec=12, nanosec=34))
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 34)
    result = TrialResult()
    setters = fill_message(result, {"start": "now", "header": {"stamp": "now", "frame_id": "x"}}, expand_time_now=True)
    assert len(setters) == 2
    for set_stamp in setters:
        set_stamp(Time(sec=5))
    assert result.start.sec == 5 and result.header.stamp.sec == 5 and result.header.frame_id == "x"
    with pytest.raises(FieldError, match="takes a mapping of its fields"):
        fill_message(Activation(), {"header": "auto"})  # not expanded: as ros2cli without the option


@pytest.mark.parametrize(("msg", "values", "expected"), [
    (Babble.Request(), {"durations": 1},
     "'Babble_Request' object has no attribute 'durations'; the fields of g2p_msgs/srv/Babble_Request are: "
     "duration, seed"),
    (Activation(), {"header": {"frame": "x"}}, "'Header' object has no attribute 'frame' (at 'header')"),
    (Babble.Request(), {"duration": "ten"},
     "field 'duration' (float64) cannot take 'ten': could not convert string to float: 'ten'"),
    (Babble.Request(), {"duration": [1.0]}, "field 'duration' (float64) cannot take [1.0]: expected a number"),
    (Babble.Request(), {"seed": -1}, "field 'seed' (uint32) cannot take -1: out of the range [0, 4294967295]"),
    (Babble.Request(), {"seed": 1.5}, "field 'seed' (uint32) cannot take 1.5: not an integer"),
    (Babble.Request(), {"seed": True}, "a boolean is not an integer"),
    (Activation(), {"activation": 0.5}, "field 'activation' (float64[]) takes a list, not 0.5"),
    (Activation(), {"activation": [0.5, "x"]}, "field 'activation[1]' (float64) cannot take 'x'"),
    (CameraInfo(), {"k": [1.0, 2.0]}, "field 'k' (float64[9]) takes exactly 9 values, got 2"),
    (Activation(), {"header": 5}, "field 'header' (std_msgs/msg/Header) takes a mapping of its fields"),
    (Refine.Response(), {"success": "yes"}, "field 'success' (bool) cannot take 'yes': expected true or false"),
    (Refine.Response(), {"results": [{"trial": 1}, {"trail": 2}]},
     "'TrialResult' object has no attribute 'trail' (at 'results[1]')"),
    (Header(), {"frame_id": {"a": 1}}, "field 'frame_id' (string) cannot take {'a': 1}: expected a string"),
    (Activation(), 5, "Value '5' is expected to be a dictionary but is a int"),
])
def test_wrong_field_or_type_is_a_clear_error(msg, values, expected):
    with pytest.raises(FieldError) as err:
        fill_message(msg, values)
    assert expected in str(err.value)


def test_float32_range_checked():
    from std_msgs.msg import Float32

    with pytest.raises(FieldError, match="out of the range of float32"):
        fill_message(Float32(), {"data": 1e39})
    msg = Float32()
    fill_message(msg, {"data": math.inf})
    assert msg.data == math.inf


def test_build_message_from_command_line_text():
    msg, setters, notes = build_message(Babble.Request, "{duration: 2, seed: 7}")
    assert (msg.duration, msg.seed, setters, notes) == (2.0, 7, [], [])
    msg, _, _ = build_message(Babble.Request, "")
    assert msg == Babble.Request()
    with pytest.raises(CliError, match=r"^Failed to populate field: 'Babble_Request' object has no attribute"):
        build_message(Babble.Request, "{durations: 1}")
    with pytest.raises(CliError, match=r"^The passed value is not valid YAML \(expected ',' or '\]'"):
        build_message(Babble.Request, "{duration: [1}")
    with pytest.raises(CliError, match="needs to be a dictionary in YAML format"):
        build_message(Babble.Request, "[1, 2]")


# --- message -> YAML -----------------------------------------------------------------------


def test_yaml_output_like_topic_echo():
    msg = JointState(name=["fl_hip", "fl_knee"], position=[0.5, -0.25])
    msg.header.stamp.sec = 3
    assert message_to_yaml(msg) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 3\n"
        "    nanosec: 0\n"
        "  frame_id: ''\n"
        "name:\n"
        "- fl_hip\n"
        "- fl_knee\n"
        "position:\n"
        "- 0.5\n"
        "- -0.25\n"
        "velocity: []\n"
        "effort: []\n"
    )
    assert message_to_yaml(String(data="hello")) == "data: hello\n"


def test_yaml_numpy_arrays_become_lists_and_nan_is_yaml():
    msg = CameraInfo()
    msg.k[0] = 2.0
    msg.d = [math.nan]
    d = message_to_dict(msg)
    assert d["k"] == [2.0] + [0.0] * 8 and all(type(v) is float for v in d["k"])
    assert "d:\n- .nan\n" in message_to_yaml(msg)


def test_yaml_truncation_and_descriptions():
    msg = Activation(activation=[0.25] * 5)
    text = message_to_yaml(msg, truncate_length=2)
    assert "activation:\n- 0.25\n- 0.25\n- '...'\n" in text
    assert "activation: '<sequence type: double, length: 5>'" in message_to_yaml(msg, no_arr=True)
    assert "frame_id: '<string length: <3>>'" in message_to_yaml(Header(frame_id="abc"), no_str=True)
    assert "k: '<array type: double[9]>'" in message_to_yaml(CameraInfo(), no_arr=True)
    assert message_to_yaml(Babble.Request(duration=1.5), flow_style=True) == "{duration: 1.5, seed: 0}\n"


def test_yaml_round_trips_through_fill():
    original = Refine.Response(success=True, message="2 trials", rmse_mean=[0.3, 0.2])
    original.results = [TrialResult(trial=1, kind="trot", rmse=[0.1] * 8), TrialResult(trial=2)]
    original.results[1].end.sec = 9
    again = Refine.Response()
    fill_message(again, yaml.safe_load(message_to_yaml(original)))
    assert again == original
