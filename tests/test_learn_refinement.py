"""Refinement core: the RMSE over the last half, map inputs and the feedback law."""
import numpy as np
import pytest

from g2p_learner.components.answer_shaping import nearest_nonnegative
from g2p_learner.inverse_map import InverseMaps, MapConfig
from g2p_learner.refinement import (
    FeedbackConfig,
    TrialController,
    TrialLog,
    map_inputs,
    rmse_last_half,
)


def test_rmse_counts_only_the_last_half():
    t = np.arange(0, 10, 0.01)
    desired = np.zeros((t.size, 8))
    measured = np.zeros((t.size, 8))
    measured[t < 5.0] = 1.0  # a big start-up error that must not count
    measured[t >= 5.0, 3] = 0.02 * np.where(np.arange((t >= 5.0).sum()) % 2, 1, -1)
    rmse = rmse_last_half(t, desired, measured, duration_s=10.0)
    np.testing.assert_allclose(rmse[3], 0.02)
    np.testing.assert_allclose(np.delete(rmse, 3), 0.0)


def test_rmse_of_a_sine_error():
    t = np.arange(0, 20, 0.001)
    err = 0.1 * np.sin(2 * np.pi * t)
    rmse = rmse_last_half(t, err[:, None], np.zeros((t.size, 1)))
    np.testing.assert_allclose(rmse, 0.1 / np.sqrt(2), rtol=1e-3)


def test_rmse_bad_input():
    with pytest.raises(ValueError, match="shape"):
        rmse_last_half(np.arange(3.0), np.zeros((3, 8)), np.zeros((3, 7)))
    with pytest.raises(ValueError, match="without samples"):
        rmse_last_half(np.zeros(0), np.zeros((0, 8)), np.zeros((0, 8)))


def test_map_inputs_layout():
    q, qd, qdd = np.arange(8.0), 10 + np.arange(8.0), 20 + np.arange(8.0)
    x = map_inputs(q, qd, qdd)
    np.testing.assert_array_equal(x[2], [4, 5, 14, 15, 24, 25])  # hl: joints 4, 5


class _Probe(InverseMaps):
    """Maps that record what they are asked (the controller's arithmetic is what is tested)."""

    def __init__(self):
        super().__init__(MapConfig(hidden=2))
        self.seen = []

    def predict(self, x):
        self.seen.append(x.copy())
        return np.full((4, 3), 0.5)


def _sample(t):
    return np.full(8, 0.1 * t), np.full(8, 0.1), np.zeros(8)


def test_the_task_is_sampled_twice_per_tick():
    # Now (returned and the reference now) and lead_s ahead; the first tick's start offset reuses "now".
    calls = []

    def counting(t):
        calls.append(t)
        return _sample(t)

    ctl = TrialController(_Probe(), counting, FeedbackConfig(start_blend_s=1.0), dt_s=0.01, lead_s=0.05)
    for k in range(5):
        calls.clear()
        _, desired = ctl.step(0.01 * k, np.full(8, 0.02))
        assert calls == [0.01 * k, 0.01 * k + 0.05]
        np.testing.assert_array_equal(desired[0], _sample(0.01 * k)[0])


def test_feedback_law_and_switch():
    fb = FeedbackConfig(enabled=True, kp=100.0, kv=0.0, ki=0.0, start_blend_s=0.0)
    probe = _Probe()
    ctl = TrialController(probe, _sample, fb, dt_s=0.01, lead_s=0.05)
    act, desired = ctl.step(1.0, np.full(8, 0.05))  # error e = 0.1 - 0.05 = 0.05
    assert act.shape == (12,)
    np.testing.assert_allclose(desired[0], 0.1)
    x = probe.seen[-1]
    np.testing.assert_allclose(x[:, 0], 0.1 * 1.05)  # position input is the desired one, ahead
    np.testing.assert_allclose(x[:, 2], 0.1)  # velocity input: the desired one
    np.testing.assert_allclose(x[:, 4], 100.0 * 0.05)  # acceleration input + kp e
    off = _Probe()
    fb_off = FeedbackConfig(enabled=False, kp=100.0, start_blend_s=0.0)
    ctl = TrialController(off, _sample, fb_off, dt_s=0.01, lead_s=0.0)
    ctl.step(1.0, np.full(8, 0.05))
    np.testing.assert_allclose(off.seen[-1][:, 4], 0.0)
    np.testing.assert_allclose(off.seen[-1][:, 0], 0.1)


