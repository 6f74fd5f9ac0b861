"""The task memory (g2p_learner.task_memory): pure tests of the feedforward by phase, then the
session on the real MuJoCo plant: learned from each trial, used in the next, kept per task and
condition, saved in the checkpoint."""
import dataclasses

import numpy as np
import pytest

from g2p_learner.pipeline import InProcessRig
from g2p_learner.session import MEMORY_FILE, LearnerConfig, LearnerSession
from g2p_learner.task_memory import Feedforward, MemoryConfig, load_memory, save_memory
from quad_sim_driver.plant import PlantConfig
from trajectory_gen.tasks import make_task

DT = 0.01
PERIOD = 3.6


def _trace(seconds: float = 20.0):
    t = np.arange(0.0, seconds, DT)
    fb = np.outer(np.sin(2 * np.pi * t / PERIOD), np.arange(1, 9))  # joint j: (j + 1) sin(phase)
    return t, fb


def test_the_feedforward_takes_gain_times_the_feedback_a_lead_earlier_in_the_cycle():
    ff = Feedforward(np.zeros((64, 8)), PERIOD, DT)
    assert ff.bins == 360 and not ff.values.any()
    t, fb = _trace()
    cfg = MemoryConfig(gain=0.5, lead_ticks=3, smooth_s=0.0)
    assert ff.update(t, fb, np.ones(fb.shape, bool), cfg, DT) == len(t)
    phase = np.arange(360) * DT
    expect = 0.5 * np.outer(np.sin(2 * np.pi * (phase + 3 * DT) / PERIOD), np.arange(1, 9))
    np.testing.assert_allclose(ff.values, expect, atol=1e-9)
    # Read between bins, and wrapped around the cycle.
    np.testing.assert_allclose(ff.at(0.005), 0.5 * (ff.values[0] + ff.values[1]))
    np.testing.assert_allclose(ff.at(PERIOD * 3 + 0.02), ff.values[2], atol=1e-9)
    # A second trial adds on (iterative learning), the bound holds.
    ff.update(t, fb, np.ones(fb.shape, bool), cfg, DT)
    np.testing.assert_allclose(ff.values, 2 * expect, atol=1e-9)
    ff.update(t, 1e6 * fb, np.ones(fb.shape, bool), cfg, DT)
    assert np.abs(ff.values).max() == pytest.approx(cfg.limit)
    assert ff.updates == 3


def test_ticks_that_do_not_count_teach_nothing_and_smoothing_keeps_the_mean():
    t, fb = _trace()
    ok = np.ones(fb.shape, bool)
    ok[:, 3] = False  # a joint whose leg recovered all trial
    ok[t < 2.0, :] = False  # the start blend
    fb = fb.copy()
    fb[5, 0] = np.nan  # a bad sample is left out, not spread
    ff = Feedforward(np.zeros((64, 8)), PERIOD, DT)
    ff.update(t, fb, ok, MemoryConfig(gain=1.0, lead_ticks=0, smooth_s=0.05), DT)
    assert np.isfinite(ff.values).all()
    assert not ff.values[:, 3].any()
    # The smoothed memory of a sinusoid is a slightly damped sinusoid in phase with it.
    phase = np.arange(360) * DT
    ref = np.sin(2 * np.pi * phase / PERIOD)
    gain = ff.values[:, 0] @ ref / (ref @ ref)
    assert 0.95 < gain <= 1.0
    np.testing.assert_allclose(ff.values[:, 0], gain * ref, atol=0.02)
    with pytest.raises(ValueError, match="task memory"):
        ff.update(t, fb[:, :7], ok[:, :7], MemoryConfig(gain=1.0), DT)
    assert ff.update(t, fb, np.zeros(fb.shape, bool), MemoryConfig(gain=1.0), DT) == 0


def test_the_smoothing_acts_on_the_whole_memory_and_the_leak_forgets():
    ff = Feedforward(np.zeros((64, 8)), PERIOD, DT)
    phase = np.arange(ff.bins) * DT
    slow = np.sin(2 * np.pi * phase / PERIOD)  # the cycle's fundamental
    fast = np.sin(2 * np.pi * 30 * phase / PERIOD)  # its 30th harmonic (8.3 Hz)
    ff.values = np.outer(slow + fast, np.ones(8))
    t, _ = _trace()
    quiet = np.zeros((len(t), 8))  # trials with no feedback left: nothing is added
    for _ in range(5):
        ff.update(t, quiet, np.ones(quiet.shape, bool), MemoryConfig(gain=0.25, smooth_s=0.05), DT)
    assert abs(ff.values[:, 0] @ slow / (slow @ slow)) > 0.97  # kept (0.996 per update)
    assert abs(ff.values[:, 0] @ fast / (fast @ fast)) < 0.01  # faded
    ff.values = np.outer(slow, np.ones(8))
    ff.update(t, quiet, np.ones(quiet.shape, bool), MemoryConfig(gain=0.25, smooth_s=0.0, leak=0.2), DT)
    np.testing.assert_allclose(ff.values[:, 0], 0.8 * slow, atol=1e-12)


