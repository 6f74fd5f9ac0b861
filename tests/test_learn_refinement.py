"""Refinement core: the RMSE over the last half, map inputs and the feedback law."""
import numpy as np
import pytest

from g2p_learner.inverse_map import InverseMaps, MapConfig
from g2p_learner.refinement import FeedbackConfig, TrialController, TrialLog, map_inputs, rmse_last_half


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


def test_feedback_law_and_switch():
    fb = FeedbackConfig(enabled=True, kp=100.0, kv=0.0, kp_vel=2.0, ki=0.0, start_blend_s=0.0)
    probe = _Probe()
    ctl = TrialController(probe, _sample, fb, dt_s=0.01, lead_s=0.05)
    act, desired = ctl.step(1.0, np.full(8, 0.05))  # error e = 0.1 - 0.05 = 0.05
    assert act.shape == (12,)
    np.testing.assert_allclose(desired[0], 0.1)
    x = probe.seen[-1]
    np.testing.assert_allclose(x[:, 0], 0.1 * 1.05)  # position input is the desired one, ahead
    np.testing.assert_allclose(x[:, 2], 0.1 + 2.0 * 0.05)  # velocity input + kp_vel e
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
