"""g2p_commander: typed results from hand-built messages, then the Commander over real DDS.

The Commander runs against tests/ros2cli_action_node.py (the learner's job endpoints without
a robot: actions, or services alone), and in the quickstart test against the real graph
(sim_driver in lockstep, tension_controller, trajectory_generator, learner), where the
fallback ``ros2 action send_goal --feedback`` also runs two trials.
"""
from __future__ import annotations

import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from conftest import REPO
from ros2cli_support import ros2

from g2p_commander import Commander, CommanderTimeoutError, RefusedError, trials_table
from g2p_commander.results import babble_result, feedback_from_msg, refine_result
from g2p_msgs.action import Babbling, Refinement
from g2p_msgs.msg import TrialResult

ACTION_NODE = [sys.executable, str(REPO / "tests" / "ros2cli_action_node.py")]


def _trial(k: int, rmse: float, data: int) -> TrialResult:
    msg = TrialResult(trial=k, kind="trot", rmse_mean=rmse, dataset_size=data, train_loss=0.01, train_seconds=0.5,
                      start=Time(sec=10 * k), end=Time(sec=10 * k + 5, nanosec=500_000_000))
    msg.rmse = [rmse] * 4 + [2 * rmse] * 4
    return msg


# ----------------------------------------------------------------------------- pure
def test_results_and_feedback_from_hand_built_messages():
    msg = Refinement.Result(success=True, message="2 trials", trials_completed=2,
                            results=[_trial(3, 0.02, 1000), _trial(4, 0.01, 1500)])
    res = refine_result(msg, trials_requested=2)
    assert [t.trial for t in res.trials] == [3, 4] and not res.cancelled
    assert res.rmse_rad.shape == (2, 8) and res.rmse_rad[1, 7] == pytest.approx(0.02)
    np.testing.assert_allclose(res.rmse_mean_rad, [0.02, 0.01])
    assert res.dataset_size == 1500 and res.train_seconds == pytest.approx(1.0)
    assert res.trials[0].start_s == 30.0 and res.trials[0].end_s == pytest.approx(35.5)
    assert res.trials[1].rmse_mean_deg == pytest.approx(math.degrees(0.01))
    table = res.table().splitlines()
    assert table[0].split()[:3] == ["trial", "mean", "fl_hip"] and len(table) == 5
    assert table[3].split()[:3] == ["4", f"{math.degrees(0.01):.3f}", f"{math.degrees(0.01):.3f}"]
    assert trials_table(res.trials) == res.table()
    # The message is copied: changing it afterwards does not change the result.
    msg.results[0].rmse[0] = 9.0
    assert res.trials[0].rmse_rad[0] == pytest.approx(0.02)
    assert refine_result(Refinement.Result()).dataset_size == 0

    b = babble_result(Babbling.Result(success=True, samples=4000, train_loss=0.002, trained=True,
                                      message="4000 pairs; data set 4000; training loss 0.00200 in 6.77 s"))
    assert (b.samples, b.trained, b.cancelled) == (4000, True, False) and b.train_seconds == pytest.approx(6.77)
    assert math.isnan(babble_result(Babbling.Result(message="no time here")).train_seconds)

    f = feedback_from_msg(Refinement.Feedback(phase="trial", trial=1, trials=2, last_rmse_mean=math.nan,
                                              robot_s_done=3.0, robot_s_left=7.0, wall_s_left=-1.0))
    assert (f.trial, f.trials, f.last_rmse_mean_rad, f.wall_s_left) == (1, 2, None, None)
    f = feedback_from_msg(Babbling.Feedback(phase="babbling", robot_s_done=1.0, robot_s_left=2.0, wall_s_left=0.5))
    assert (f.phase, f.trials, f.wall_s_left) == ("babbling", 0, 0.5)


