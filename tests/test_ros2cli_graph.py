"""Fallback ros2 against a real node over DDS: run, service call, topics, parameters, sim time.

The node is tests/ros2cli_demo_node.py, registered in a throw-away ament prefix as
``g2p_cli_demo cli_demo`` so that ``ros2 run`` finds it through the ament index.
"""
from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
import yaml
from conftest import wait_for
from ros2cli_support import DEMO_EXECUTABLE, DEMO_PACKAGE, demo_prefix, fallback_cmd, ros2

pytestmark = pytest.mark.ros

CALL_TIMEOUT_S = 60.0


@pytest.fixture
def demo_env(tmp_path: Path) -> dict[str, str]:
    return demo_prefix(tmp_path / "prefix")


def start_demo(procs, demo_env, *ros_args: str):
    """``ros2 run g2p_cli_demo cli_demo --ros-args -r __node:=demo ...``."""
    return procs.start(
        fallback_cmd("run", DEMO_PACKAGE, DEMO_EXECUTABLE, "--ros-args", "-r", "__node:=demo", *ros_args),
        name="demo", env={**demo_env, "G2P_ROS2_FALLBACK": "1"})


def wait_listed(what: list[str], line: str, timeout_s: float = 30.0) -> str:
    """Repeat ``ros2 <what>`` until ``line`` is one of its output lines; return the output."""
    last = {"out": ""}

    def listed() -> bool:
        result = ros2(*what, timeout_s=CALL_TIMEOUT_S)
        last["out"] = result.stdout + result.stderr
        return line in result.stdout.splitlines()

    wait_for(listed, timeout_s, f"'{line}' in `ros2 {' '.join(what)}` (last output: {last['out']!r})")
    return last["out"]


def call(*args: str) -> tuple[int, str, str]:
    result = ros2(*args, timeout_s=CALL_TIMEOUT_S)
    assert "Traceback" not in result.stderr, result.stderr
    return result.returncode, result.stdout, result.stderr


def without_wait_line(out: str) -> str:
    """A service call's output without the discovery line (printed only if not yet discovered)."""
    prefix = "waiting for service to become available...\n"
    return out[len(prefix):] if out.startswith(prefix) else out


def test_node_started_with_ros2_run_answers_ros2_service_call(procs, demo_env):
    demo = start_demo(procs, demo_env, "-p", "gain:=2.5")
    # ros2 run replaced itself with the node: the started PID is the node's.
    wait_for(lambda: "ros2cli_demo_node.py" in Path(f"/proc/{demo.pid}/cmdline").read_text(), 30,
             "ros2 run to exec the demo node")
    wait_listed(["node", "list"], "/demo")
    out = wait_listed(["service", "list", "-t"], "/demo/babble [g2p_msgs/srv/Babble]")
    assert "/demo/trigger [std_srvs/srv/Trigger]" in out.splitlines()

    rc, out, _ = call("service", "call", "/demo/babble", "g2p_msgs/srv/Babble", "{duration: 2, seed: 7}")
    assert rc == 0
    assert without_wait_line(out) == (
        "requester: making request: g2p_msgs.srv.Babble_Request(duration=2.0, seed=7)\n\n"
        "response:\n"
        "g2p_msgs.srv.Babble_Response(success=True, message='babbled 2.0 s with seed 7', samples=200, "
        "train_loss=0.25)\n\n"
    )
    rc, out, _ = call("service", "call", "/demo/trigger", "std_srvs/Trigger")  # the short type form
    assert rc == 0 and "std_srvs.srv.Trigger_Response(success=True, message='triggered 1')" in out
    rc, out, _ = call("service", "call", "/demo/refine", "g2p_msgs/srv/Refine", "trials: 2")
    assert rc == 0 and out.count("g2p_msgs.msg.TrialResult(") == 2 and "rmse_mean=[0.1, 0.05]" in out

    # A bad request is refused before anything is sent, the real CLI's way, without a traceback.
    rc, out, err = call("service", "call", "/demo/babble", "g2p_msgs/srv/Babble", "{duration: 1, sead: 2}")
    assert rc != 0 and out == ""
    assert err.startswith("Failed to populate field: 'Babble_Request' object has no attribute 'sead'")
    rc, _, err = call("service", "call", "/demo/babble", "g2p_msgs/srv/Babble", "{duration: fast}")
    assert rc != 0 and "Failed to populate field: field 'duration' (float64) cannot take 'fast'" in err
    rc, out, _ = call("service", "call", "/demo/trigger", "std_srvs/srv/Trigger")
    assert "message='triggered 2'" in out  # the refused calls never reached the node
    rc, _, err = call("service", "call", "/demo/trigger", "std_srvs/srv/Empty")
    assert rc == 1 and "The service /demo/trigger is of type std_srvs/srv/Trigger, not std_srvs/srv/Empty" in err


