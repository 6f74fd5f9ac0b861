"""The report tool on bags of known content: RMSE, last-half selection, plant phases, figures, errors.

The bags here are written with the mcap library from real ROS messages (serialised by
rclpy) with full ros2msg schemas, laid out as rosbag2 writes them; angles follow known
formulas so that every RMSE is known exactly. The end-to-end tests of the experiment scripts
check the report on bags recorded from the real node graph.
"""
from __future__ import annotations

import csv
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory

from g2p_common.names import JOINT_NAMES, LEGS, N_JOINTS, leg_joint_indices

NS = 1_000_000_000
DT_NS = 10_000_000  # 100 Hz
SEP = "=" * 80


# ----------------------------------------------------------------------------- a bag writer
def _msg_text(full_type: str) -> str:
    pkg, _, name = full_type.split("/")
    return (Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg").read_text()


def _deps(full_type: str, seen: set[str]) -> None:
    pkg = full_type.split("/")[0]
    for line in _msg_text(full_type).splitlines():
        line = line.split("#")[0].strip()
        if not line or "=" in line.split()[0]:
            continue
        base = re.sub(r"\[.*\]$", "", line.split()[0])
        if base.split("<")[0] in ("bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                                  "int32", "uint32", "int64", "uint64", "string", "wstring"):
            continue
        if base == "Header":
            dep = "std_msgs/msg/Header"
        elif "/" in base:
            dep_pkg, dep_name = base.split("/")[0], base.split("/")[-1]
            dep = f"{dep_pkg}/msg/{dep_name}"
        else:
            dep = f"{pkg}/msg/{base}"
        if dep not in seen:
            seen.add(dep)
            _deps(dep, seen)


def schema_text(full_type: str) -> str:
    """ros2msg schema: the type's text, then each dependency after a separator line."""
    seen: set[str] = set()
    _deps(full_type, seen)
    parts = [_msg_text(full_type)]
    for dep in sorted(seen):
        pkg, _, name = dep.split("/")
        parts.append(f"{SEP}\nMSG: {pkg}/{name}\n{_msg_text(dep)}")
    return "\n".join(parts)


class BagWriter:
    """Writes a rosbag2-style bag (metadata.yaml + one MCAP file) from rclpy messages."""

    def __init__(self, folder: Path) -> None:
        from mcap.writer import Writer

        folder.mkdir(parents=True)
        self.folder = folder
        self.path = folder / f"{folder.name}_0.mcap"
        self._fh = open(self.path, "wb")
        self._w = Writer(self._fh, chunk_size=4096)
        self._w.start(profile="ros2", library="test")
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self.counts: dict[str, int] = {}

    def write(self, topic: str, msg, log_ns: int) -> None:
        from rclpy.serialization import serialize_message

        if topic not in self._channels:
            mod = type(msg).__module__.split(".")
            full_type = f"{mod[0]}/{mod[1]}/{type(msg).__name__}"
            sid = self._w.register_schema(full_type, "ros2msg", schema_text(full_type).encode())
            self._channels[topic] = self._w.register_channel(topic, "cdr", sid)
            self._types[topic] = full_type
        self._w.add_message(self._channels[topic], log_ns, serialize_message(msg), log_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        import yaml

        self._w.finish()
        self._fh.close()
        info = {"rosbag2_bagfile_information": {
            "version": 9, "storage_identifier": "mcap", "relative_file_paths": [self.path.name],
            "message_count": sum(self.counts.values()),
            "topics_with_message_count": [
                {"topic_metadata": {"name": t, "type": self._types[t], "serialization_format": "cdr"},
                 "message_count": n} for t, n in self.counts.items()]}}
        (self.folder / "metadata.yaml").write_text(yaml.safe_dump(info))


# ----------------------------------------------------------------------------- a run of known errors
def _stamp(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // NS, nanosec=ns % NS)


def desired_angles(t_s: float) -> np.ndarray:
    q = np.empty(N_JOINTS)
    for li, leg in enumerate(LEGS):
        h, k = leg_joint_indices(leg)
        q[h] = 0.5 * math.sin(2 * math.pi * t_s / 3.6 + li)
        q[k] = 0.8 + 0.5 * math.sin(2 * math.pi * t_s / 3.6 + li - math.pi / 2)
    return q


def write_run(folder: Path, offsets_rad: list[np.ndarray], trial_s: float = 4.0, change_after: int | None = None,
              restore_after: int | None = None, reported_scale: float = 1.0, shuffled_names: bool = False,
              preset: str = "") -> Path:
    """A bag of idle ticks, babbling, then one trial per offset vector.

    In trial i the measured angles are the desired plus ``offsets_rad[i]`` in the trial's last
    half and plus 5 times that in its first half, so the last-half RMSE is exactly the offset.
    """
    from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
    from sensor_msgs.msg import JointState

    from g2p_msgs.msg import Activation, QuadKinematics, TrialResult

    bag = BagWriter(folder)
    t_ns = 1 * NS
    names = list(JOINT_NAMES)
    order = np.arange(N_JOINTS)
    if shuffled_names:
        order = np.array([1, 0, 3, 2, 5, 4, 7, 6])
        names = [JOINT_NAMES[i] for i in order]

    def tick(q_meas: np.ndarray, mode: int, trial: int, q_des: np.ndarray | None) -> None:
        nonlocal t_ns
        js = JointState(name=names, position=[float(v) for v in q_meas[order]], velocity=[0.0] * 8,
                        effort=[0.0] * 8)
        js.header.stamp = _stamp(t_ns)
        bag.write("/quad/joint_states", js, t_ns)
        act = Activation(activation=[0.1] * 12, mode=mode, trial=trial)
        act.header.stamp = _stamp(t_ns)
        bag.write("/quad/activation", act, t_ns + 1000)
        if q_des is not None:
            d = QuadKinematics(joint_names=list(JOINT_NAMES), position=[float(v) for v in q_des],
                               velocity=[0.0] * 8, acceleration=[0.0] * 8)
            d.header.stamp = _stamp(t_ns)
            bag.write("/g2p/desired", d, t_ns + 2000)
        t_ns += DT_NS

    def plant_event(values: list[float]) -> None:
        ev = ParameterEvent(node="/sim_driver")
        ev.stamp = _stamp(t_ns)
        ev.changed_parameters = [Parameter(name="motor_strength", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values))]
        bag.write("/parameter_events", ev, t_ns + 10_000)  # received after the last trial's result

    if preset:  # the learner declaring its parameters at start
        ev = ParameterEvent(node="/learner")
        ev.stamp = _stamp(t_ns)
        ev.new_parameters = [Parameter(name="preset", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=preset))]
        bag.write("/parameter_events", ev, t_ns)
    zero = np.zeros(N_JOINTS)
    for _ in range(50):
        tick(zero, 0, 0, None)
    for _ in range(200):  # 2 s of babbling
        tick(zero + 0.1, 1, 0, None)
    n_ticks = round(trial_s * NS / DT_NS)
    for i, off in enumerate(offsets_rad):
        if change_after is not None and i == change_after:
            plant_event([0.5] + [1.0] * 11)
        if restore_after is not None and i == restore_after:
            plant_event([1.0] * 12)
        for _ in range(10):
            tick(zero, 0, 0, None)
        start = t_ns
        for k in range(n_ticks):
            t_s = k * DT_NS / NS
            qd = desired_angles(t_s)
            tick(qd + (off if k >= n_ticks // 2 else 5 * off), 2, i + 1, qd)
        res = TrialResult(trial=i + 1, kind="trot", rmse=[float(v) * reported_scale for v in np.abs(off)],
                          rmse_mean=float(np.mean(np.abs(off))) * reported_scale, dataset_size=1000 * (i + 1),
                          train_loss=0.01, train_seconds=0.5, feedback=True, recoveries=i % 3,
                          recovery_seconds=0.75 * (i % 3), context=i // 2)
        res.start = _stamp(start)
        res.end = _stamp(t_ns - DT_NS)
        res.header.stamp = _stamp(t_ns)
        bag.write("/g2p/trial_result", res, t_ns + 5000)
    bag.close()
    return folder


def _offsets(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [np.deg2rad(rng.uniform(0.5, 3.0, N_JOINTS) / (i + 1)) * rng.choice([-1, 1], N_JOINTS) for i in range(n)]


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------------------- tests
@pytest.mark.slow
def test_the_summary_names_the_learners_preset(tmp_path):
    from g2p_learner.report import make_report

    rep = make_report(write_run(tmp_path / "bag", _offsets(2), preset="paper"), tmp_path / "out")
    assert "Learner preset: paper" in rep.files["summary_txt"].read_text()
    plain = make_report(write_run(tmp_path / "bag2", _offsets(2)), tmp_path / "out2")
    assert "preset" not in plain.files["summary_txt"].read_text()


@pytest.mark.slow
def test_recomputed_rmse_is_the_last_half_error(tmp_path):
    from g2p_learner.report import make_report

    offsets = _offsets(4)
    bag = write_run(tmp_path / "bag", offsets)
    rep = make_report(bag, tmp_path / "out")
    assert rep.agree
    assert [ev.record.trial for ev in rep.trials] == [1, 2, 3, 4]
    for ev, off in zip(rep.trials, offsets, strict=True):
        np.testing.assert_allclose(ev.rmse_rad, np.abs(off), rtol=1e-9, atol=1e-12)
        assert np.count_nonzero(ev.last_half) == 200  # 4 s at 100 Hz: ticks from 2 s on
    assert rep.run.mode_ticks[1] == 200
    rows = _csv(rep.files["summary_csv"])
    assert [int(r["trial"]) for r in rows] == [1, 2, 3, 4]
    assert rows[0]["after"] == "babbling" and rows[2]["after"] == "2 refinements"
    for row, off in zip(rows, offsets, strict=True):
        for j, name in enumerate(JOINT_NAMES):
            assert float(row[f"rmse_deg_{name}"]) == pytest.approx(math.degrees(abs(off[j])), abs=1e-4)
            assert float(row[f"learner_rmse_deg_{name}"]) == pytest.approx(math.degrees(abs(off[j])), abs=1e-4)
    # The learner's stuck-leg recoveries of each trial are carried into the summary.
    assert [int(r["recoveries"]) for r in rows] == [0, 1, 2, 0]
    assert [float(r["recovery_s"]) for r in rows] == [0.0, 0.75, 1.5, 0.0]
    text = rep.files["summary_txt"].read_text()
    assert "stuck: stuck-leg recoveries in the trial" in text
    table = [line.split() for line in text.splitlines() if line[:5].strip().isdigit()]
    assert [cols[-2] for cols in table] == ["0", "1", "2", "0"]
    # The learner's plant condition of each trial (its library of maps), in the summary and the table.
    assert [int(r["context"]) for r in rows] == [0, 0, 1, 1]
    assert [cols[-1] for cols in table] == ["0", "0", "1", "1"] and "maps: the plant condition" in text
    assert "trial 1 runs the maps trained on babbling alone" in text.lower()
    assert "Babbling: 2.0 s" in text
    assert not rep.adaptation


def test_joint_order_is_taken_from_the_names(tmp_path):
    from g2p_learner.report import make_report

    offsets = _offsets(2)
    rep = make_report(write_run(tmp_path / "bag", offsets, shuffled_names=True), tmp_path / "out")
    np.testing.assert_allclose(rep.trials[1].rmse_rad, np.abs(offsets[1]), rtol=1e-9)


@pytest.mark.slow
def test_figures_are_png_images(tmp_path):
    from g2p_learner.report import make_report

    rep = make_report(write_run(tmp_path / "bag", _offsets(3)), tmp_path / "out")
    for key in ("fig3", "fig4", "fig5"):
        data = rep.files[key].read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", key
        assert len(data) > 20_000, key  # a drawn figure, not an empty canvas


@pytest.mark.slow
def test_plant_changes_split_the_trials_into_phases(tmp_path):
    from g2p_learner.report import make_report

    offsets = _offsets(14)
    bag = write_run(tmp_path / "bag", offsets, trial_s=2.0, change_after=2, restore_after=13)
    rep = make_report(bag, tmp_path / "out")
    assert [ev.phase for ev in rep.trials] == [0, 0] + [1] * 11 + [2]
    assert [p.label for p in rep.phases] == ["original", "changed", "original again"]
    assert rep.phases[1].changes["motor_strength"][0] == 0.5
    rows = {r["what"]: r for r in rep.adaptation}
    assert rows["before the change"]["trial"] == 2
    assert rows["right after the change"]["trial"] == 3
    assert rows["after 5 refinements on the changed plant"]["trial"] == 8
    assert rows["after 10 refinements on the changed plant"]["trial"] == 13
    assert rows["original plant again, first trial"]["trial"] == 14
    before = math.degrees(float(np.mean(np.abs(offsets[1]))))
    assert rows["before the change"]["rmse_deg_mean"] == pytest.approx(before, abs=1e-3)
    # Ratios against the median of the trials before the change (here the two of them).
    median = float(np.median([np.mean(np.abs(offsets[k])) for k in (0, 1)]))
    assert rows["before the change, median of trials 1-2"]["rmse_deg_mean"] == pytest.approx(
        math.degrees(median), abs=1e-3)
    assert rows["right after the change"]["ratio_to_before"] == pytest.approx(
        float(np.mean(np.abs(offsets[2]))) / median, abs=1e-3)
    assert rep.files["adaptation_csv"].is_file()
    assert rep.files["fig_adaptation"].read_bytes()[:4] == b"\x89PNG"
    assert [r["plant"] for r in _csv(rep.files["summary_csv"])][-1] == "original again"


def test_foot_kinematics_match_the_simulated_model():
    mujoco = pytest.importorskip("mujoco")
    from g2p_learner.report import default_segment_lengths, foot_positions
    from quad_sim_driver.model import MODEL_PATH

    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    data = mujoco.MjData(model)
    thigh, shank = default_segment_lengths()
    for leg in LEGS:
        for q_hip, q_knee in ((0.0, 0.0), (0.5, 0.3), (-0.6, 1.4), (0.8, 1.7)):
            mujoco.mj_resetData(model, data)
            data.qpos[model.joint(f"{leg}_hip").qposadr[0]] = q_hip
            data.qpos[model.joint(f"{leg}_knee").qposadr[0]] = q_knee
            mujoco.mj_kinematics(model, data)
            hip = data.xpos[model.body(f"{leg}_thigh").id]
            shank_body = model.body(f"{leg}_shank").id
            foot = data.xpos[shank_body] + data.xmat[shank_body].reshape(3, 3) @ np.array([0.0, 0.0, -shank])
            x, z = foot_positions(np.array(q_hip), np.array(q_knee), thigh, shank, leg)
            assert float(x) == pytest.approx(foot[0] - hip[0], abs=1e-9), (leg, q_hip, q_knee)
            assert float(z) == pytest.approx(foot[2] - hip[2], abs=1e-9), (leg, q_hip, q_knee)


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "g2p_learner.report", *args], capture_output=True, text=True,
                          timeout=120)


@pytest.mark.slow
def test_cli_prints_the_table_and_flags_disagreement(tmp_path):
    good = write_run(tmp_path / "good", _offsets(2))
    res = _run_cli(str(good), "--out", str(tmp_path / "out_good"))
    assert res.returncode == 0, res.stderr
    assert "trial 1 runs the maps trained on babbling alone" in res.stdout.lower()
    assert "fl hip" in res.stdout
    bad = write_run(tmp_path / "bad", _offsets(2), reported_scale=1.5)
    res = _run_cli(str(bad), "--out", str(tmp_path / "out_bad"))
    assert res.returncode == 3
    assert "disagrees" in res.stderr
    assert (tmp_path / "out_bad" / "summary.csv").is_file()  # written all the same


def test_cli_bad_inputs_give_clear_errors(tmp_path):
    res = _run_cli(str(tmp_path / "nowhere"), "--out", str(tmp_path / "o"))
    assert res.returncode == 1 and "no bag at" in res.stderr and "Traceback" not in res.stderr
    (tmp_path / "empty").mkdir()
    res = _run_cli(str(tmp_path / "empty"))
    assert res.returncode == 1 and "no .mcap file" in res.stderr
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    res = _run_cli(str(junk))
    assert res.returncode == 1 and "cannot read" in res.stderr and "Traceback" not in res.stderr
    res = _run_cli(str(write_run(tmp_path / "bag", _offsets(1))), "--segment-lengths", "0", "0.1")
    assert res.returncode == 2 and "segment-lengths" in res.stderr


def test_a_bag_cut_short_is_reported_up_to_the_cut(tmp_path):
    from g2p_learner.report import make_report

    bag = write_run(tmp_path / "bag", _offsets(3))
    mcap_file = next(bag.glob("*.mcap"))
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: int(len(data) * 0.8)])  # what kill -9 of a recorder may leave
    rep = make_report(bag, tmp_path / "out")
    assert rep.run.warnings and "ends early" in rep.run.warnings[0]
    assert 1 <= len(rep.trials) <= 2
    assert rep.agree
