"""Data set: the offline differentiator, training pairs, lag, weights, save/load."""
import numpy as np
import pytest

from g2p_common.names import N_JOINTS, N_TENDONS, leg_joint_indices, leg_tendon_indices
from g2p_learner.dataset import (
    Dataset,
    Segment,
    Smoothing,
    Weighting,
    differentiate,
    pairs_from_stream,
    split_at_gaps,
)


def _record(n: int = 500, dt: float = 0.01, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = 3.0 + np.arange(n) * dt
    w = rng.uniform(0.5, 3.0, N_JOINTS)
    q = 0.3 * np.sin(w * t[:, None]) + 0.1 * np.arange(N_JOINTS)
    act = rng.uniform(0, 1, (n, N_TENDONS))
    return t, q, act, w


def test_differentiator_recovers_derivatives_of_a_smooth_signal():
    t, q, _, w = _record()
    qs, qd, qdd = differentiate(t, q, Smoothing(9, 3))
    tt = t[4:-4, None]
    np.testing.assert_allclose(qs, 0.3 * np.sin(w * tt) + 0.1 * np.arange(N_JOINTS), atol=1e-4)
    np.testing.assert_allclose(qd, 0.3 * w * np.cos(w * tt), atol=2e-3)
    np.testing.assert_allclose(qdd, -0.3 * w**2 * np.sin(w * tt), atol=0.1)


def test_differentiator_is_exact_on_cubics():
    t = np.arange(100) * 0.01
    q = (1 + 2 * t - 3 * t**2 + 0.5 * t**3)[:, None]
    qs, qd, qdd = differentiate(t, q, Smoothing(7, 3))
    tt = t[3:-3]
    np.testing.assert_allclose(qs[:, 0], 1 + 2 * tt - 3 * tt**2 + 0.5 * tt**3, atol=1e-10)
    np.testing.assert_allclose(qd[:, 0], 2 - 6 * tt + 1.5 * tt**2, atol=1e-8)
    np.testing.assert_allclose(qdd[:, 0], -6 + 3 * tt, atol=1e-6)


def test_differentiator_refuses_gaps_short_records_and_bad_windows():
    t, q, _, _ = _record(50)
    with pytest.raises(ValueError, match="at least"):
        differentiate(t[:5], q[:5], Smoothing(9, 3))
    t_gap = t.copy()
    t_gap[25:] += 1.0
    with pytest.raises(ValueError, match="not uniform"):
        differentiate(t_gap, q, Smoothing(9, 3))
    with pytest.raises(ValueError, match="odd"):
        Smoothing(8, 3).validate()


def test_pairs_per_leg_with_lag():
    t, q, act, _ = _record(200)
    lag = 3
    X, Y = pairs_from_stream(t, q, act, lag, Smoothing(9, 3))
    qs, qd, qdd = differentiate(t, q, Smoothing(9, 3))
    h = 4
    assert X.shape[0] == 4 and X.shape[2] == 6 and Y.shape[2] == 3
    assert X.shape[1] == Y.shape[1] == 200 - 2 * h
    for li, leg in enumerate(("fl", "fr", "hl", "hr")):
        j = list(leg_joint_indices(leg))
        m = list(leg_tendon_indices(leg))
        # Pair 0 is the activation of tick h - lag = 1 with the kinematics of tick h (row 0).
        np.testing.assert_array_equal(Y[li, 0], act[h - lag, m])
        np.testing.assert_allclose(X[li, 0], np.concatenate([qs[0, j], qd[0, j], qdd[0, j]]))
        np.testing.assert_array_equal(Y[li, -1], act[200 - h - lag - 1, m])


def test_pairs_refuse_nan_and_bad_shapes():
    t, q, act, _ = _record(50)
    q[10, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pairs_from_stream(t, q, act, 0, Smoothing())
    with pytest.raises(ValueError, match="expected"):
        pairs_from_stream(t, q[:, :7], act, 0, Smoothing())


def test_dataset_append_arrays_and_save_load_round_trip(tmp_path):
    ds = Dataset(lag_ticks=2, smoothing=Smoothing(7, 3))
    t, q, act, _ = _record(300, seed=1)
    n1 = ds.append(Segment("babble", 0, t, q, act))
    t2, q2, act2, _ = _record(120, seed=2)
    n2 = ds.append(Segment("trial", 1, t2 + 10, q2, act2))
    assert len(ds) == n1 + n2 and ds.n_babble == n1
    X, Y = ds.arrays()
    Xb, _ = ds.arrays(("babble",))
    assert X.shape == (4, n1 + n2, 6) and Xb.shape == (4, n1, 6)
    ds.save(tmp_path / "d.npz")
    back = Dataset.load(tmp_path / "d.npz")
    X2, Y2 = back.arrays()
    np.testing.assert_array_equal(X, X2)
    np.testing.assert_array_equal(Y, Y2)
    assert [s.kind for s in back.segments] == ["babble", "trial"]
    assert back.lag_ticks == 2 and back.smoothing == Smoothing(7, 3)


def test_records_with_gaps_are_split():
    t, q, act, _ = _record(300)
    keep = np.r_[0:100, 130:300]  # 30 ticks never arrived
    ds = Dataset(smoothing=Smoothing(9, 3))
    n = ds.append(Segment("babble", 0, t[keep], q[keep], act[keep]))
    assert n == (100 - 8) + (170 - 8)
    with pytest.raises(ValueError, match="without gaps"):
        short = np.r_[0:6, 40:46, 80:86]  # three stretches of 6 ticks, each shorter than a window
        ds.append(Segment("trial", 1, t[short], q[short], act[short]))


def test_software_timed_jitter_is_cut_at_short_steps_too():
    # Hardware sampled by a software-timed loop: each sample a little off the grid, and two
    # served 6 ms late (a 16 ms step, then a 4 ms one). quad_hw_bridge's nidaqmx backend stamps so.
    t, q, act, _ = _record(300)
    rng = np.random.default_rng(3)
    t = t + rng.uniform(-0.001, 0.001, t.size)
    t[[100, 200]] += 0.006
    with pytest.raises(ValueError, match="not uniform"):
        differentiate(t, q, Smoothing(9, 3))  # the whole record is refused as before
    assert split_at_gaps(t) == [(0, 100), (100, 101), (101, 200), (200, 201), (201, 300)]
    ds = Dataset(smoothing=Smoothing(9, 3))
    assert ds.append(Segment("babble", 0, t, q, act)) == (100 - 8) + 2 * (99 - 8)


def test_samples_against_the_babbling_ends_get_no_weight():
    t = np.arange(400) * 0.01
    q = np.tile(0.5 * np.sin(t)[:, None], (1, 8))
    q[:100, 1] = q[:100, 1].min()  # the first leg's knee rests at its lowest angle for a second
    q[:100, 1] = -0.5
    act = np.zeros((400, 12))
    ds = Dataset(smoothing=Smoothing(9, 3), limit_margin_rad=0.03)
    ds.append(Segment("babble", 0, t, q, act))
    w = ds.weights(Weighting())
    X, _ = ds.arrays()
    ends = ds.joint_ends()
    np.testing.assert_allclose(ends[1], [-0.5, q[:, 1].max()])
    near = (X[0, :, 0:2] < ends[0:2, 0] + 0.03) | (X[0, :, 0:2] > ends[0:2, 1] - 0.03)
    assert near[:, 1].sum() > 80  # the resting knee
    np.testing.assert_array_equal(w[0] == 0, near.any(axis=1))


def test_load_errors_are_specific(tmp_path):
    with pytest.raises(FileNotFoundError, match="no data set"):
        Dataset.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not a learner data set"):
        Dataset.load(tmp_path / "other.npz")


def test_weights_uniform_and_recency():
    ds = Dataset()
    big = _record(1000, seed=3)
    ds.append(Segment("babble", 0, *big[:3]))
    for k in range(1, 4):
        ds.append(Segment("trial", k, *_record(200, seed=k)[:3]))
    w = ds.weights(Weighting("uniform"))
    assert w.shape == (4, len(ds))
    np.testing.assert_allclose(w, 1.0)
    w = ds.weights(Weighting("recency", half_life=1.0, floor=0.05))[0]
    sizes = [x.shape[1] for x in ds._X]
    per_sample = w[np.cumsum([0, *sizes[:-1]])]
    # Newer segments weigh more per sample, halving per segment of age, down to the floor.
    np.testing.assert_allclose(per_sample / per_sample[-1], [0.125, 0.25, 0.5, 1.0])
    assert abs(w.mean() - 1.0) < 1e-12
    with pytest.raises(ValueError, match="scheme"):
        ds.weights(Weighting("loud"))


def test_babble_weight_scales_babbling_against_trials():
    ds = Dataset()
    ds.append(Segment("babble", 0, *_record(1000, seed=3)[:3]))
    ds.append(Segment("trial", 1, *_record(200, seed=1)[:3]))
    ds.append(Segment("trial", 2, *_record(200, seed=2)[:3]))
    sizes = [x.shape[1] for x in ds._X]
    starts = np.cumsum([0, *sizes[:-1]])
    w = ds.weights(Weighting("uniform", babble_weight=0.25))[0]
    np.testing.assert_allclose(w[starts] / w[starts[-1]], [0.25, 1.0, 1.0])
    assert abs(w.mean() - 1.0) < 1e-12
    # With recency, the factor multiplies the age weight.
    w = ds.weights(Weighting("recency", half_life=1.0, floor=0.05, babble_weight=0.5))[0]
    np.testing.assert_allclose(w[starts] / w[starts[-1]], [0.125, 0.5, 1.0])
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="babble_weight"):
            ds.weights(Weighting(babble_weight=bad))