def test_topic_list_echo_pub_hz(procs, demo_env):
    start_demo(procs, demo_env, "-p", "gain:=2.0")
    out = wait_listed(["topic", "list", "-t"], "/demo/activation [g2p_msgs/msg/Activation]")
    assert "/demo/latched [std_msgs/msg/String]" in out.splitlines()

    rc, out, _ = call("topic", "echo", "/demo/activation", "--once")
    assert rc == 0 and out.endswith("\n---\n")
    doc = yaml.safe_load(out[: -len("---\n")])
    assert list(doc) == ["header", "activation", "mode", "trial"]
    assert doc["activation"] == [1.0] * 12 and doc["mode"] == 1 and doc["trial"] >= 1
    assert set(doc["header"]["stamp"]) == {"sec", "nanosec"}

    # Latched (transient local) topic: echo asks for what the publisher offers and gets the sample.
    rc, out, _ = call("topic", "echo", "/demo/latched", "std_msgs/msg/String", "--once")
    assert (rc, out) == (0, "data: cycle ready\n---\n")
    rc, out, _ = call("topic", "echo", "/demo/activation", "--once", "--field", "activation", "--no-arr")
    assert rc == 0 and out.startswith("array('d', [1.0,")

    # pub --once waits for the node's subscription, publishes, and the node got it.
    volts = "{voltage: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12.5]}"
    rc, out, _ = call("topic", "pub", "--once", "/demo/command", "g2p_msgs/msg/MotorCommand", volts)
    assert rc == 0 and "publisher: beginning loop\npublishing #1: g2p_msgs.msg.MotorCommand(" in out
    rc, out, _ = call("service", "call", "/demo/last_command", "std_srvs/srv/Trigger")
    reported = yaml.safe_load(out.split("message='", 1)[1].rsplit("')", 1)[0])
    assert reported["voltage"] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.5]

    assert reported["commands"] == 1
    rc, out, _ = call("topic", "pub", "-r", "20", "--times", "4", "/demo/command", "g2p_msgs/msg/MotorCommand",
                      "{voltage: [0.5]}")
    assert rc == 0 and out.count("publishing #") == 4 and "publishing #4: " in out
    rc, out, _ = call("service", "call", "/demo/last_command", "std_srvs/srv/Trigger")
    reported = yaml.safe_load(out.split("message='", 1)[1].rsplit("')", 1)[0])
    assert reported["commands"] == 5 and reported["voltage"] == [0.5]

    rc, _, err = call("topic", "pub", "--once", "/demo/command", "g2p_msgs/msg/MotorCommand", "{volts: [1]}")
    assert rc != 0 and "Failed to populate field: 'MotorCommand' object has no attribute 'volts'" in err
    rc, _, err = call("topic", "echo", "/no/such/topic", "--once", "--spin-time", "1")
    assert rc != 0 and err.startswith("Could not determine the type for the passed topic")

    # hz: rate blocks until interrupted; the demo publishes every 50 ms.
    hz = procs.start(fallback_cmd("topic", "hz", "/demo/activation"), name="hz")
    wait_for(lambda: procs.output(hz).count("average rate:") >= 2, 60, "two hz reports")
    assert procs.stop(hz) == 0
    text = procs.output(hz)
    first = text[text.index("average rate:"):].splitlines()
    rate = float(first[0].split(":")[1])
    assert 5.0 < rate < 40.0, text  # nominal 20 Hz; loose, the machine is shared
    assert first[1].startswith("\tmin: ") and " std dev: " in first[1] and " window: " in first[1]


def test_param_get_and_set(procs, demo_env):
    start_demo(procs, demo_env, "-p", "gain:=2.5")
    wait_listed(["node", "list"], "/demo")
    assert call("param", "get", "/demo", "gain") == (0, "Double value is: 2.5\n", "")
    assert call("param", "set", "/demo", "gain", "3.0") == (0, "Set parameter successful\n", "")
    assert call("param", "get", "demo", "gain", "--hide-type") == (0, "3.0\n", "")  # relative name
    rc, out, err = call("param", "set", "/demo", "gain", "-1.0")
    assert (rc, out, err) == (1, "", "Setting parameter failed: gain must be > 0, got -1.0\n")
    rc, out, err = call("param", "set", "/demo", "seed", "4")
    assert (rc, err) == (1, "Setting parameter failed: Trying to set a read-only parameter: seed.\n")
    assert call("param", "get", "/demo", "weights")[1] == "Double values are: array('d', [1.0, 1.0])\n"
    assert call("param", "set", "/demo", "weights", "[0.5, 2.0]")[:2] == (0, "Set parameter successful\n")
    assert call("param", "get", "/demo", "weights")[1] == "Double values are: array('d', [0.5, 2.0])\n"
    rc, _, err = call("param", "get", "/nobody", "gain", "--timeout", "1")
    assert (rc, err) == (1, "Node not found\n")


