"""The command-delay estimate from babbling (g2p_learner.delay) and how the learner uses it:
pure tests on synthetic legs, then the session on the real MuJoCo plant with a long delay."""
import dataclasses

import numpy as np
import pytest

from g2p_learner.dataset import Segment
from g2p_learner.delay import MIN_PEAK_RATIO, MIN_RELIABLE_TICKS, delayed_gains, estimate_delay
from g2p_learner.pipeline import InProcessRig
from g2p_learner.session import LearnerConfig, LearnerSession
from quad_sim_driver.plant import PlantConfig


def _synthetic_babble(delay_ticks: int, n: int = 6000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Legs whose accelerations follow held random activations ``delay_ticks`` ticks late."""
    rng = np.random.default_rng(seed)
    act = np.zeros((n, 12))
    i = 0
    while i < n:  # piecewise-constant babbling, holds of 5-50 ticks, per tendon the same switch times
        hold = int(rng.integers(5, 50))
        act[i:i + hold] = rng.uniform(0, 1, 12)
        i += hold
    gain = rng.normal(0, 1, (8, 12)) * np.kron(np.eye(4), np.ones((2, 3)))  # each leg's joints, its own tendons
    dt = 0.01
    q, v = np.zeros((n, 8)), np.zeros(8)
    for k in range(1, n):
        src = k - 2 - delay_ticks  # row i of the second differences sees a[i - delay]
        force = gain @ act[src] if src >= 0 else np.zeros(8)
        v = v + dt * (200.0 * force - 5.0 * v - 50.0 * q[k - 1])
        q[k] = q[k - 1] + dt * v
    q += rng.normal(0, 1e-6, q.shape)  # encoder noise
    return q, act


@pytest.mark.parametrize("delay", [0, 1, 2, 4])
def test_the_delay_of_synthetic_legs_is_found(delay):
    q, a = _synthetic_babble(delay)
    est = estimate_delay(q, a)
    assert est.clear and est.ticks == delay and int(np.argmax(est.profile)) == delay
    assert est.peak_ratio >= MIN_PEAK_RATIO and "tick" in est.describe()


def test_rows_across_a_gap_in_the_record_are_left_out():
    q, a = _synthetic_babble(2)
    t = 0.01 * np.arange(len(q))
    for start in range(400, len(q), 400):  # ticks lost: 1 s missing, and the legs elsewhere after it
        t[start:] += 1.0
        q[start:] += 5.0
    assert estimate_delay(q, a, t_s=t).ticks == 2
    assert estimate_delay(q, a).ticks != 2  # the jumps, read as accelerations, swamp the fit
    with pytest.raises(ValueError, match="tick times"):
        estimate_delay(q, a, t_s=t[:-1])


def test_motion_unrelated_to_the_activations_gives_no_clear_delay():
    rng = np.random.default_rng(3)
    q = np.cumsum(np.cumsum(rng.normal(0, 1e-4, (6000, 8)), axis=0), axis=0) * 1e-3
    _, a = _synthetic_babble(0, seed=4)
    est = estimate_delay(q, a)
    assert not est.clear and est.ticks == 0 and "no clear" in est.describe()


def test_bad_records_are_refused_with_the_reason():
    q, a = _synthetic_babble(0, n=1000)
    with pytest.raises(ValueError, match="expected position"):
        estimate_delay(q[:, :7], a)
    with pytest.raises(ValueError, match="expected position"):
        estimate_delay(q, a[:-1])
    bad = q.copy()
    bad[10, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        estimate_delay(bad, a)
    with pytest.raises(ValueError, match="too short"):
        estimate_delay(q[:300], a[:300])
    with pytest.raises(ValueError, match="taps"):
        estimate_delay(q, a, taps=1)


def test_the_gains_slow_with_the_delay():
    assert delayed_gains(400.0, 40.0, 10.0, 2, 0) == (400.0, 40.0, 10.0)
    assert delayed_gains(400.0, 40.0, 8.0, 2, 2) == (200.0, 20.0, 4.0)
    kp, kv, _ = delayed_gains(400.0, 40.0, 0.0, 2, 1)
    assert kp == pytest.approx(800.0 / 3) and kv == pytest.approx(80.0 / 3)
    assert delayed_gains(400.0, 40.0, 0.0, 0, 1)[0] == pytest.approx(200.0)  # plain pairing counts as one tick
    with pytest.raises(ValueError, match="delay_ticks"):
        delayed_gains(400.0, 40.0, 0.0, 2, -1)


QUICK = LearnerConfig(epochs_babble=2, min_steps_babble=0, epochs_refine=1, hidden=16, seed=1)


def _babbled(delay_s: float, seconds: float, **changes) -> InProcessRig:
    rig = InProcessRig(dataclasses.replace(QUICK, **changes), PlantConfig(command_delay_s=delay_s), rest_s=0.2,
                       log=lambda s: None)
    rig.babble(seconds, seed=1)
    return rig


@pytest.mark.slow
def test_the_learner_measures_a_long_command_delay_and_follows_it(tmp_path):
    lines = []
    rig = InProcessRig(QUICK, PlantConfig(command_delay_s=0.02), rest_s=0.2, log=lines.append)
    rig.babble(60.0, seed=1)
    s = rig.session
    assert s.delay is not None and s.delay.clear
    assert s.delay_ticks == 2 and s.dataset.lag_ticks == QUICK.lag_ticks  # the pairing stays
    fb = s.feedback_config()
    assert fb.kp == pytest.approx(QUICK.kp / 2) and fb.kv == pytest.approx(QUICK.kv / 2)
    assert any("command delay 2 tick(s)" in m and "kp 200 kv 20.0" in m for m in lines)
    out = rig.refine(1, 2.0)  # a trial runs with them
    assert np.all(np.isfinite(out[0].rmse))
    # kept by a checkpoint: a resumed learner feeds back as the one that measured it
    s.save_checkpoint(tmp_path / "ck")
    back = LearnerSession(QUICK, log=lambda m: None)
    back.load_checkpoint(tmp_path / "ck")
    assert back.delay_ticks == 2 and back.feedback_config() == fb
    fixed = LearnerSession(dataclasses.replace(QUICK, delay_ticks=1), log=lambda m: None)
    fixed.load_checkpoint(tmp_path / "ck")  # a fixed setting wins over the stored estimate
    assert fixed.delay_ticks == 1


def test_the_default_plant_reads_as_the_reference_and_a_fixed_delay_is_not_measured():
    s = _babbled(0.003, 30.0).session
    assert s.delay.clear and s.delay_ticks == 0 and s.dataset.lag_ticks == QUICK.lag_ticks
    assert s.feedback_config() == QUICK.feedback_config()
    fixed = _babbled(0.02, 8.0, delay_ticks=0).session
    assert fixed.delay is None and fixed.delay_ticks == 0 and fixed.dataset.lag_ticks == QUICK.lag_ticks
    three = _babbled(0.003, 8.0, delay_ticks=3).session
    assert three.delay is None and three.delay_ticks == 3
    assert three.feedback_config().kp == pytest.approx(QUICK.kp * 2 / 5)


def test_a_record_without_a_clear_delay_keeps_the_delay_in_use():
    rng = np.random.default_rng(3)
    n = 3000
    q = 0.3 * np.sin(np.cumsum(rng.normal(0, 0.02, (n, 8)), axis=0))  # wandering, unrelated to the activations
    _, a = _synthetic_babble(0, n=n, seed=4)
    lines = []
    s = LearnerSession(QUICK, log=lines.append)
    s.delay_ticks = 2  # as an earlier babbling run measured it
    s.learn_babble(Segment("babble", 0, 0.01 * np.arange(n), q, a))
    assert s.delay is not None and not s.delay.clear and s.delay_ticks == 2
    assert any("no clear command delay" in m and "keeping 2 tick(s)" in m for m in lines)


def test_a_record_too_short_to_measure_keeps_the_delay_in_use():
    lines = []
    rig = InProcessRig(QUICK, PlantConfig(command_delay_s=0.02), rest_s=0.2, log=lines.append)
    rig.babble(3.0, seed=1)
    assert rig.session.delay is None and rig.session.delay_ticks == 0
    assert any("command delay not estimated" in m and "too short" in m for m in lines)
    with pytest.raises(ValueError, match="delay_ticks"):
        dataclasses.replace(QUICK, delay_ticks=-2).validate()


def test_a_short_babbling_run_on_the_default_plant_does_not_change_the_gains():
    lines = []
    rig = InProcessRig(QUICK, PlantConfig(seed=2), rest_s=0.2, log=lines.append)
    rig.babble(10.0, seed=2)
    s = rig.session
    assert s.delay is not None and s.delay.record_ticks < MIN_RELIABLE_TICKS and not s.delay.reliable
    assert 0.0 <= s.delay.confidence <= 1.0
    assert s.delay_ticks == 0 and s.feedback_config() == QUICK.feedback_config()
    assert any("too short a record to rely on" in m and "keeping 0 tick(s)" in m and "confidence" in m
               for m in lines), lines
    s.delay_ticks = 2  # as a longer, earlier run measured it: a short one keeps it
    s.learn_babble(rig.session.dataset.segments[0])
    assert s.delay_ticks == 2


def test_the_confidence_is_the_share_of_joints_that_agree():
    q, a = _synthetic_babble(2)
    est = estimate_delay(q, a)
    assert est.confidence == 1.0 and est.record_ticks == len(q) and est.reliable