def test_start_blend_begins_at_the_measured_pose_and_joins_the_task():
    probe = _Probe()
    ctl = TrialController(probe, _sample, FeedbackConfig(enabled=False, start_blend_s=1.0), dt_s=0.01, lead_s=0.0)
    ctl.step(0.0, np.full(8, 0.3))  # the legs rest 0.3 rad away from the task's start (0)
    np.testing.assert_allclose(probe.seen[-1][:, 0], 0.3)
    q = ctl.reference(0.5)[0]
    np.testing.assert_allclose(q, 0.05 + 0.15, atol=1e-12)  # half way: half the offset left
    q = ctl.reference(1.0)[0]
    np.testing.assert_allclose(q, 0.1)
    # Continuous velocity: numerical derivative of the blended reference matches its velocity.
    h = 1e-5
    np.testing.assert_allclose((ctl.reference(0.3 + h)[0] - ctl.reference(0.3 - h)[0]) / (2 * h),
                               ctl.reference(0.3)[1], rtol=1e-5)


def test_trial_log_segment_and_rmse():
    log = TrialLog()
    for k in range(100):
        log.add(0.01 * k, np.full(8, 0.01), np.zeros(8), np.full(12, 0.2))
    seg = log.segment("trial", 3)
    assert len(seg) == 100 and seg.index == 3
    np.testing.assert_allclose(log.rmse(1.0), 0.01)


def test_bad_gains_refused():
    with pytest.raises(ValueError, match="kp"):
        FeedbackConfig(kp=-1.0).validate()


class _Babble:
    """A babbling schedule stand-in that gives a recognisable activation and records its calls."""

    def __init__(self):
        self.calls = []

    def activation(self, t_s):
        self.calls.append(t_s)
        return np.full(12, 0.77)


def _still(t):
    return np.full(8, 0.5), np.zeros(8), np.zeros(8)


def test_a_stuck_leg_babbles_free_then_blends_back_into_the_task():
    fb = FeedbackConfig(kp=100.0, kv=10.0, start_blend_s=1.0, stuck_error=0.3, stuck_time_s=0.5, recover_max_s=2.0)
    ends = np.tile([[-1.0, 1.0]], (8, 1))  # inner part: -0.7 .. 0.7
    babble = _Babble()
    ctl = TrialController(_Probe(), _still, fb, dt_s=0.01, lead_s=0.0, joint_ends=ends, babble=babble)
    q = np.full(8, 0.5)
    act, _ = ctl.step(0.0, q)
    q_stuck = q.copy()
    q_stuck[2:4] = 0.95  # leg fr pressed against its ends, 0.45 rad from its reference
    t, acts = 0.0, []
    for _ in range(300):
        t += 0.01
        act, _ = ctl.step(t, q_stuck)
        acts.append(act)
    acts = np.array(acts)
    fr = slice(3, 6)  # fr's tendons
    assert ctl.recoveries >= 1
    assert np.all(acts[:45, fr] == 0.5)  # stuck, but not yet for 0.5 s: the maps' answer
    assert np.all(acts[60:150, fr] == 0.77)  # then babbling, for up to recover_max_s
    np.testing.assert_array_equal(np.delete(acts, [3, 4, 5], axis=1), 0.5)  # the other legs never babble
    # Still outside the inner part after recover_max_s: the leg gives up for now and follows again,
    # its reference starting where it is.
    n_calls = len(babble.calls)
    assert n_calls > 0
    q_free = q.copy()
    q_free[2:4] = 0.6
    ctl2 = TrialController(_Probe(), _still, fb, dt_s=0.01, lead_s=0.0, joint_ends=ends, babble=_Babble())
    ctl2.step(0.0, q)
    t = 0.0
    for _ in range(120):  # 1.2 s stuck: a recovery starts
        t += 0.01
        ctl2.step(t, q_stuck)
    assert ctl2.recoveries == 1
    for _ in range(30):  # back in the inner part: the recovery ends, the reference restarts from there
        t += 0.01
        act, _ = ctl2.step(t, q_free)
    assert np.all(act[3:6] == 0.5)
    ref = ctl2.reference(t)[0][2:4]
    assert np.all((ref > 0.52) & (ref < 0.65))  # on its way from where the leg came free to the task
    np.testing.assert_allclose(ctl2.reference(t + 1.0)[0][2:4], 0.5, atol=1e-9)  # the task again after the blend
    # Stuck from t = 0.01 s, babbling from 0.5 s of it to 1.2 s: 0.7 s of one leg in a recovery.
    assert ctl2.recoveries == 1 and ctl2.recovery_s == pytest.approx(0.7, abs=0.015)