def test_sim_time_graph(procs, demo_env):
    # The demo runs on simulation time and publishes /clock at 2x wall speed; its activation
    # timer follows /clock, so it publishes every 50 ms of simulation time.
    start_demo(procs, demo_env, "-p", "use_sim_time:=true", "-p", "publish_clock:=true", "-p", "clock_speed:=2.0")
    wait_listed(["topic", "list"], "/clock")
    rc, out, _ = call("topic", "echo", "/clock", "--once")
    assert rc == 0 and set(yaml.safe_load(out.split("---")[0])["clock"]) == {"sec", "nanosec"}
    assert call("param", "get", "/demo", "use_sim_time")[1] == "Boolean value is: True\n"

    # `stamp: now` with -s stamps in simulation time (it started at 0), not wall time.
    rc, out, _ = call("topic", "pub", "-s", "--once", "/demo/stamped", "std_msgs/msg/Header",
                      "{stamp: now, frame_id: cli}")
    assert rc == 0
    rc, out, _ = call("service", "call", "/demo/last_command", "std_srvs/srv/Trigger")
    reported = yaml.safe_load(out.split("message='", 1)[1].rsplit("')", 1)[0])
    assert 0 < reported["stamp_ns"] <= reported["now_ns"] < 1e12  # under 1000 s: simulation time

    # hz -s measures in simulation time: 20 Hz whatever the wall rate.
    hz = procs.start(fallback_cmd("topic", "hz", "-s", "/demo/activation"), name="hz_sim")
    wait_for(lambda: procs.output(hz).count("average rate:") >= 2, 60, "two hz reports")
    procs.stop(hz)
    text = procs.output(hz)
    rates = [float(line.split(":")[1]) for line in text.splitlines() if line.startswith("average rate:")]
    assert all(15.0 < r < 25.0 for r in rates), text


def test_interrupted_commands_stop_cleanly(procs, demo_env):
    start_demo(procs, demo_env)
    echo = procs.start(fallback_cmd("topic", "echo", "/demo/activation"), name="echo")
    wait_for(lambda: procs.output(echo).count("---") >= 3, 60, "echo output")
    echo.send_signal(signal.SIGTERM)
    assert echo.wait(30) == 128 + signal.SIGTERM
    waiting = procs.start(fallback_cmd("service", "call", "/nobody/here", "std_srvs/srv/Trigger"), name="call")
    wait_for(lambda: "waiting for service to become available..." in procs.output(waiting), 60, "waiting line")
    time.sleep(0.5)
    assert procs.stop(waiting) == 0
    assert "Traceback" not in procs.output(waiting) + procs.output(echo)

    # Repeated calls at a rate, until interrupted.
    repeat = procs.start(fallback_cmd("service", "call", "-r", "10", "/demo/trigger", "std_srvs/srv/Trigger"),
                         name="call_rate")
    wait_for(lambda: procs.output(repeat).count("response:") >= 3, 60, "three responses")
    assert procs.stop(repeat) == 0
    assert "message='triggered 3'" in procs.output(repeat)

    # The server shuts down while the call is pending: an error, not a wait forever.
    rc, out, err = call("service", "call", "/demo/quit", "std_srvs/srv/Trigger")
    assert rc == 1 and "response:" not in out
    assert "The server of /demo/quit went away before answering" in err



def test_with_the_project_trajectory_generator(procs):
    """The project's own node, started and driven only through the fallback, by the names of docs/interfaces.md."""
    procs.start(fallback_cmd("run", "trajectory_gen", "trajectory_generator"), name="trajectory_generator",
                env={"G2P_ROS2_FALLBACK": "1"})
    rc, out, _ = call("topic", "echo", "/trajectory/cycle", "--once")
    assert rc == 0, out
    cycle = yaml.safe_load(out[: -len("---\n")])
    assert cycle["joint_names"] == ["fl_hip", "fl_knee", "fr_hip", "fr_knee", "hl_hip", "hl_knee", "hr_hip", "hr_knee"]
    # Sequences are cut after 128 elements with '...', as ros2cli's echo does.
    assert len(cycle["points"]) == 129 and cycle["points"][-1] == "..."
    assert len(cycle["points"][0]["positions"]) == 8
    wait_listed(["topic", "list", "-t"], "/trajectory/cycle [trajectory_msgs/msg/JointTrajectory]")
    assert call("param", "get", "/trajectory_generator", "task") == (0, "String value is: trot\n", "")
    rc, _, err = call("param", "set", "/trajectory_generator", "period", "-1.0")
    assert rc == 1 and err.startswith("Setting parameter failed: ")
    assert call("param", "set", "/trajectory_generator", "period", "4.0")[:2] == (0, "Set parameter successful\n")
    assert call("param", "get", "/trajectory_generator", "period")[1] == "Double value is: 4.0\n"