# ----------------------------------------------------------------------------- stand-in learner
@pytest.mark.ros
def test_jobs_over_the_actions_feedback_cancel_and_refusals(procs):
    procs.start([*ACTION_NODE, "--ros-args", "-p", "speed:=10.0", "-p", "with_services:=false"], name="learner")
    with Commander() as cmd:
        cmd.wait_ready(60)
        with pytest.raises(RefusedError) as refused:
            cmd.refine(1)
        assert refused.value.node_message == "no inverse maps yet: babble first"
        assert "/g2p/refinement rejected the goal: no inverse maps yet" in str(refused.value)
        for bad in (dict(duration_s=0.0), dict(duration_s=float("nan")), dict(duration_s=2.0, seed=-1)):
            with pytest.raises(ValueError):
                cmd.babble(**bad)
        with pytest.raises(ValueError, match="trials must be"):
            cmd.refine(0)

        b = cmd.babble(2.0)  # the learner's own seed parameter (5 in the stand-in)
        assert b.samples == 200 and "seed 5" in b.message and not b.cancelled
        seen = []
        r = cmd.refine(2, trial_duration_s=1.0, on_feedback=seen.append)
        assert [t.trial for t in r.trials] == [1, 2] and r.rmse_mean_rad[1] == pytest.approx(0.05)
        assert r.dataset_size == 400 and not r.cancelled
        assert {f.trial for f in seen} == {1, 2} and seen[-1].robot_s_left == pytest.approx(0.0)
        assert any(f.last_rmse_mean_rad == pytest.approx(0.1) for f in seen if f.trial == 2)

        # cancel() from the feedback: the job stops, what was done is kept.
        def stop_in_trial_2(f):
            if f.trial == 2:
                cmd.cancel()

        r = cmd.refine(3, trial_duration_s=5.0, on_feedback=stop_in_trial_2)
        assert r.cancelled and [t.trial for t in r.trials] == [3] and "cancelled after 1 of 3" in r.message
        # A failing callback cancels the job too, and its error is raised on.
        with pytest.raises(ZeroDivisionError):
            cmd.babble(1000.0, seed=1, on_feedback=lambda f: 1 / 0)
        # A job that outlasts its timeout is cancelled and raises.
        t0 = time.monotonic()
        with pytest.raises(CommanderTimeoutError, match=r"did not finish within 0\.5 s"):
            cmd.babble(1000.0, seed=1, timeout_s=0.5)
        assert time.monotonic() - t0 < 15
        # One job at a time: a second client's goal is refused with the node's reason.
        done = {}
        cmd.feedback = None
        worker = threading.Thread(target=lambda: done.update(r=cmd.babble(600.0, seed=2)))
        worker.start()
        try:
            deadline = time.monotonic() + 30
            while cmd.feedback is None and time.monotonic() < deadline:
                time.sleep(0.05)
            with Commander("second_commander") as other:
                with pytest.raises(RefusedError) as busy:
                    other.babble(1.0, seed=3)
                assert busy.value.node_message.startswith("busy: babbling")
        finally:
            assert cmd.cancel()  # from another thread than the one the job blocks
            worker.join(60)
        assert done["r"].cancelled and done["r"].trained and "cancelled after" in done["r"].message
        assert not cmd.cancel()  # nothing under way


@pytest.mark.ros
def test_jobs_over_the_services_when_the_learner_has_no_actions(procs):
    procs.start([*ACTION_NODE, "--ros-args", "-p", "speed:=10.0", "-p", "with_actions:=false"], name="learner")
    with Commander() as cmd:
        cmd.wait_ready(60)
        with pytest.raises(RefusedError, match="/g2p/refine refused: no inverse maps yet"):
            cmd.refine(1)
        assert cmd.babble(1.0, seed=7).samples == 100
        r = cmd.refine(2, trial_duration_s=0.5)
        assert [t.trial for t in r.trials] == [1, 2] and r.dataset_size == 200
    with Commander() as cmd, pytest.raises(CommanderTimeoutError, match="did not appear"):
        cmd.reset(timeout_s=1.0)  # no driver in this graph


@pytest.mark.ros
def test_wait_ready_times_out_without_a_learner(ros_domain):
    with Commander() as cmd:
        t0 = time.monotonic()
        with pytest.raises(CommanderTimeoutError, match="is the learner running"):
            cmd.wait_ready(1.0)
        assert time.monotonic() - t0 < 5


# ----------------------------------------------------------------------------- the real graph
PY = sys.executable
GRAPH = {
    "sim_driver": [PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                   str(REPO / "config" / "sim_driver.yaml"), "-p", "seed:=2"],
    "trajectory_generator": [PY, "-m", "trajectory_gen.trajectory_node", "--ros-args", "--params-file",
                             str(REPO / "config" / "trajectory_generator.yaml"), "-p", "use_sim_time:=true"],
    "tension_controller": [PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
                           str(REPO / "config" / "tension_controller.yaml"), "-p", "use_sim_time:=true"],
}


