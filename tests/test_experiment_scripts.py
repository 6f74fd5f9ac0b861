"""The experiment scripts end to end, short: real nodes started with `ros2 run`, real DDS, a real bag.

Each run is the same script a user runs, with seconds of babbling and two refinements. The
checks: the results folder holds everything listed, the figures are real images, and the
summary agrees with the bag as an independent reader (rosbags) sees it. Also: two runs at
once, Ctrl-C, a node dying mid-run and bad arguments.
"""
from __future__ import annotations

import csv
import math
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import REPO, wait_for

from g2p_common.names import JOINT_NAMES

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SHORT = ["--babble-s", "40", "--trials", "2", "--trial-s", "4", "--no-setup"]  # the learner needs ~40 s of babbling
# Small maps and short trainings (flat and grouped names, as the learner may name them): these
# tests are about the scripts, and a loaded machine stretches the default training many times.
_LIGHT = {"maps": {"ensemble": 1, "hidden": 16},
          "training": {"epochs_babble": 5, "min_steps_babble": 200, "epochs_refine": 2, "min_steps_refine": 50,
                       "max_steps_refine": 100}}
LIGHT_LEARNER = " ".join(f"{prefix}{name}:={value}" for group, values in _LIGHT.items()
                         for name, value in values.items() for prefix in ("", f"{group}."))
RUN_TIMEOUT_S = 900
RESULT_FILES = ("bag/metadata.yaml", "maps/maps.pt", "summary.csv", "summary.txt", "run.yaml",
                "fig3_foot_paths.png", "fig4_rmse_boxplot.png", "fig5_joint_tracking.png")


_STARTED: list[tuple[subprocess.Popen, Path]] = []


def _as_from_a_terminal() -> None:
    # A shell started in the background (nohup, `cmd &` in a script) ignores SIGINT and SIGQUIT,
    # and its children inherit that; the scripts run here get them as from a terminal.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)


def _start(script: str, args: list[str], tmp_path: Path, name: str) -> tuple[subprocess.Popen, Path, Path]:
    out_log, err_log = tmp_path / f"{name}.out", tmp_path / f"{name}.err"
    # The default lock folder, shared with every other run on this machine.
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "G2P_LOCK_DIR")}
    env.setdefault("G2P_LEARNER_PARAMS", LIGHT_LEARNER)
    out = Path(args[args.index("--out") + 1]) if "--out" in args else tmp_path
    proc = subprocess.Popen([str(REPO / "scripts" / script), *args], stdout=open(out_log, "w"),
                            stderr=open(err_log, "w"), stdin=subprocess.DEVNULL, env=env, cwd=tmp_path,
                            start_new_session=True, preexec_fn=_as_from_a_terminal)
    _STARTED.append((proc, out))
    return proc, out_log, err_log


