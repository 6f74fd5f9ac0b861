"""Pure parts of the experiment tooling: settings, plant change and reach, goals, the progress line."""
from __future__ import annotations

import csv
import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from g2p_learner import experiment as ex
from g2p_learner.progress import (
    MODE_BABBLE,
    MODE_IDLE,
    MODE_REFINE,
    LineWriter,
    ProgressState,
    SpeedMeter,
    format_duration,
)

CONFIG = REPO / "config"


# ----------------------------------------------------------------------------- settings
def test_committed_settings_are_the_papers_experiment():
    s = ex.load_experiment(CONFIG / "experiment.yaml")
    assert (s.babble_s, s.trials, s.trial_s, s.task, s.clock_mode) == (300.0, 15, 20.0, "trot", "lockstep")
    ad = ex.load_adaptation(CONFIG / "experiment_adaptation.yaml")
    assert ad.changed_trials >= 10 and ad.recovery_within == 5 and ad.recovery_ratio == 1.5


def test_overrides_and_bad_settings(tmp_path):
    s = ex.load_experiment(CONFIG / "experiment.yaml", ["babble_s=5", "trials=2", "trial_s=4"])
    assert (s.babble_s, s.trials, s.trial_s) == (5.0, 2, 4.0)
    with pytest.raises(ex.ExperimentError, match="trials must be"):
        ex.load_experiment(CONFIG / "experiment.yaml", ["trials=0"])
    with pytest.raises(ex.ExperimentError, match="unknown setting"):
        ex.load_experiment(CONFIG / "experiment.yaml", ["babel_s=5"])
    with pytest.raises(ex.ExperimentError, match="must be a float"):
        ex.load_experiment(CONFIG / "experiment.yaml", ["babble_s=lots"])
    with pytest.raises(ex.ExperimentError, match="task must be one of"):
        ex.load_experiment(CONFIG / "experiment.yaml", ["task=gallop"])
    with pytest.raises(ex.ExperimentError, match="no settings file"):
        ex.load_experiment(tmp_path / "missing.yaml")
    bad = tmp_path / "ad.yaml"
    bad.write_text("adaptation:\n  change: {mass_scale: 2.0, gravity: 3.0}\n")
    with pytest.raises(ex.ExperimentError, match="not plant parameters"):
        ex.load_adaptation(bad)


