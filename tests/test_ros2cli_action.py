"""Fallback ``ros2 action`` against a real action server over DDS: list, info, send_goal, cancel.

The server is tests/ros2cli_action_node.py, the learner's job endpoints without a robot.
"""
from __future__ import annotations

import re
import signal
import subprocess
import sys

import pytest
from conftest import REPO, wait_for
from ros2cli_support import fallback_cmd, fallback_env, ros2

pytestmark = pytest.mark.ros

ACTION_NODE = [sys.executable, str(REPO / "tests" / "ros2cli_action_node.py")]
TIMEOUT_S = 60.0
GOAL_ID = re.compile(r"^Goal accepted with ID: [0-9a-f]{32}$", re.M)


def send_goal(*args: str) -> subprocess.CompletedProcess:
    result = ros2("action", "send_goal", *args, timeout_s=TIMEOUT_S)
    assert "Traceback" not in result.stderr, result.stderr
    return result


def test_list_info_and_send_goal_with_feedback(procs):
    procs.start([*ACTION_NODE, "--ros-args", "-p", "speed:=4.0"], name="learner")
    wait_for(lambda: "/g2p/refinement [g2p_msgs/action/Refinement]" in ros2("action", "list", "-t").stdout,
             TIMEOUT_S, "the actions in `ros2 action list -t`")
    out = ros2("action", "list").stdout
    assert out == "/g2p/babbling\n/g2p/refinement\n"
    assert ros2("action", "list", "-c").stdout == "2\n"
    info = ros2("action", "info", "/g2p/refinement", "-t")
    assert info.returncode == 0 and info.stdout == (
        "Action: /g2p/refinement\nAction clients: 0\nAction servers: 1\n"
        "    /learner [g2p_msgs/action/Refinement]\n")

    # Refused by the server (no maps yet): a clear line, a non-zero status.
    res = send_goal("/g2p/refinement", "g2p_msgs/action/Refinement", "{trials: 1}")
    assert res.returncode == 1 and res.stdout.endswith("Sending goal:\n     trials: 1\ntrial_duration: 0.0\n\n"
                                                      "Goal was rejected.\n")

    res = send_goal("/g2p/babbling", "g2p_msgs/action/Babbling", "{duration: 2.0, seed: 3}")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("Waiting for an action server to become available...\n"
                                 "Sending goal:\n     duration: 2.0\nseed: 3\n\n")
    assert GOAL_ID.search(res.stdout) and "Feedback:" not in res.stdout
    assert "Result:\n    success: true\nmessage: 200 pairs; seed 3;" in res.stdout
    assert res.stdout.endswith("trained: true\n\nGoal finished with status: SUCCEEDED\n")

    res = send_goal("/g2p/refinement", "g2p_msgs/action/Refinement", "{trials: 2, trial_duration: 1.0}",
                    "--feedback")
    assert res.returncode == 0, res.stderr
    feedback = res.stdout.split("Feedback:\n    ")[1:]
    assert len(feedback) >= 4
    assert feedback[0].startswith("phase: trial\ntrial: 1\ntrials: 2\nlast_rmse_mean: .nan\n")
    assert any(f.startswith("phase: trial\ntrial: 2\ntrials: 2\nlast_rmse_mean: 0.1\n") for f in feedback)
    result = res.stdout.split("Result:\n    ", 1)[1]
    assert result.startswith("success: true\nmessage: 2 trials\nrmse_mean:\n- 0.1\n- 0.05\n")
    assert "trials_completed: 2\n\nGoal finished with status: SUCCEEDED\n" in result

    # Refused before or by the server: no traceback, a clear line, a non-zero status.
    res = send_goal("/g2p/refinement", "g2p_msgs/action/Refinement", "{trials: 0}")
    assert res.returncode == 1 and res.stdout.endswith("Goal was rejected.\n")
    res = send_goal("/g2p/refinement", "g2p_msgs/action/Refinement", "{trails: 2}")
    assert res.returncode == 1 and res.stdout == ""
    assert "Failed to populate field: 'Refinement_Goal' object has no attribute 'trails'" in res.stderr
    res = send_goal("/g2p/refinement", "g2p_msgs/action/Babbling", "{duration: 1}")
    assert res.returncode == 1
    assert ("The action /g2p/refinement is of type g2p_msgs/action/Refinement, not g2p_msgs/action/Babbling"
            in res.stderr)
    res = send_goal("/g2p/refinement", "g2p_msgs/action/Nothing", "{}")
    assert res.returncode == 1 and "g2p_msgs/action has no Nothing (it has: Babbling, Refinement)" in res.stderr
    res = ros2("action", "frobnicate")
    assert res.returncode == 2 and "ros2 action send_goal" in res.stderr


def test_ctrl_c_cancels_the_goal_and_the_server_keeps_what_was_done(procs, tmp_path):
    procs.start([*ACTION_NODE, "--ros-args", "-p", "speed:=5.0"], name="learner")
    log = tmp_path / "send_goal.out"
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            fallback_cmd("action", "send_goal", "/g2p/babbling", "g2p_msgs/action/Babbling", "{duration: 600}", "-f"),
            stdout=fh, stderr=subprocess.STDOUT, env=fallback_env(), start_new_session=True)
    try:
        # Past 1 s of robot time the stand-in, like the learner, trains on a cancelled run.
        wait_for(lambda: "robot_s_done: 1." in log.read_text() or proc.poll() is not None, TIMEOUT_S,
                 "babbling feedback past 1 s")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(TIMEOUT_S) == 0, log.read_text()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    out = log.read_text()
    assert out.endswith("Canceling goal...\nGoal canceled.\n"), out[-2000:]
    # The job really stopped (the next one is not refused as busy) and what it learned was kept.
    res = send_goal("/g2p/refinement", "g2p_msgs/action/Refinement", "{trials: 1, trial_duration: 0.5}")
    assert res.returncode == 0 and "Goal finished with status: SUCCEEDED" in res.stdout, res.stdout