def test_no_recovery_without_feedback_or_when_switched_off():
    ends = np.tile([[-1.0, 1.0]], (8, 1))
    for fb in (FeedbackConfig(enabled=False, start_blend_s=0.0), FeedbackConfig(recover=False, start_blend_s=0.0)):
        babble = _Babble()
        ctl = TrialController(_Probe(), _still, fb, dt_s=0.01, lead_s=0.0, joint_ends=ends, babble=babble)
        for k in range(300):
            act, _ = ctl.step(k * 0.01, np.full(8, 0.95))
        assert ctl.recoveries == 0 and not babble.calls
        np.testing.assert_array_equal(act, 0.5)
    with pytest.raises(ValueError, match="stuck_error"):
        FeedbackConfig(stuck_error=0.0).validate()


class _TurningMaps(InverseMaps):
    """Maps whose first output grows with the hip's acceleration input up to ``peak`` and then falls
    back (as a fitted map can beyond its data); the other outputs stay at 0.1."""

    def __init__(self, peak):
        super().__init__(MapConfig(hidden=2))
        self.peak = peak

    def _answer(self, a):
        u = np.where(a <= self.peak, a, 2 * self.peak - a) / 100.0
        return np.stack([u, np.full_like(u, 0.1), np.full_like(u, 0.1)], axis=-1)

    def predict(self, x):
        return np.clip(self._answer(x[:, 4]), 0.0, 1.0)

    def predict_batch(self, X, clip=True, clip_inputs=False):
        out = self._answer(X[..., 4])
        return np.clip(out, 0.0, 1.0) if clip else out


def _level(t):
    return np.full(8, 0.1), np.zeros(8), np.zeros(8)


def _answer_to_error(maps, **kw):
    """Activations of one tick 0.1 rad below the reference, with kp 1000: a demand of 100 rad/s^2."""
    fb = FeedbackConfig(kp=1000.0, kv=0.0, ki=0.0, start_blend_s=0.0, recover=False, cocontract=False, **kw)
    ctl = TrialController(maps, _level, fb, dt_s=0.01, lead_s=0.0)
    act, _ = ctl.step(1.0, np.zeros(8))
    return act.reshape(4, 3), ctl


def test_an_answer_that_turns_back_is_held_at_its_peak():
    act, ctl = _answer_to_error(_TurningMaps(peak=50.0))  # the defaults: 8 steps, from 30 rad/s^2
    np.testing.assert_allclose(act[:, 0], 0.5)  # the peak, at half the demand (the whole one gives 0)
    np.testing.assert_allclose(act[:, 1:], 0.1)
    assert ctl.held == 4
    off, ctl = _answer_to_error(_TurningMaps(peak=50.0), monotone_steps=0)
    np.testing.assert_allclose(off[:, 0], 0.0, atol=1e-12)
    assert ctl.held == 0
    # Below monotone_above the maps answer the whole demand at once.
    below, ctl = _answer_to_error(_TurningMaps(peak=50.0), monotone_above=150.0)
    np.testing.assert_allclose(below[:, 0], 0.0, atol=1e-12)
    assert ctl.held == 0


def test_an_answer_that_keeps_growing_is_the_maps_own():
    maps = _TurningMaps(peak=1000.0)
    act, ctl = _answer_to_error(maps)
    np.testing.assert_array_equal(act, maps.predict(np.full((4, 6), 100.0)))
    assert ctl.held == 0


def test_bad_monotone_settings_refused():
    for bad in (-1, 1.5, 65):
        with pytest.raises(ValueError, match="monotone_steps"):
            FeedbackConfig(monotone_steps=bad).validate()
    with pytest.raises(ValueError, match="monotone_above"):
        FeedbackConfig(monotone_above=float("nan")).validate()


_A = 500.0 * np.array([[-1.0, 1.0, -1.0], [1.0, 0.0, -1.0]])  # tendon tensions -> joint accelerations (hip, knee)


