"""Offline training from a bag gives the live learner's maps: same data, same seed, same weights.

A short live run over the real graph (sim_driver in lockstep, trajectory_generator,
tension_controller, learner with checkpoints, recorder) babbles and refines twice; the
offline trainer then learns from the bag alone and must end with the live checkpoint's maps,
weight for weight, and the same data set; continuing from an offline checkpoint of the first
part of the bag must end in the same place. Bad input gets one clear line and status 1.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import REPO, wait_for
from rosnode import TestNode

from g2p_learner.bag_reader import Bag
from g2p_learner.bag_writer import BagWriter
from g2p_learner.dataset import Dataset
from g2p_learner.inverse_map import InverseMaps
from g2p_msgs.srv import Babble, Refine

PY = sys.executable
CFG = REPO / "config"
SIM = ["-p", "use_sim_time:=true"]
SEED = 3


def _offline(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "g2p_learner.offline_train", *args], capture_output=True, text=True,
                          timeout=600)


def _same_maps(a: InverseMaps, b: InverseMaps) -> None:
    sa, sb = a.state(), b.state()
    for k in sa["params"]:
        assert torch.equal(sa["params"][k], sb["params"][k]), f"weights {k} differ"
    for k in ("x_mean", "x_std", "x_lo", "x_hi"):
        assert torch.equal(sa[k], sb[k]), f"scaler {k} differs"
    x = np.random.default_rng(0).normal(size=(50, 4, 6)) * a.x_std + a.x_mean
    assert np.array_equal(np.stack([a.predict(xi) for xi in x]), np.stack([b.predict(xi) for xi in x]))


def _same_data(a: Dataset, b: Dataset) -> None:
    assert [(s.kind, s.index, len(s)) for s in a.segments] == [(s.kind, s.index, len(s)) for s in b.segments]
    for sa, sb in zip(a.segments, b.segments, strict=True):
        assert np.array_equal(sa.t_s, sb.t_s)
        assert np.array_equal(sa.position, sb.position)
        assert np.array_equal(sa.activation, sb.activation)
    xa, ya = a.arrays()
    xb, yb = b.arrays()
    assert np.array_equal(xa, xb) and np.array_equal(ya, yb)


def _copy_until(src: Path, dst: Path, until_log_ns: int) -> None:
    """A bag holding the messages of ``src`` logged up to a time (as if recording had stopped there)."""
    check = Bag(src).check()
    w = BagWriter(dst)
    for t in check.metadata.topics:
        w.add_topic(t.name, t.type, t.offered_qos_profiles, t.type_description_hash)
    for m in Bag(src).messages():
        if m.log_time_ns <= until_log_ns:
            w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    w.close()


@pytest.mark.ros
@pytest.mark.slow
def test_offline_training_from_the_bag_gives_the_live_maps(procs, tmp_path):
    bag, ck = tmp_path / "bag", tmp_path / "live_ck"
    rec = procs.start([PY, "-m", "g2p_learner.recorder_node", "--ros-args", "--params-file",
                       str(CFG / "recorder.yaml"), *SIM, "-p", f"output:={bag}"], name="recorder")
    driver = procs.start([PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                          str(CFG / "sim_driver.yaml"), "-p", f"seed:={SEED}"], name="sim_driver")
    graph = [
        procs.start([PY, "-m", "trajectory_gen.trajectory_node", "--ros-args", "--params-file",
                     str(CFG / "trajectory_generator.yaml"), *SIM], name="trajectory_generator"),
        procs.start([PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
                     str(CFG / "tension_controller.yaml"), *SIM], name="tension_controller"),
        procs.start([PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file", str(CFG / "learner.yaml"),
                     *SIM, "-p", f"seed:={SEED}", "-p", f"checkpoint_dir:={ck}"], name="learner"),
    ]
    # In lockstep the graph does not wait for the recorder: start once it records the learner.
    ticking = ("/quad/joint_states", "/quad/activation", "/quad/motor_command")
    wait_for(lambda: all(f"first message on {t}" in procs.output(rec) for t in ticking), 120,
             "the recorder to receive every per-tick topic")
    with TestNode("offline_probe") as tn:
        b = tn.call(Babble, "/g2p/babble", Babble.Request(duration=25.0, seed=SEED), timeout_s=600)
        assert b.success, b.message
        r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=2, trial_duration=4.0), timeout_s=600)
        assert r.success, r.message
    for p in (driver, *graph):
        procs.stop(p)
    assert procs.stop(rec) == 0, procs.output(rec)
    live_maps = InverseMaps.load(ck / "maps.pt")
    live_data = Dataset.load(ck / "dataset.npz")

    out = tmp_path / "offline"
    res = _offline(str(bag), "--out", str(out), "--params-file", str(CFG / "learner.yaml"), "-p", f"seed:={SEED}",
                   "--plain")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Traceback" not in res.stderr
    _same_data(live_data, Dataset.load(out / "dataset.npz"))
    _same_maps(live_maps, InverseMaps.load(out / "maps.pt"))
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("trial")]
    assert len(rows) == 2
    for row, live in zip(rows, r.results, strict=True):
        here_deg, live_deg = (float(v) for v in row.split("|")[-2:])
        assert here_deg == pytest.approx(np.degrees(live.rmse_mean), abs=1e-3) == live_deg
    assert "[offline] training" in res.stderr, "a progress line"

    # Continue training: first the bag up to the end of trial 1, then the whole bag on top.
    end_trial1 = next(m.log_time_ns for m in Bag(bag).messages(["/g2p/trial_result"]))
    part = tmp_path / "part"
    _copy_until(bag, part, end_trial1)
    first = _offline(str(part), "--out", str(tmp_path / "ck1"), "-p", f"seed:={SEED}", "--plain")
    assert first.returncode == 0, first.stdout + first.stderr
    assert "trial 2" not in first.stdout
    cont = _offline(str(bag), "--out", str(tmp_path / "ck2"), "--resume", str(tmp_path / "ck1"),
                    "-p", f"seed:={SEED}", "--plain")
    assert cont.returncode == 0, cont.stdout + cont.stderr
    assert cont.stdout.count("already in the checkpoint") == 2  # babbling and trial 1
    _same_data(live_data, Dataset.load(tmp_path / "ck2" / "dataset.npz"))
    _same_maps(live_maps, InverseMaps.load(tmp_path / "ck2" / "maps.pt"))


@pytest.mark.slow
def test_offline_trainer_bad_input_gives_one_clear_line(tmp_path):
    from bag_helpers import joint_state_cdr

    from g2p_learner import bag_format

    only_joints = tmp_path / "joints"
    w = BagWriter(only_joints)
    w.add_topic("/quad/joint_states", "sensor_msgs/msg/JointState", [bag_format.qos_dict(3, 0, 1, 2)])
    for i in range(10):
        w.write("/quad/joint_states", joint_state_cdr(i), 10**9 + i)
    w.close()
    exists = tmp_path / "exists"
    exists.mkdir()
    (exists / "keep.txt").write_text("mine")
    cases = {
        "missing bag": ([str(tmp_path / "nope"), "--out", str(tmp_path / "o1")], "no bag at"),
        "no activations": ([str(only_joints), "--out", str(tmp_path / "o2")], "no /quad/activation"),
        "output exists": ([str(only_joints), "--out", str(exists)], "exists already"),
        "bad setting": ([str(only_joints), "--out", str(tmp_path / "o3"), "-p", "hidden:=many"], "hidden"),
        "unknown setting": ([str(only_joints), "--out", str(tmp_path / "o4"), "-p", "nonsense:=1"],
                            "unknown learner setting"),
        "bad params file": ([str(only_joints), "--out", str(tmp_path / "o5"), "--params-file",
                             str(tmp_path / "none.yaml")], "cannot read the parameter file"),
    }
    for what, (args, text) in cases.items():
        r = _offline(*args)
        assert r.returncode == 1, (what, r.stdout, r.stderr)
        errors = [ln for ln in r.stderr.splitlines() if ln.startswith("[ERROR]")]
        assert len(errors) == 1 and text in errors[0], (what, r.stderr)
        assert "Traceback" not in r.stderr, what
    assert [p.name for p in exists.iterdir()] == ["keep.txt"]
    assert _offline("--out").returncode == 2


def _sample(t):
    """A smooth 8-joint task, vectorised over t (s): (q, q', q'')."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    w = 2 * np.pi / 1.5
    ph = np.arange(8) * 0.4
    return 0.3 * np.sin(w * t + ph), 0.3 * w * np.cos(w * t + ph), -0.3 * w * w * np.sin(w * t + ph)


@pytest.mark.slow
def test_offline_phases_match_a_live_session_tick_for_tick(tmp_path):
    """No ROS: a live LearnerSession driven tick by tick, its messages written to a bag as the
    recorder would, then the offline trainer: same data set, same weights, same RMSE."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from g2p_common.names import JOINT_NAMES
    from g2p_common.timeutil import ns_to_stamp
    from g2p_learner import bag_format
    from g2p_learner.offline_train import read_recording, train
    from g2p_learner.session import LearnerConfig, LearnerSession
    from g2p_msgs.msg import Activation, QuadKinematics, TrialResult

    cfg = LearnerConfig(seed=7, epochs_babble=4, epochs_refine=2, end_blend=0.5)
    live = LearnerSession(cfg, log=lambda s: None)
    q_lag = np.zeros(8)
    out: list[tuple[str, str, object, int]] = []
    stamp = [0]

    def tick(n: int) -> None:
        nonlocal q_lag
        for _ in range(n):
            stamp[0] += 10_000_000
            t_ns = stamp[0]
            q = q_lag.copy()
            js = JointState(name=list(JOINT_NAMES), position=q.tolist())
            js.header.stamp = ns_to_stamp(t_ns)
            act, mode, trial, desired = live.tick(t_ns * 1e-9, q)
            a = Activation(activation=act.tolist(), mode=mode, trial=trial)
            a.header.stamp = ns_to_stamp(t_ns)
            out.append(("/quad/joint_states", "sensor_msgs/msg/JointState", js, t_ns))
            out.append(("/quad/activation", "g2p_msgs/msg/Activation", a, t_ns + 1))
            if desired is not None:
                d = QuadKinematics(joint_names=list(JOINT_NAMES), position=desired[0].tolist())
                d.header.stamp = ns_to_stamp(t_ns)
                out.append(("/g2p/desired", "g2p_msgs/msg/QuadKinematics", d, t_ns + 2))
            # A made-up plant: the angles follow the activation differences, lagging a tick.
            q_lag = 0.9 * q_lag + 0.1 * (np.repeat(act.reshape(4, 3) @ np.array([[-1, 1], [1, 0], [-1, -1]]), 1,
                                                   axis=0).reshape(8) + 0.05 * np.sin(t_ns * 1e-9))

    def run(phase) -> None:
        while not phase.done.is_set():
            tick(1)

    tick(5)
    p = live.begin_babble(4.0, seed=7)
    run(p)
    live.finish_babble(p)
    tick(3)
    results = []
    for _ in range(2):
        p = live.begin_trial(1.0, _sample, "trot", period_s=1.5)
        run(p)
        o = live.finish_trial(p)
        results.append(o)
        r = TrialResult(trial=o.trial, kind=o.kind, rmse=o.rmse, rmse_mean=o.rmse_mean, feedback=o.feedback,
                        start=ns_to_stamp(round(o.start_s * 1e9)), end=ns_to_stamp(round(o.end_s * 1e9)))
        out.append(("/g2p/trial_result", "g2p_msgs/msg/TrialResult", r, stamp[0] + 3))
        tick(2)
    assert len(p.closing) > 0, "the trials have a closing part"

    bag = tmp_path / "bag"
    w = BagWriter(bag)
    for topic, type_name, _msg, _t in out:
        if not w.has_topic(topic):
            w.add_topic(topic, type_name, [bag_format.qos_dict(3, 0, 1, 2)])
    for topic, _type, msg, t in out:
        w.write(topic, serialize_message(msg), t)
    w.close()

    rec = read_recording(Bag(bag))
    assert [ph.label for ph in rec.phases] == ["babbling", "trial 1", "trial 2"]
    offline, rows = train(rec, cfg, {}, use_bag_params=False, log=lambda s: None)
    _same_data(live.dataset, offline.dataset)
    _same_maps(live.maps, offline.maps)
    assert [r.rmse_mean for r in rows[1:]] == [o.rmse_mean for o in results]


def test_a_bag_from_before_a_parameter_existed_is_trained_as_its_learner_did():
    from g2p_learner.offline_train import PARAMETERS_WITH_OLD_DEFAULTS, ParamEvent, Recording, train
    from g2p_learner.session import LearnerConfig

    base = LearnerConfig(babble_prior=0.6)  # a non-zero prior beside the default babble_decay

    def decays(params, overrides=None):
        lines = []
        session, _ = train(Recording([], params, []), base, overrides or {}, log=lines.append)
        return (session.config.babble_prior, session.config.babble_decay), lines

    assert PARAMETERS_WITH_OLD_DEFAULTS == {"babble_prior": 0.0, "babble_decay": 0.0}
    assert LearnerConfig().babble_decay != 0.0
    value, lines = decays([ParamEvent(0, {"seed": 3, "kp": 400.0})])  # declared, before both existed
    assert value == (0.0, 0.0) and any("babble_prior" in line and "babble_decay" in line for line in lines)
    assert decays([ParamEvent(0, {"seed": 3, "babble_prior": 0.6})])[0] == (0.6, 0.0)  # prior, no decay
    assert decays([ParamEvent(0, {"seed": 3, "babble_prior": 0.0, "babble_decay": 900.0})])[0] == (0.0, 900.0)
    assert decays([])[0] == (0.6, base.babble_decay)  # no settings in the bag: the base
    assert decays([ParamEvent(0, {"seed": 3})], {"babble_decay": 300.0})[0] == (0.0, 300.0)  # -p still wins
