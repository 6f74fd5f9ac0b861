"""SIGINT and SIGTERM stop every node of the graph cleanly, in every mode, also mid-run.

Each node is stopped while the graph around it still runs (the simulation ticking in lockstep,
commands flowing, a bag being recorded or played): it must exit with status 0 and print no
FATAL, traceback, abort or "Failed to publish log message to rosout".
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import Procs, wait_for

from quad_hw_bridge.loopback import free_tcp_endpoint

pytestmark = pytest.mark.ros

SIGNALS = [signal.SIGINT, signal.SIGTERM]
SIGNAL_IDS = ["SIGINT", "SIGTERM"]
BAD_WORDS = ("FATAL", "Traceback", "Aborted", "core dumped", "Failed to publish log message to rosout",
             "Exception ignored", "Segmentation fault")
ACTIVATION = "{activation: [" + ", ".join(["0.2"] * 12) + "]}"


def _module(name: str, *args: str) -> list[str]:
    return [sys.executable, "-m", name, *args]


def _wait_output(procs: Procs, proc: subprocess.Popen, text: str, timeout_s: float = 60.0) -> None:
    wait_for(lambda: text in procs.output(proc) or proc.poll() is not None, timeout_s, f"{text!r} in the output")
    assert proc.poll() is None, f"exited early:\n{procs.output(proc)}"


def _stop_cleanly(procs: Procs, proc: subprocess.Popen, signum: int, what: str) -> None:
    """Send ``signum`` to ``proc`` alone and check how it ended."""
    assert proc.poll() is None, f"{what} exited before the signal:\n{procs.output(proc)}"
    os.kill(proc.pid, signum)
    try:
        status = proc.wait(30)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{what} did not stop within 30 s of {signal.Signals(signum).name}:\n{procs.output(proc)}")
    out = procs.output(proc)
    assert status == 0, f"{what} exited with {status}:\n{out}"
    for word in BAD_WORDS:
        assert word not in out, f"{what}: {word!r} in its output:\n{out}"


@pytest.mark.parametrize("signum", SIGNALS, ids=SIGNAL_IDS)
def test_the_simulated_graph_stops_cleanly_node_by_node(procs, tmp_path: Path, signum):
    """Lockstep simulation, tension controller, trajectory generator, recorder; then replay of the bag."""
    sim = procs.start(_module("quad_sim_driver.sim_driver_node"), name="sim_driver")
    commander = procs.start(_module("quad_sim_driver.commander_node"), name="commander")
    tension = procs.start(_module("quad_hw_bridge.tension_controller_node", "--ros-args", "-p", "use_sim_time:=true"),
                          name="tension_controller")
    activations = procs.start(_module("g2p_common.ros2cli", "topic", "pub", "-r", "50", "/quad/activation",
                                      "g2p_msgs/msg/Activation", ACTIVATION), name="ros2_topic_pub")
    trajectory = procs.start(_module("trajectory_gen.trajectory_node"), name="trajectory_generator")
    bag = tmp_path / "bag"
    recorder = procs.start(_module("g2p_learner.recorder_node", "--ros-args", "-p", f"output:={bag}",
                                   "-p", "use_sim_time:=true"), name="recorder")
    _wait_output(procs, recorder, "first message on /quad/joint_states")
    _wait_output(procs, tension, "tension PI")
    _wait_output(procs, trajectory, "published")
    time.sleep(1.0)  # the graph busy: ticks, commands, activations, recording
    _stop_cleanly(procs, recorder, signum, "recorder")
    _stop_cleanly(procs, trajectory, signum, "trajectory_generator")
    _stop_cleanly(procs, tension, signum, "tension_controller")
    assert "stopping, motor commands set to 0 V" in procs.output(tension)
    _stop_cleanly(procs, sim, signum, "sim_driver (lockstep, commanded)")
    procs.stop(commander)
    procs.stop(activations)

    replay = procs.start(_module("g2p_learner.replay_node", "--ros-args", "-p", f"bag:={bag}", "-p", "loop:=true",
                                 "-p", "clock:=true"), name="replay")
    _wait_output(procs, replay, "playing")
    time.sleep(1.0)
    _stop_cleanly(procs, replay, signum, "replay (playing)")


@pytest.mark.parametrize("signum", SIGNALS, ids=SIGNAL_IDS)
def test_the_hardware_graph_stops_cleanly_node_by_node(procs, signum):
    """A realtime sim_driver; daq_server (ROS mode) and hw_bridge with commands flowing."""
    sim = procs.start(_module("quad_sim_driver.sim_driver_node", "--ros-args", "-p", "clock_mode:=realtime"),
                      name="sim_driver")
    _wait_output(procs, sim, "sim_driver up")
    time.sleep(0.5)
    _stop_cleanly(procs, sim, signum, "sim_driver (realtime)")

    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    daq = procs.start(_module("quad_hw_bridge.daq_server_node", "--ros-args", "-p", "backend:=sim",
                              "-p", f"state_endpoint:={state}", "-p", f"command_endpoint:={command}"), name="daq")
    bridge = procs.start(_module("quad_hw_bridge.hw_bridge_node", "--ros-args", "-p", f"state_endpoint:={state}",
                                 "-p", f"command_endpoint:={command}"), name="hw_bridge")
    commander = procs.start(_module("quad_sim_driver.commander_node"), name="commander")
    _wait_output(procs, bridge, "DAQ session")
    time.sleep(1.5)  # commands flowing through the bridge
    _stop_cleanly(procs, daq, signum, "daq_server (ROS, commanded)")
    assert "motors at zero" in procs.output(daq)
    time.sleep(0.5)  # the bridge sees the link go down
    _stop_cleanly(procs, bridge, signum, "hw_bridge")
    procs.stop(commander)


@pytest.mark.parametrize("signum", SIGNALS, ids=SIGNAL_IDS)
def test_the_standalone_daq_server_stops_cleanly(procs, signum):
    state, command = free_tcp_endpoint(), free_tcp_endpoint()
    daq = procs.start(_module("quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim",
                              "--set", f"state_endpoint={state}", "--set", f"command_endpoint={command}"),
                      name="daq_standalone")
    _wait_output(procs, daq, "DAQ server session")
    time.sleep(0.3)
    _stop_cleanly(procs, daq, signum, "daq_server (standalone)")
    assert "motors at zero" in procs.output(daq)


@pytest.mark.parametrize("signum", SIGNALS, ids=SIGNAL_IDS)
def test_the_single_process_stack_stops_cleanly_while_it_ticks(procs, signum):
    """g2p_stack in lockstep ticks without a pause, so its executor's slices never run out on
    their own: the stop signal must end the slice under way."""
    config = Path(__file__).resolve().parents[1] / "config"
    params = [a for n in ("sim_driver", "trajectory_generator", "tension_controller", "learner")
              for a in ("--params-file", str(config / f"{n}.yaml"))]
    stack = procs.start(_module("g2p_learner.stack_node", "--ros-args", *params), name="g2p_stack")
    _wait_output(procs, stack, "task 'trot'", timeout_s=120)
    time.sleep(1.0)  # ticking in lockstep
    _stop_cleanly(procs, stack, signum, "g2p_stack")