class _LinearMaps(InverseMaps):
    """Maps that answer a demanded acceleration with the least-norm tensions of a tendon matrix
    whose co-contraction direction is (1, 2, 1), around a resting answer of 0.05, 0.1, 0.05."""

    def __init__(self):
        super().__init__(MapConfig(hidden=2))
        self.J = np.linalg.pinv(_A)

    def predict_batch(self, X, clip=True, clip_inputs=False):
        out = np.array([0.05, 0.1, 0.05]) + X[..., 4:6] @ self.J.T
        return np.clip(out, 0.0, 1.0) if clip else out

    def predict(self, x):
        return self.predict_batch(x[:, None])[:, 0]

    def predict_slopes(self, x):
        slopes = np.zeros((4, 3, 6))
        slopes[:, :, 4:6] = self.J
        return self.predict_batch(x[:, None], clip=False)[:, 0], slopes


def test_a_negative_tension_is_lifted_by_co_contraction_keeping_the_torques():
    maps = _LinearMaps()
    fb = FeedbackConfig(kp=1000.0, kv=0.0, ki=0.0, start_blend_s=0.0, recover=False)  # cocontract by default
    ctl = TrialController(maps, _level, fb, dt_s=0.01, lead_s=0.0)
    act, _ = ctl.step(1.0, np.zeros(8))  # 0.1 rad below: a demand of 100 rad/s^2 at hip and knee
    act = act.reshape(4, 3)
    raw = np.array([0.05, 0.1, 0.05]) + maps.J @ [100.0, 100.0]
    assert raw.min() < 0  # the maps alone ask for a negative tension ...
    assert act.min() >= 0 and np.isclose(act.min(), 0.0, atol=1e-9)  # ... lifted just to zero
    for leg in range(4):
        # The same joint accelerations, up to the ridge's small pull toward the raw answer, ...
        np.testing.assert_allclose(_A @ act[leg], _A @ raw, rtol=2e-3)
        # ... by a change along the co-contraction direction.
        change = act[leg] - raw
        np.testing.assert_allclose(change / np.linalg.norm(change), np.array([1.0, 2.0, 1.0]) / np.sqrt(6.0), atol=1e-3)
    assert ctl.lifted == 4
    plain = TrialController(_LinearMaps(), _level, FeedbackConfig(kp=1000.0, kv=0.0, ki=0.0, start_blend_s=0.0,
                                                                    recover=False, cocontract=False),
                            dt_s=0.01, lead_s=0.0)
    act, _ = plain.step(1.0, np.zeros(8))
    np.testing.assert_allclose(act.reshape(4, 3)[0], np.clip(raw, 0.0, 1.0))
    assert plain.lifted == 0


def _kkt_violation(a, answer, slopes, ridge=1e-4):
    """How far ``a`` is from the optimum of nearest_nonnegative's problem (0 at the optimum)."""
    f = np.linalg.pinv(slopes)
    h = f.T @ f + ridge * float((f * f).sum()) * np.eye(3)
    grad = 2.0 * h @ (a - answer)
    scale = np.abs(grad).max() + np.abs(h).max() * 1e-6
    free = a > 1e-12
    # Free tensions: no downhill step; tensions at zero: the downhill step would make them negative.
    return max(np.abs(grad[free]).max(initial=0.0), (-grad[~free]).max(initial=0.0)) / scale


def test_nearest_nonnegative_is_the_constrained_optimum():
    rng = np.random.default_rng(3)
    for _ in range(300):
        slopes = rng.normal(size=(3, 2)) * 0.01
        answer = rng.normal(size=3) * 0.1
        a = nearest_nonnegative(answer, slopes)
        assert a.shape == (3,) and (a >= 0.0).all()
        if (answer >= 0.0).all():
            np.testing.assert_allclose(a, answer, atol=1e-12)  # nothing to change
            continue
        assert _kkt_violation(a, answer, slopes) < 1e-6
        # No non-negative point nearby does better.
        f = np.linalg.pinv(slopes)
        w = 1e-4 * float((f * f).sum())

        others = np.clip(a + rng.normal(size=(500, 3)) * 0.02, 0.0, None)
        d_best, d_others = a - answer, others - answer
        best_cost = np.sum((f @ d_best) ** 2) + w * np.sum(d_best * d_best)
        other_costs = np.sum((d_others @ f.T) ** 2, axis=1) + w * np.sum(d_others * d_others, axis=1)
        assert best_cost <= other_costs.min() + 1e-12