# Small maps and short trainings: this test is about driving the graph, not how well the maps learn.
_LIGHT = {"maps": {"ensemble": 1, "hidden": 16},
          "training": {"epochs_babble": 5, "min_steps_babble": 200, "epochs_refine": 2, "min_steps_refine": 50,
                       "max_steps_refine": 100}}
# Given flat and grouped (GROUP.NAME), as the learner may name them; the learner ignores the others.
LIGHT_MAPS = tuple(arg for group, values in _LIGHT.items() for name, value in values.items()
                   for prefix in ("", f"{group}.") for arg in ("-p", f"{prefix}{name}:={value}"))


@pytest.mark.slow
def test_quickstart_example_then_ros2_action_feedback_plant_task_and_reset_on_the_real_graph(procs, tmp_path):
    for name, cmd in GRAPH.items():
        procs.start(cmd, name=name)
    learner = procs.start([PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file",
                           str(REPO / "config" / "learner.yaml"), "-p", "use_sim_time:=true", "-p", "seed:=2",
                           *LIGHT_MAPS, "-p", "trial_duration:=2.0", "-p", f"checkpoint_dir:={tmp_path / 'ck'}"],
                          name="learner")
    # Short in robot time; the wall time is mostly training, which a loaded machine stretches.
    example = subprocess.run([PY, str(REPO / "examples" / "quickstart.py"), "--babble-s", "10", "--trials", "2",
                              "--trial-s", "2", "--seed", "2"], capture_output=True, text=True, timeout=1500)
    assert example.returncode == 0, example.stdout[-3000:] + example.stderr[-3000:]
    lines = example.stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if line.split()[:2] == ["trial", "mean"])
    rows = [line.split() for line in lines[head + 2:head + 4]]
    assert [r[0] for r in rows] == ["1", "2"] and all(len(r) == 12 for r in rows)
    assert all(0 < float(v) < 90 for r in rows for v in r[1:10])
    assert "RMSE in degrees" in lines[head + 4] and lines[-1].startswith("data set ")
    log = procs.output(learner)
    assert "action /g2p/babbling" in log and "action /g2p/refinement" in log, "not driven over the actions"
    assert "learner ready: 1 x 16 hidden" in log, "the light maps were not taken"

    # The fallback ros2 against the real learner: per-trial feedback, then the result.
    res = ros2("action", "send_goal", "/g2p/refinement", "g2p_msgs/action/Refinement", "{trials: 2}", "--feedback",
               timeout_s=1500)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    feedback = res.stdout.split("Feedback:\n    ")[1:]
    assert {f.split("\n")[1] for f in feedback} >= {"trial: 1", "trial: 2"}
    assert any(f.startswith("phase: trial\ntrial: 2\ntrials: 2\n") for f in feedback)
    assert "trials_completed: 2\n" in res.stdout and res.stdout.endswith("Goal finished with status: SUCCEEDED\n")
    result = res.stdout.split("Result:\n    ", 1)[1]
    assert result.startswith("success: true\n") and "trial: 3\n" in result and "trial: 4\n" in result

    with Commander() as cmd:
        cmd.set_plant(mass_scale=1.2, motor_strength=[1.0] * 11 + [0.5])
        assert cmd.get_parameter("/sim_driver", "mass_scale") == pytest.approx(1.2)
        assert cmd.get_parameter("/sim_driver", "motor_strength")[-1] == pytest.approx(0.5)
        with pytest.raises(RefusedError) as refused:
            cmd.set_plant(mass_scale=-1.0)
        assert refused.value.node_message and cmd.get_parameter("/sim_driver", "mass_scale") == pytest.approx(1.2)
        with pytest.raises(ValueError, match="no settable parameter"):
            cmd.set_plant(gravity=3.0)
        cmd.set_task(period=3.0, amplitude=[0.4, 0.4])
        assert cmd.get_parameter("/trajectory_generator", "period") == pytest.approx(3.0)
        with pytest.raises(RefusedError):
            cmd.set_task(task="gallop")
        assert "reset" in cmd.reset()