def test_shell_assignments_survive_eval_in_bash():
    s = ex.load_experiment(CONFIG / "experiment.yaml", ["trials=3"])
    out = subprocess.run(["bash", "-c", 'eval "$1"; echo "$G2P_TRIALS|$G2P_BABBLE_S|$G2P_TASK"', "_",
                          ex.shell_assignments(s)], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "3|300.0|trot"


def test_plant_change_and_restore_lines():
    res = subprocess.run([sys.executable, "-m", "g2p_learner.experiment", "plant", "change"],
                         capture_output=True, text=True, check=True)
    change = dict(line.split("\t") for line in res.stdout.splitlines())
    ad = ex.load_adaptation(CONFIG / "experiment_adaptation.yaml")
    assert set(change) == set(ad.change)
    res = subprocess.run([sys.executable, "-m", "g2p_learner.experiment", "plant", "restore"],
                         capture_output=True, text=True, check=True)
    restore = dict(line.split("\t") for line in res.stdout.splitlines())
    assert set(restore) == set(change)
    if "motor_strength" in restore:
        assert restore["motor_strength"] == "[" + ", ".join(["1.0"] * 12) + "]"


# ----------------------------------------------------------------------------- reach
def test_feasible_tensions_respects_bounds():
    A = np.array([[0.01, -0.01, 0.01], [0.02, 0.0, -0.01]])  # (2 joints, 3 tendons), m
    tau = np.array([0.005, 0.002])
    f = ex.feasible_tensions(A, tau, 0.3, np.full(3, 10.0))
    assert f is not None
    np.testing.assert_allclose(A @ f, tau, atol=1e-12)
    assert np.all(f >= 0.3 - 1e-9) and np.all(f <= 10.0 + 1e-9)
    strong = np.array([0.05, 0.0])  # needs about 1.8 N and 3.5 N in two tendons
    assert ex.feasible_tensions(A, strong, 0.3, np.full(3, 10.0)) is not None
    assert ex.feasible_tensions(A, strong, 0.3, np.full(3, 1.0)) is None
    assert ex.feasible_tensions(A, np.array([5.0, 5.0]), 0.3, np.full(3, 10.0)) is None  # beyond any motor


def test_reach_of_the_committed_change_and_of_a_crippled_motor():
    ad = ex.load_adaptation(CONFIG / "experiment_adaptation.yaml")
    task = {"task": "trot", "period": 3.6, "amplitude": [0.5, 0.5], "offset": [0.0, 0.8], "phase_lag": 1.5708}
    ok = ex.check_reach(ad.change, ad.max_load_share, task, 0.3, 10.0, n_points=60)
    assert ok.ok and 0 < ok.worst_share <= ad.max_load_share
    crippled = dict(ad.change, motor_strength=[0.03] + [1.0] * 11)  # fl_m0 below the pretension
    bad = ex.check_reach(crippled, ad.max_load_share, task, 0.3, 10.0, n_points=60)
    assert not bad.ok and bad.worst_leg == "fl"


def test_reach_command_line_says_within_reach():
    res = subprocess.run([sys.executable, "-m", "g2p_learner.experiment", "reach"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "WITHIN REACH" in res.stdout and "fl_m0" in res.stdout


# ----------------------------------------------------------------------------- verdict
def _write(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _report(tmp_path: Path, changed: list[float], restored: list[float], before: list[float]) -> Path:
    """A report folder: trial 1 after babbling, then ``before``, ``changed``, ``restored`` (deg)."""
    values = [("original", 5.0)] + [("original", v) for v in before]
    values += [("changed", v) for v in changed] + [("original again", v) for v in restored]
    _write(tmp_path / "summary.csv", [{"trial": k + 1, "plant": plant, "rmse_deg_mean": v}
                                      for k, (plant, v) in enumerate(values)])
    first_changed = 2 + len(before)
    rows = [{"what": "before the change", "trial": first_changed - 1, "rmse_deg_mean": before[-1]},
            {"what": "right after the change", "trial": first_changed, "rmse_deg_mean": changed[0]}]
    if len(changed) > 5:
        rows.append({"what": "after 5 refinements on the changed plant", "trial": first_changed + 5,
                     "rmse_deg_mean": changed[5]})
    rows.append({"what": "original plant again, first trial", "trial": first_changed + len(changed),
                 "rmse_deg_mean": restored[0]})
    _write(tmp_path / "adaptation.csv", rows)
    return tmp_path


def test_verdict_met_and_missed(tmp_path):
    ad = ex.load_adaptation(CONFIG / "experiment_adaptation.yaml")
    assert ad.baseline_trials == 5 and ad.restored_trials >= 3

    def verdict(name, changed, restored, before=(2.4, 1.6, 2.0, 2.2, 1.8)):
        (tmp_path / name).mkdir()
        return ex.adaptation_verdict(_report(tmp_path / name, changed, list(restored), list(before)), ad)

    # The pre-change RMSE is the median of the last five trials (2.0), not the last one (1.8).
    ok, lines = verdict("a", [6, 5, 4, 2.9, 2.5, 2.2, 2.0], [2.3, 2.1, 2.0])
    assert ok, lines
    assert lines[0].startswith("before the change: 2.00 deg, median of 5 trial(s) (trials 2-6")
    assert any("GOAL MET: back within 1.5 x the pre-change RMSE (3.00 deg) after 3 refinement(s)" in line
               for line in lines)
    assert any("GOAL MET: on the original plant again 2.10 deg, median of 3 trial(s)" in line for line in lines)
    ok, lines = verdict("b", [6, 5, 4, 3.5, 3.4, 3.2, 3.1], [2.1, 2.1, 2.1])
    assert not ok and any("GOAL MISSED: back within" in line and "never" in line for line in lines)
    ok, lines = verdict("c", [6, 2.5, 2, 2, 2, 2, 2], [3.0, 2.3, 2.5])
    assert not ok and any("GOAL MISSED: on the original plant again 2.50 deg" in line for line in lines)
    # Only the last five trials before the change count: an early bad trial does not lift the baseline.
    ok, lines = verdict("d", [6, 2.5, 2, 2, 2, 2, 2], [2.5, 2.5, 2.5], before=(9, 9, 9, 2, 2, 2, 2, 2))
    assert not ok and lines[0].startswith("before the change: 2.00 deg, median of 5 trial(s) (trials 5-9")
    ok, lines = verdict("e", [6, 5], [2.0])
    assert not ok and any("not within the 1 refinement(s) run on the changed plant" in line for line in lines)
    with pytest.raises(ex.ExperimentError, match=r"adaptation\.csv is missing"):
        ex.adaptation_verdict(tmp_path, ad)
    (tmp_path / "a" / "summary.csv").unlink()
    with pytest.raises(ex.ExperimentError, match=r"summary\.csv is missing"):
        ex.adaptation_verdict(tmp_path / "a", ad)


# ----------------------------------------------------------------------------- progress line
def test_progress_line_through_a_run():
    s = ProgressState(trials_total=15, babble_s=300, trial_s=20)
    assert "waiting for the learner" in s.render()
    s.sim_s = 10.0
    s.on_activation(MODE_BABBLE, 0, 10.0)
    s.sim_s = 130.0
    s.speed = 11.8
    line = s.render()
    assert "babbling 120/300 s" in line and "11.8x wall" in line and "last RMSE -" in line
    s.on_activation(MODE_IDLE, 0, 310.0)
    assert s.phase() == "training on babbling"
    s.on_activation(MODE_REFINE, 1, 320.0)
    s.sim_s = 332.5
    assert "refine trial 1/15 12.5/20 s" in s.render()
    s.on_activation(MODE_IDLE, 0, 340.0)
    assert s.phase() == "retraining after trial 1"
    s.on_result(1, np.deg2rad(2.41))
    assert s.phase() == "idle" and "last RMSE 2.41 deg (trial 1)" in s.render()
    s.on_activation(MODE_REFINE, 2, 341.0)
    assert "trial 2/15" in s.render()


def test_progress_line_gives_robot_time_left_and_a_wall_estimate_from_the_speed_so_far():
    # 300 s of babbling and 15 trials of 20 s: 600 s of robot time in all.
    s = ProgressState(trials_total=15, babble_s=300, trial_s=20)
    assert s.robot_left_s() is None and "left" not in s.render(0.0)
    s.sim_s = 10.0
    s.on_activation(MODE_BABBLE, 0, 10.0, wall_s=100.0)
    assert s.robot_left_s() == 600.0 and s.wall_left_s(100.5) is None  # no speed measured yet
    s.sim_s = 130.0  # 120 s of robot time in 10 s of wall time: 12x
    assert s.robot_left_s() == 480.0
    assert s.wall_left_s(110.0) == pytest.approx(40.0)
    assert s.render(110.0).endswith("| left 480 s robot, ~40 s wall")
    # Training after babbling: robot time stands still, the wall clock goes on, the estimate grows.
    s.on_activation(MODE_IDLE, 0, 310.0, wall_s=125.0)
    assert s.robot_left_s() == 300.0 and s.wall_left_s(150.0) == pytest.approx(300.0 * 50.0 / 300.0)
    s.on_activation(MODE_REFINE, 1, 320.0, wall_s=150.0)
    s.sim_s = 330.0
    assert s.robot_left_s() == 290.0
    s.on_activation(MODE_IDLE, 0, 340.0, wall_s=155.0)
    assert s.robot_left_s() == 280.0  # retraining after trial 1
    s.on_activation(MODE_REFINE, 15, 900.0, wall_s=400.0)
    s.sim_s = 920.0
    assert s.robot_left_s() == 0.0 and s.render(400.0).endswith("| left 0 s robot, ~0 s wall")
    assert [format_duration(x) for x in (44.6, 200, 3725)] == ["45 s", "3 min 20 s", "1 h 02 min"]
    # Without the run's totals there is nothing to count down.
    bare = ProgressState()
    bare.on_activation(MODE_BABBLE, 0, 0.0, wall_s=0.0)
    assert bare.robot_left_s() is None and "left" not in bare.render(5.0)


def test_speed_meter_and_line_writer():
    m = SpeedMeter(window_s=3.0)
    assert m.add(0.0, 0.0) is None
    assert m.add(1.0, 12.0) == pytest.approx(12.0)
    assert m.add(5.0, 52.0) == pytest.approx(10.0)  # window now (1, 5]
    assert m.add(6.0, 1.0) is None  # sim time went back: start over
    out = io.StringIO()
    w = LineWriter(out, in_place=True, every_s=10.0)
    w.show("a long line", ("x",))
    w.show("short", ("x",))
    w.finish()
    assert out.getvalue() == "\ra long line\rshort      \n"
    t = [0.0]
    out = io.StringIO()
    w = LineWriter(out, in_place=False, every_s=10.0, clock=lambda: t[0])
    w.show("one", ("a",))
    w.show("two", ("a",))  # same phase, too soon: skipped
    t[0] = 11.0
    w.show("three", ("a",))
    w.show("four", ("b",))
    assert out.getvalue() == "one\nthree\nfour\n"