def test_settings_out_of_range_are_refused_with_the_reason():
    for bad in (dict(gain=-0.1), dict(gain=1.5), dict(gain=float("nan")), dict(lead_ticks=-1),
                dict(smooth_s=-1.0), dict(limit=0.0), dict(leak=1.0), dict(leak=-0.1)):
        with pytest.raises(ValueError, match="task memory"):
            MemoryConfig(**bad).validate()
    with pytest.raises(ValueError, match="task memory gain"):
        LearnerConfig(task_memory_gain=2.0).validate()


def test_the_task_key_tells_tasks_apart_and_the_memory_survives_a_file(tmp_path):
    trot = make_task("trot")
    other = make_task("trot", phase_lag=1.2)
    key = Feedforward.task_key(trot.sample, trot.period_s)
    ff = Feedforward(key, trot.period_s, DT)
    assert ff.matches(Feedforward.task_key(trot.sample, trot.period_s), trot.period_s)
    assert not ff.matches(key, trot.period_s * 1.1)
    assert not ff.matches(key + 0.01, trot.period_s)
    assert not ff.matches(Feedforward.task_key(other.sample, other.period_s), other.period_s)
    t, fb = _trace()
    ff.update(t, fb, np.ones(fb.shape, bool), MemoryConfig(gain=0.3), DT)
    save_memory(tmp_path / "m.npz", {0: ff, 2: ff})
    back = load_memory(tmp_path / "m.npz", DT)
    assert sorted(back) == [0, 2]
    np.testing.assert_array_equal(back[2].values, ff.values)
    assert back[2].matches(key, trot.period_s) and back[2].updates == 1
    (tmp_path / "bad.npz").write_bytes(b"not a memory")
    with pytest.raises(ValueError, match="unreadable"):
        load_memory(tmp_path / "bad.npz", DT)
    (tmp_path / "cut.npz").write_bytes((tmp_path / "m.npz").read_bytes()[:200])  # a file cut short
    with pytest.raises(ValueError, match="unreadable"):
        load_memory(tmp_path / "cut.npz", DT)


QUICK = LearnerConfig(epochs_babble=2, min_steps_babble=0, epochs_refine=1, hidden=16, seed=1, task_memory_gain=0.5,
                      task_memory_after=0, recover=False)  # maps of 20 s of babbling: no leg is left out for a recovery


@pytest.mark.slow
def test_the_session_learns_the_memory_from_each_trial_and_uses_it_in_the_next(tmp_path):
    rig = InProcessRig(QUICK, PlantConfig(), rest_s=0.2, log=lambda s: None)
    rig.babble(20.0, seed=1)
    s = rig.session
    assert s.memory == {}
    rig.refine(1, duration_s=8.0)
    ff = s.memory[0]
    assert ff.updates == 1 and np.abs(ff.values).max() > 0
    first = ff.values.copy()
    # The next trial runs with it: its acceleration inputs differ from the maps' with feedback alone.
    phase = s.begin_trial(8.0, rig.task.sample, rig.kind, rig.task.period_s)
    assert phase.controller.feedforward is ff
    rig._run_phase(phase)
    s.finish_trial(phase)
    assert ff.updates == 2 and not np.array_equal(ff.values, first)
    # Checkpoint and resume: the same memory.
    s.save_checkpoint(tmp_path / "ck")
    assert (tmp_path / "ck" / MEMORY_FILE).is_file()
    back = LearnerSession(QUICK, log=lambda m: None)
    back.load_checkpoint(tmp_path / "ck")
    np.testing.assert_array_equal(back.memory[0].values, ff.values)
    # Another task starts from zero; feedback off runs without memory.
    orbit = make_task("orbit")
    other = s.begin_trial(8.0, orbit.sample, "orbit", orbit.period_s)
    assert other.controller.feedforward is not ff and not other.controller.feedforward.values.any()
    s.abort(other)
    s.set_config(dataclasses.replace(s.config, feedback=False))
    off = s.begin_trial(8.0, rig.task.sample, rig.kind, rig.task.period_s)
    assert off.controller.feedforward is None
    s.abort(off)


@pytest.mark.slow
def test_the_memory_waits_for_task_memory_after_trials():
    rig = InProcessRig(dataclasses.replace(QUICK, task_memory_after=1), PlantConfig(), rest_s=0.2, log=lambda s: None)
    rig.babble(10.0, seed=1)
    phase = rig.session.begin_trial(6.0, rig.task.sample, rig.kind, rig.task.period_s)
    assert phase.controller.feedforward is None  # no trial yet
    rig._run_phase(phase)
    rig.session.finish_trial(phase)
    assert rig.session.memory == {}
    rig.refine(1, duration_s=6.0)
    assert rig.session.memory[0].updates == 1


def test_with_the_gain_at_zero_no_memory_is_kept(tmp_path):
    rig = InProcessRig(dataclasses.replace(QUICK, task_memory_gain=0.0), PlantConfig(), rest_s=0.2,
                       log=lambda s: None)
    rig.babble(10.0, seed=1)
    rig.refine(1, duration_s=6.0)
    assert rig.session.memory == {}
    rig.session.save_checkpoint(tmp_path / "ck")
    assert not (tmp_path / "ck" / MEMORY_FILE).exists()