@pytest.fixture(autouse=True)
def _kill_leftovers():
    """Whatever a test ends with, no script or process it started outlives it."""
    yield
    while _STARTED:
        proc, out = _STARTED.pop()
        for pgid in [proc.pid, *_started_groups(out)]:
            try:
                os.killpg(pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            pass


def _finish(proc: subprocess.Popen, timeout_s: float = RUN_TIMEOUT_S) -> int:
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(60)
        pytest.fail(f"script did not finish within {timeout_s} s")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _started_groups(out: Path) -> list[int]:
    path = out / ".pgids"
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def _assert_all_stopped(out: Path) -> None:
    groups = _started_groups(out)
    assert groups, "the script recorded no started process"
    wait_for(lambda: not any(_alive(g) for g in groups), 30, "every process the script started to end")


def _read_bag(bag: Path) -> dict:
    """Trial results and angles by stamp, read with rosbags (not the report's reader)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    trials, desired, measured, events = [], {}, {}, []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            if conn.topic not in ("/g2p/trial_result", "/g2p/desired", "/quad/joint_states", "/parameter_events"):
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/g2p/trial_result":
                trials.append(msg)
            elif conn.topic == "/parameter_events":
                events.append((msg.node, [p.name for p in msg.changed_parameters]))
            else:
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                names = list(msg.joint_names if conn.topic == "/g2p/desired" else msg.name)
                pos = np.asarray(msg.position)[[names.index(j) for j in JOINT_NAMES]]
                (desired if conn.topic == "/g2p/desired" else measured)[stamp] = pos
    return {"trials": trials, "desired": desired, "measured": measured, "parameter_events": events}


def _check_results(out: Path, n_trials: int) -> list[dict[str, str]]:
    import matplotlib.image as mpimg

    for f in RESULT_FILES:
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f"results folder lacks {f}"
    assert list((out / "bag").glob("*.mcap")), "no MCAP file in the bag"
    for png in out.glob("fig*.png"):
        img = mpimg.imread(png)
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300, png.name
        assert float(np.std(img[..., :3])) > 0.02, f"{png.name} looks blank"
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == n_trials
    assert "name: /quad/markers" in (out / "bag" / "metadata.yaml").read_text(), "the markers are recorded"
    bag = _read_bag(out / "bag")
    assert [int(m.trial) for m in bag["trials"]] == [int(r["trial"]) for r in rows] == list(range(1, n_trials + 1))
    dt_ns = 10_000_000  # 100 Hz control
    for msg, row in zip(bag["trials"], rows, strict=True):
        # The learner's own numbers, as the bag holds them.
        for j, name in enumerate(JOINT_NAMES):
            assert float(row[f"learner_rmse_deg_{name}"]) == pytest.approx(math.degrees(msg.rmse[j]), abs=2e-4)
        # Recomputed independently from the bag's desired and measured angles.
        start = msg.start.sec * 1_000_000_000 + msg.start.nanosec
        end = msg.end.sec * 1_000_000_000 + msg.end.nanosec
        half = start + (end - start + dt_ns) / 2
        stamps = [s for s in bag["desired"] if half - 1 <= s <= end and s in bag["measured"]]
        assert len(stamps) >= 0.9 * (end - start) / dt_ns / 2
        err = np.array([bag["desired"][s] - bag["measured"][s] for s in stamps])
        rmse_deg = np.degrees(np.sqrt(np.mean(err**2, axis=0)))
        for j, name in enumerate(JOINT_NAMES):
            assert float(row[f"rmse_deg_{name}"]) == pytest.approx(rmse_deg[j], abs=2e-3)
            assert float(row[f"rmse_deg_{name}"]) == pytest.approx(math.degrees(msg.rmse[j]), abs=0.05, rel=0.02)
    return rows


def test_experiment_and_adaptation_scripts_side_by_side(tmp_path):
    exp_out, ad_out = tmp_path / "exp", tmp_path / "adapt"
    exp, exp_stdout, exp_stderr = _start("run_experiment.sh", [*SHORT, "--out", str(exp_out)], tmp_path, "exp")
    ad, ad_stdout, ad_stderr = _start(
        "run_adaptation.sh", [*SHORT, "--changed-trials", "2", "--restored-trials", "1", "--out", str(ad_out)],
        tmp_path, "adapt")
    rc_exp, rc_ad = _finish(exp), _finish(ad)
    assert rc_exp == 0, exp_stderr.read_text()[-6000:]
    assert rc_ad == 0, ad_stderr.read_text()[-6000:]
    _assert_all_stopped(exp_out)
    _assert_all_stopped(ad_out)

    assert "learner ready: 1 x 16 hidden" in (exp_out / "logs" / "learner.log").read_text()  # G2P_LEARNER_PARAMS
    # The experiment: everything listed, the table printed, one progress line going on.
    _check_results(exp_out, 2)
    stdout = exp_stdout.read_text()
    assert "Trial 1 runs the maps trained on babbling alone" in stdout
    assert "[g2p] refine trial 2/2" in stdout and "x wall" in stdout
    assert " s robot, ~" in stdout and " wall" in stdout.split("| left ", 1)[1]  # time left and its estimate
    # The final summary: robot time (40 s of babbling, 2 trials of 4 s) against wall time.
    assert re.search(r"48 s of robot time \(babbling and trials\) in \d+ min \d\d s of wall time, start-up and "
                     r"report included: \d+\.\dx real time", exp_stderr.read_text()), exp_stderr.read_text()[-2000:]

    # The adaptation: the plant change recorded, split into phases, judged.
    rows = _check_results(ad_out, 5)
    assert [r["plant"] for r in rows] == ["original", "original", "changed", "changed", "original again"]
    with open(ad_out / "adaptation.csv") as fh:
        what = [r["what"] for r in csv.DictReader(fh)]
    assert what[:3] == ["before the change", "before the change, median of trials 1-2", "right after the change"]
    assert "original plant again, first trial" in what
    assert "WITHIN REACH" in (ad_out / "reach.txt").read_text()
    assert "GOAL" in (ad_out / "verdict.txt").read_text()
    assert "Adaptation (mean per-joint RMSE, deg):" in ad_stdout.read_text()
    assert (ad_out / "fig_adaptation_foot_paths.png").stat().st_size > 0
    # Every parameter of the change set on the driver, then set back.
    change = yaml.safe_load((REPO / "config" / "experiment_adaptation.yaml").read_text())["adaptation"]["change"]
    driver_changes = [names for node, names in _read_bag(ad_out / "bag")["parameter_events"]
                      if node.endswith("sim_driver")]
    for name in change:
        assert sum(name in names for names in driver_changes) >= 2, (name, driver_changes)

    # Two runs at once: their own domains and folders.
    domains = [next(line for line in (o / "run.yaml").read_text().splitlines() if line.startswith("ros_domain_id"))
               for o in (exp_out, ad_out)]
    assert domains[0] != domains[1]


def test_ctrl_c_stops_every_process(tmp_path):
    out = tmp_path / "run"
    proc, stdout, stderr = _start("run_experiment.sh", ["--babble-s", "600", "--trials", "2", "--no-setup",
                                                        "--out", str(out)], tmp_path, "ctrlc")
    wait_for(lambda: "babbling" in stdout.read_text() or proc.poll() is not None, 300, "babbling to start",
             period_s=0.5)
    assert proc.poll() is None, stderr.read_text()[-4000:]
    groups = _started_groups(out)
    assert len(groups) >= 6  # five nodes and the progress line
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the script's foreground group
    rc = _finish(proc, 120)
    assert rc == 130
    assert "caught SIGINT" in stderr.read_text()
    _assert_all_stopped(out)
    # The recorder closed its bag on the way out.
    assert (out / "bag" / "metadata.yaml").is_file()


def test_a_node_that_dies_is_named_and_the_rest_stopped(tmp_path):
    out = tmp_path / "run"
    proc, stdout, stderr = _start("run_experiment.sh", ["--babble-s", "600", "--trials", "2", "--no-setup",
                                                        "--out", str(out)], tmp_path, "dies")
    wait_for(lambda: "babbling" in stdout.read_text() or proc.poll() is not None, 300, "babbling to start",
             period_s=0.5)
    assert proc.poll() is None, stderr.read_text()[-4000:]
    groups = _started_groups(out)
    sim_group = groups[1]  # started second, after the recorder
    os.killpg(sim_group, signal.SIGKILL)
    rc = _finish(proc, 180)
    assert rc == 1
    err = stderr.read_text()
    assert "sim_driver stopped unexpectedly" in err
    _assert_all_stopped(out)


@pytest.mark.parametrize("script", ["run_experiment.sh", "run_adaptation.sh"])
def test_bad_arguments_fail_loudly(tmp_path, script):
    cases = [
        (["--trials"], "needs a value"),
        (["--bogus"], "unknown argument"),
        (["--no-setup", "--trials", "0", "--out", str(tmp_path / "a")], "trials must be 1..1000"),
        (["--no-setup", "--babble-s", "-3", "--out", str(tmp_path / "b")], "babble_s must be in"),
    ]
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("precious")
    cases.append((["--no-setup", "--out", str(full)], "exists and is not empty"))
    for args, message in cases:
        t0 = time.monotonic()
        res = subprocess.run([str(REPO / "scripts" / script), *args], capture_output=True, text=True, timeout=120)
        assert res.returncode != 0, (args, res.stderr)
        assert message in res.stderr, (args, res.stderr)
        assert "Traceback" not in res.stderr
        assert time.monotonic() - t0 < 100
    assert (full / "keep.txt").read_text() == "precious"
    res = subprocess.run([str(REPO / "scripts" / script), "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "--babble-s" in res.stdout
    # A usage text written for users, not lines of the script.
    assert res.stdout.startswith(f"Usage: scripts/{script} [OPTIONS]\n")
    assert not any(word in res.stdout for word in ("set -euo", "REPO=", "shellcheck", "source "))
