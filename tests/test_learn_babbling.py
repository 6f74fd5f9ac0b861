"""Babbling schedule: range, hold statistics, determinism, bad settings."""
import numpy as np
import pytest

from g2p_learner.babbling import BabbleConfig, BabbleSchedule


def _run(schedule: BabbleSchedule, duration_s: float, dt_s: float = 0.01) -> np.ndarray:
    return np.array([schedule.activation(k * dt_s) for k in range(int(duration_s / dt_s))])


def _holds(series: np.ndarray, dt_s: float) -> np.ndarray:
    """Lengths (s) of the runs of equal values of one motor, without the first and last run."""
    change = np.flatnonzero(np.diff(series) != 0)
    return np.diff(change) * dt_s


def test_values_uniform_in_range():
    cfg = BabbleConfig(low=0.2, high=0.8)
    acts = _run(BabbleSchedule(12, cfg, seed=1), 300.0)
    assert acts.shape == (30000, 12)
    assert acts.min() >= 0.2 and acts.max() <= 0.8
    # Distinct held values of one motor are uniform: mean and variance of U(0.2, 0.8).
    values = np.concatenate([np.unique(acts[:, m]) for m in range(12)])
    assert abs(values.mean() - 0.5) < 0.02
    assert abs(values.var() - 0.6**2 / 12) < 0.005


def test_uniform_holds_between_bounds_with_the_right_mean():
    cfg = BabbleConfig(hold="uniform", hold_min_s=0.1, hold_max_s=0.5)
    dt = 0.001
    acts = _run(BabbleSchedule(3, cfg, seed=2), 200.0, dt)
    holds = np.concatenate([_holds(acts[:, m], dt) for m in range(3)])
    assert holds.size > 1000
    assert holds.min() >= 0.1 - 2 * dt and holds.max() <= 0.5 + 2 * dt
    assert abs(holds.mean() - 0.3) < 0.01


def test_exponential_holds_are_clipped_and_have_about_the_mean():
    cfg = BabbleConfig(hold="exponential", hold_min_s=0.02, hold_max_s=2.0, hold_mean_s=0.3)
    dt = 0.001
    acts = _run(BabbleSchedule(4, cfg, seed=3), 300.0, dt)
    holds = np.concatenate([_holds(acts[:, m], dt) for m in range(4)])
    assert holds.min() >= 0.02 - 2 * dt and holds.max() <= 2.0 + 2 * dt
    assert 0.26 < holds.mean() < 0.34


def test_motors_switch_independently():
    acts = _run(BabbleSchedule(12, BabbleConfig(), seed=4), 60.0)
    switches = np.diff(acts, axis=0) != 0
    together = np.mean(np.all(switches[switches.any(axis=1)], axis=1))
    assert together < 0.05


def test_same_seed_same_schedule_different_seed_different():
    a = _run(BabbleSchedule(12, BabbleConfig(), seed=7), 20.0)
    b = _run(BabbleSchedule(12, BabbleConfig(), seed=7), 20.0)
    c = _run(BabbleSchedule(12, BabbleConfig(), seed=8), 20.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_schedule_depends_on_time_not_on_call_pattern():
    """Asking at fewer times (e.g. a slower control rate) sees the same underlying schedule."""
    fine = BabbleSchedule(12, BabbleConfig(), seed=9)
    coarse = BabbleSchedule(12, BabbleConfig(), seed=9)
    fine_vals = {round(k * 0.01, 6): fine.activation(k * 0.01) for k in range(2000)}
    for k in range(0, 2000, 5):
        np.testing.assert_array_equal(coarse.activation(k * 0.01), fine_vals[round(k * 0.01, 6)])


def test_time_going_back_is_refused():
    s = BabbleSchedule(12, BabbleConfig(), seed=0)
    s.activation(1.0)
    with pytest.raises(ValueError, match="went back"):
        s.activation(0.5)


@pytest.mark.parametrize("kwargs, match", [
    ({"low": 0.6, "high": 0.5}, "range"),
    ({"high": 1.5}, "range"),
    ({"hold": "gaussian"}, "hold distribution"),
    ({"hold_min_s": 0.0}, "holds"),
    ({"hold_min_s": 0.5, "hold_max_s": 0.1}, "holds"),
    ({"hold_mean_s": -1.0}, "hold_mean_s"),
])
def test_bad_settings_refused_with_reason(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BabbleSchedule(12, BabbleConfig(**kwargs), seed=0)