def test_nearest_nonnegative_keeps_more_of_the_torques_than_clipping_where_co_contraction_is_mixed():
    # A leg whose tendons' no-acceleration direction is (1, -1, 2): no lift along it clears two
    # negative tensions at once, so the earlier lift left such answers to the clip.
    a_mat = 400.0 * np.array([[1.0, 1.0, 0.0], [0.0, 2.0, 1.0]])
    assert np.allclose(a_mat @ [1.0, -1.0, 2.0], 0.0)
    slopes = np.linalg.pinv(a_mat)
    answer = np.array([-0.04, 0.12, -0.03])
    best = nearest_nonnegative(answer, slopes)
    assert (best >= 0.0).all()
    want = a_mat @ answer
    assert np.linalg.norm(a_mat @ best - want) < 0.5 * np.linalg.norm(a_mat @ np.clip(answer, 0.0, None) - want)


def test_the_controller_replaces_negative_answers_with_the_nearest_nonnegative():
    maps = _LinearMaps()
    ctl = TrialController(maps, _level, FeedbackConfig(kp=1000.0, kv=0.0, ki=0.0, start_blend_s=0.0, recover=False),
                          dt_s=0.01, lead_s=0.0)
    act, _ = ctl.step(1.0, np.zeros(8))
    raw = np.array([0.05, 0.1, 0.05]) + maps.J @ [100.0, 100.0]
    want = nearest_nonnegative(raw, maps.J)
    np.testing.assert_allclose(act.reshape(4, 3), np.tile(want, (4, 1)), atol=1e-12)


def test_nearest_nonnegative_without_a_view_of_the_accelerations_clips():
    answer = np.array([-0.1, 0.2, 0.05])
    np.testing.assert_array_equal(nearest_nonnegative(answer, np.zeros((3, 2))), [0.0, 0.2, 0.05])
    in_line = np.array([[1.0, 2.0], [0.5, 1.0], [-1.0, -2.0]]) * 0.01  # both slopes along one direction
    np.testing.assert_array_equal(nearest_nonnegative(answer, in_line), [0.0, 0.2, 0.05])
    np.testing.assert_array_equal(nearest_nonnegative(answer, np.full((3, 2), np.nan)), [0.0, 0.2, 0.05])


def test_a_larger_cocontract_ridge_stays_nearer_the_maps_answer_and_ends_at_the_clip():
    rng = np.random.default_rng(11)
    ridges = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)
    cases = 0
    while cases < 100:
        slopes = rng.normal(size=(3, 2)) * 0.01
        answer = rng.normal(size=3) * 0.1
        if (answer >= 0.0).all():
            continue
        cases += 1
        f = np.linalg.pinv(slopes)
        near, miss = [], []
        for ridge in ridges:
            a = nearest_nonnegative(answer, slopes, ridge)
            assert (a >= 0.0).all() and _kkt_violation(a, answer, slopes, ridge) < 1e-6
            near.append(np.linalg.norm(a - answer))
            miss.append(np.linalg.norm(f @ (a - answer)))
        # Along the ridge, the change in tensions never grows and the acceleration miss never shrinks.
        near, miss = np.array(near), np.array(miss)
        assert np.all(np.diff(near) <= 1e-9 * near[:-1] + 1e-12), near
        assert np.all(np.diff(miss) >= -1e-9 * miss[1:] - 1e-12), miss
        # A huge ridge weighs only the change in tensions: the nearest non-negative point, the clip.
        np.testing.assert_allclose(nearest_nonnegative(answer, slopes, 1e9), np.maximum(answer, 0.0), atol=1e-6)


def test_the_controller_uses_its_cocontract_ridge():
    raw = np.array([0.05, 0.1, 0.05]) + np.linalg.pinv(_A) @ [100.0, 100.0]
    for ridge in (1e-4, 0.3):
        fb = FeedbackConfig(kp=1000.0, kv=0.0, ki=0.0, start_blend_s=0.0, recover=False, cocontract_ridge=ridge)
        maps = _LinearMaps()
        act, _ = TrialController(maps, _level, fb, dt_s=0.01, lead_s=0.0).step(1.0, np.zeros(8))
        np.testing.assert_allclose(act.reshape(4, 3), np.tile(nearest_nonnegative(raw, maps.J, ridge), (4, 1)),
                                   atol=1e-12)
    # The two ridges give different answers here, so the check above tells them apart.
    assert np.abs(nearest_nonnegative(raw, maps.J, 1e-4) - nearest_nonnegative(raw, maps.J, 0.3)).max() > 1e-3


def test_bad_cocontract_ridge_refused():
    for bad in (0.0, -1e-4, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="cocontract_ridge"):
            FeedbackConfig(cocontract_ridge=bad).validate()
