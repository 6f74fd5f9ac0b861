"""Pure tests of the trot and orbit tasks: shapes, phases, derivatives, continuity, limits, bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from g2p_common.names import JOINT_NAMES, leg_joint_indices
from trajectory_gen.tasks import (
    N_FEATURES,
    JointLimits,
    OrbitTask,
    PeriodicCubicSpline,
    TaskError,
    TrotTask,
    make_task,
)

T = 3.6
FEATURES = (1.0, 0.8, 1.2, 0.9, 1.1, 0.7, 1.0, 1.3, 0.6, 1.0)


def leg(q: np.ndarray, name: str) -> np.ndarray:
    return q[..., list(leg_joint_indices(name))]


def test_trot_defaults_follow_the_documented_formula():
    task = make_task("trot")
    t = np.linspace(0.0, 2 * T, 1001)
    q, _, _ = task.sample(t)
    w = 2 * math.pi / T
    np.testing.assert_allclose(leg(q, "fl")[:, 0], 0.0 + 0.5 * np.sin(w * t), atol=1e-12)
    np.testing.assert_allclose(leg(q, "fl")[:, 1], 0.8 + 0.5 * np.sin(w * t - math.pi / 2), atol=1e-12)
    assert q.shape == (t.size, len(JOINT_NAMES))


@pytest.mark.parametrize("kind", ["trot", "orbit"])
def test_diagonal_pairs_in_step_and_half_a_cycle_apart(kind):
    task = make_task(kind, features=FEATURES)
    t = np.linspace(0.0, T, 777)
    q, qd, qdd = task.sample(t)
    for arr in (q, qd, qdd):
        np.testing.assert_array_equal(leg(arr, "fl"), leg(arr, "hr"))
        np.testing.assert_array_equal(leg(arr, "fr"), leg(arr, "hl"))
    q_half, _, _ = task.sample(t + T / 2)
    np.testing.assert_allclose(leg(q_half, "fr"), leg(q, "fl"), atol=1e-12)
    # The two pairs really differ (not a trivially equal output).
    assert np.abs(leg(q, "fr") - leg(q, "fl")).max() > 0.5


def test_trot_knee_lags_the_hip_by_phase_lag():
    lag = 0.7
    task = TrotTask(T, (0.4, 0.3), (0.0, 0.9), lag)
    t = np.linspace(0.0, T, 500)
    q, _, _ = task.sample(t)
    q_later, _, _ = task.sample(t + lag * T / (2 * math.pi))
    hip_norm = (leg(q, "fl")[:, 0] - 0.0) / 0.4
    knee_later_norm = (leg(q_later, "fl")[:, 1] - 0.9) / 0.3
    np.testing.assert_allclose(knee_later_norm, hip_norm, atol=1e-12)


@pytest.mark.parametrize("kind", ["trot", "orbit"])
def test_derivatives_match_finite_differences(kind):
    task = make_task(kind, period_s=2.0, features=FEATURES)
    t = np.linspace(0.013, 3.99, 300)  # off the orbit knots, where the jerk jumps
    eps = 1e-5
    q_p, qd_p, _ = task.sample(t + eps)
    q_m, qd_m, _ = task.sample(t - eps)
    _, qd, qdd = task.sample(t)
    np.testing.assert_allclose((q_p - q_m) / (2 * eps), qd, atol=1e-6)
    np.testing.assert_allclose((qd_p - qd_m) / (2 * eps), qdd, atol=1e-4)


@pytest.mark.parametrize("kind", ["trot", "orbit"])
def test_exactly_periodic(kind):
    task = make_task(kind, features=FEATURES)
    t = np.linspace(-1.0, 5.0, 401)
    for a, b in zip(task.sample(t), task.sample(t + 3 * T), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_orbit_passes_through_the_feature_scaled_ellipse_points():
    amp, off, lag = np.array([0.4, 0.5]), np.array([0.1, 0.85]), math.pi / 2
    task = OrbitTask(FEATURES, T, amp, off, lag)
    k = np.arange(N_FEATURES)
    theta = 2 * math.pi * k / N_FEATURES
    q, _, _ = task.sample(k * T / N_FEATURES)
    fl = leg(q, "fl")
    expected = off + np.array(FEATURES)[:, None] * amp * np.stack([np.sin(theta), -np.cos(theta)], axis=1)
    np.testing.assert_allclose(fl, expected, atol=1e-12)
    # Each feature scales its point's radius from the centre, in units of the ellipse's radius.
    radius = np.linalg.norm((fl - off) / amp, axis=1)
    np.testing.assert_allclose(radius, FEATURES, atol=1e-12)


def test_orbit_is_c2_at_every_knot_and_across_the_wrap():
    task = make_task("orbit", features=FEATURES)
    knots = np.arange(N_FEATURES + 1) * T / N_FEATURES  # includes t = T (the wrap)
    eps = 1e-9
    left = task.sample(knots - eps)
    right = task.sample(knots + eps)
    for name, a, b, tol in zip(("q", "qd", "qdd"), left, right, (1e-8, 1e-7, 1e-6), strict=True):
        assert np.abs(a - b).max() < tol, name
    # The third derivative does jump (a cubic spline), so the test above is not vacuous.
    d = 1e-4
    jerk_l = (task.sample(knots[1] - d)[2] - task.sample(knots[1] - 2 * d)[2]) / d
    jerk_r = (task.sample(knots[1] + 2 * d)[2] - task.sample(knots[1] + d)[2]) / d
    assert np.abs(jerk_l - jerk_r).max() > 1e-3


def test_orbit_with_unit_features_approximates_the_trot():
    t = np.linspace(0.0, T, 2001)
    q_orbit, _, _ = make_task("orbit").sample(t)
    q_trot, _, _ = make_task("trot").sample(t)
    assert np.abs(q_orbit - q_trot).max() < 2e-3


def test_spline_extremes_are_exact():
    rng = np.random.default_rng(3)
    spline = PeriodicCubicSpline(rng.normal(size=(10, 4)), 2.0)
    pos, _, _ = spline(np.linspace(0.0, 2.0, 400_001))
    ext = spline.extremes()
    np.testing.assert_allclose(ext[:, 0], pos.min(axis=0), atol=1e-9)
    np.testing.assert_allclose(ext[:, 1], pos.max(axis=0), atol=1e-9)
    # The spline overshoots its knot values somewhere, so extremes are more than the knots.
    knots = spline(np.arange(10) * 0.2)[0]
    assert np.any(ext[:, 1] > knots.max(axis=0) + 1e-3)


def test_cycle_layout():
    cycle = make_task("trot").cycle(360)
    assert cycle.times_s[0] == 0.0
    assert cycle.times_s[-1] < cycle.period_s
    np.testing.assert_allclose(np.diff(cycle.times_s), T / 360, atol=1e-12)
    assert cycle.q.shape == cycle.qd.shape == cycle.qdd.shape == (360, 8)
    assert cycle.kind == "trot"


def test_default_tasks_fit_the_hard_stops():
    for kind in ("trot", "orbit"):
        make_task(kind).check_limits(JointLimits())


@pytest.mark.parametrize("kwargs, words", [
    (dict(kind="trot", amplitude=(1.0, 0.5)), ["hip", "[-0.9, 0.9]"]),
    (dict(kind="trot", offset=(0.0, 0.2)), ["knee"]),
    (dict(kind="orbit", features=(1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)), ["hip"]),
    (dict(kind="trot", limits=JointLimits((-0.4, 0.4), (-0.05, 1.8))), ["hip", "reduce amplitude"]),
])
def test_tasks_leaving_the_joint_ranges_are_rejected_with_a_reason(kwargs, words):
    with pytest.raises(TaskError) as err:
        make_task(**kwargs)
    for w in words:
        assert w in str(err.value)


def test_orbit_rejected_when_only_the_spline_overshoot_leaves_the_range():
    # Knot values stay inside [-0.5, 0.5] on the hip; the interpolated curve goes beyond.
    features = FEATURES
    task = make_task("orbit", features=features)
    hip_knots = task.control_points[:, 0]
    hip_max = task.leg_extremes()[0, 1]
    assert hip_max > hip_knots.max() + 1e-4
    limit = float(hip_knots.max() + hip_max) / 2
    with pytest.raises(TaskError, match="hip"):
        make_task("orbit", features=features, limits=JointLimits((-1.0, limit), (-0.05, 1.8)))


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="walk"), "unknown task 'walk'"),
    (dict(kind="trot", period_s=0.0), "period"),
    (dict(kind="trot", period_s=float("nan")), "period"),
    (dict(kind="trot", period_s=-1.0), "period"),
    (dict(kind="trot", amplitude=(0.5,)), "amplitude needs 2"),
    (dict(kind="trot", amplitude=(0.5, 0.5, 0.5)), "amplitude needs 2"),
    (dict(kind="trot", amplitude=(-0.1, 0.5)), ">= 0"),
    (dict(kind="trot", offset=(float("inf"), 0.8)), "finite"),
    (dict(kind="trot", phase_lag=float("nan")), "phase_lag"),
    (dict(kind="orbit", features=(1.0,) * 9), "10 features"),
    (dict(kind="orbit", features=(1.0,) * 9 + (float("nan"),)), "finite"),
    (dict(kind="orbit", features=(1.0,) * 9 + (-0.5,)), ">= 0"),
])
def test_bad_parameters_are_rejected(kwargs, match):
    with pytest.raises(TaskError, match=match):
        make_task(**kwargs)


def test_bad_limits_and_sample_inputs():
    with pytest.raises(TaskError, match="low < high"):
        JointLimits((0.5, -0.5), (0.0, 1.0))
    task = make_task("trot")
    with pytest.raises(TaskError, match="finite"):
        task.sample(float("nan"))
    with pytest.raises(TaskError, match="at least 4"):
        task.cycle(3)


def test_scalar_and_vector_samples_agree():
    task = make_task("orbit", features=FEATURES)
    q, _qd, qdd = task.sample(1.1)
    assert q.shape == (8,)
    qv, _qdv, qddv = task.sample(np.array([1.1]))
    np.testing.assert_array_equal(q, qv[0])
    np.testing.assert_array_equal(qdd, qddv[0])


def test_default_limits_are_the_simulated_robots_hard_stops():
    from quad_sim_driver.model import QuadDimensions

    dims = QuadDimensions()
    limits = JointLimits()
    assert limits.hip_rad == tuple(dims.hip_range_rad)
    assert limits.knee_rad == tuple(dims.knee_range_rad)
    assert limits.joint_range().shape == (len(JOINT_NAMES), 2)


def test_generator_config_checks():
    from trajectory_gen.trajectory_node import GeneratorConfig, build_task

    assert build_task(GeneratorConfig()).kind == "trot"
    with pytest.raises(TaskError, match="points_per_cycle"):
        build_task(GeneratorConfig(points_per_cycle=100))
    with pytest.raises(TaskError, match="hip_limits needs 2"):
        build_task(GeneratorConfig(hip_limits=(0.5,)))
    with pytest.raises(TaskError, match="knee range"):
        build_task(GeneratorConfig(knee_limits=(0.5, 1.8)))
