"""Inverse maps: scaling, training on synthetic data, warm start, determinism, save/load."""
import numpy as np
import pytest
import torch

from g2p_learner import inverse_map
from g2p_learner.inverse_map import InverseMaps, MapConfig

SMALL = MapConfig(hidden=16, epochs_babble=20, epochs_refine=3, batch_size=128)


def _synthetic(n=4000, seed=0):
    """A smooth per-leg function from 6 inputs of very different spreads to 3 activations."""
    rng = np.random.default_rng(seed)
    spread = np.array([0.4, 0.5, 3.0, 4.0, 60.0, 80.0])
    X = rng.normal(size=(4, n, 6)) * spread + np.array([0.0, 0.8, 0, 0, 0, 0])
    W = rng.normal(size=(4, 6, 3)) / spread[:, None]
    Y = 1.0 / (1.0 + np.exp(-(X - [0.0, 0.8, 0, 0, 0, 0]) @ W))
    return X, Y


def _weight_norm(maps) -> float:
    return float(sum((p.detach() ** 2).sum() for p in maps.params.values()))


def test_scaler_uses_the_babbling_spread():
    X, _ = _synthetic()
    maps = InverseMaps(SMALL, seed=0)
    maps.fit_scaler(X)
    np.testing.assert_allclose(maps.x_mean, X.mean(axis=1))
    np.testing.assert_allclose(maps.x_std, X.std(axis=1))
    with pytest.raises(ValueError, match="shape"):
        maps.fit_scaler(X[:, :, :5])


def test_fit_before_scaler_is_refused():
    X, Y = _synthetic(100)
    with pytest.raises(ValueError, match="fit_scaler"):
        InverseMaps(SMALL).fit(X, Y)


def test_learns_a_synthetic_map_far_better_than_the_mean():
    X, Y = _synthetic()
    maps = InverseMaps(SMALL, seed=0)
    maps.fit_scaler(X)
    loss, secs = maps.fit(X, Y)
    baseline = float(((Y - Y.mean(axis=1, keepdims=True)) ** 2).mean())
    assert loss < 0.05 * baseline
    assert secs > 0
    pred = maps.predict_batch(X)
    assert pred.shape == Y.shape and pred.min() >= 0 and pred.max() <= 1


@pytest.mark.parametrize("hidden_activation", inverse_map.HIDDEN_ACTIVATIONS)
@pytest.mark.parametrize("output_activation", ["linear", "sigmoid"])
@pytest.mark.parametrize("ensemble", [1, 2])
def test_hand_written_gradients_equal_autograd(hidden_activation, output_activation, ensemble):
    X, Y = _synthetic(300, seed=3)
    maps = InverseMaps(MapConfig(hidden=16, hidden_activation=hidden_activation,
                                 output_activation=output_activation, ensemble=ensemble), seed=1)
    maps.fit_scaler(X)
    xs = torch.as_tensor((X - maps.x_mean[:, None, :]) / maps.x_std[:, None, :], dtype=torch.float32)
    ys = torch.as_tensor(Y, dtype=torch.float32)
    # Uneven weights per leg, some zero: each leg's weights scale only its own gradient.
    ws = torch.as_tensor(np.random.default_rng(4).uniform(0, 2, size=(4, 300)) * (np.arange(300) % 7 != 0),
                         dtype=torch.float32)
    # Every network of an ensemble gets its leg's data (the fit gives each its own batch order).
    xs, ys, ws = xs.repeat(ensemble, 1, 1), ys.repeat(ensemble, 1, 1), ws.repeat(ensemble, 1)
    params = list(maps.params.values())
    expected = torch.autograd.grad(maps._batch_loss(xs, ys, ws), params)
    maps._set_gradients(xs, ys, ws)
    for name, p, g in zip(maps.params, params, expected, strict=True):
        assert p.grad.shape == p.shape, name
        torch.testing.assert_close(p.grad, g, rtol=1e-5, atol=1e-7, msg=name)
        assert g.abs().max() > 1e-4, name  # a gradient that is there to compare


def test_warm_start_continues_and_lowers_the_loss():
    X, Y = _synthetic()
    maps = InverseMaps(MapConfig(hidden=16, epochs_babble=2, batch_size=128), seed=0)
    maps.fit_scaler(X)
    first, _ = maps.fit(X, Y)
    second, _ = maps.fit(X, Y, epochs=5)
    assert second < first
    maps.fit(X, Y, warm_start=False, epochs=1)  # a cold restart forgets the training
    assert maps.loss(X, Y) > second


def test_a_fit_takes_its_own_step_size_and_keeps_the_adam_state():
    X, Y = _synthetic(2000)
    X2, Y2 = _synthetic(2000, seed=1)  # other data, so that a retraining has somewhere to go
    moved = {}
    for step in (0.0, 1e-7):
        maps = InverseMaps(SMALL, seed=0)
        maps.fit_scaler(X)
        maps.fit(X, Y)
        adam = maps._opt
        before = maps.predict_batch(X2)
        maps.fit(X2, Y2, epochs=3, step_size=step)
        assert maps._opt is adam and adam.param_groups[0]["lr"] == (step or SMALL.learning_rate)
        moved[step] = float(np.abs(maps.predict_batch(X2) - before).max())
        maps.fit(X2, Y2, epochs=1)  # the next fit without one is back at learning_rate
        assert adam.param_groups[0]["lr"] == SMALL.learning_rate
    assert moved[1e-7] < 1e-3 < moved[0.0]
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="step_size"):
            maps.fit(X, Y, epochs=1, step_size=bad)


def test_a_fit_takes_its_own_weight_decay():
    X, Y = _synthetic(2000)
    norms = {}
    for decay in (None, 0.05):
        maps = InverseMaps(SMALL, seed=0)
        maps.fit_scaler(X)
        maps.fit(X, Y, weight_decay=decay)
        assert maps._opt.param_groups[0]["weight_decay"] == (SMALL.weight_decay if decay is None else decay)
        norms[decay] = _weight_norm(maps)
        maps.fit(X, Y, epochs=1)  # the next fit without one is back at the configured decay
        assert maps._opt.param_groups[0]["weight_decay"] == SMALL.weight_decay
    assert norms[0.05] < 0.8 * norms[None]  # the decay pulled the weights in
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="weight_decay"):
            maps.fit(X, Y, epochs=1, weight_decay=bad)


def test_a_decoupled_decay_is_adamw_for_one_fit():
    X, Y = _synthetic(2000)
    ours = InverseMaps(SMALL, seed=0)
    ours.fit_scaler(X)
    ours.fit(X, Y, epochs=4, decoupled_decay=0.5)
    # The same training with torch's own AdamW (its decay decoupled from the gradient).
    ref = InverseMaps(SMALL, seed=0)
    ref.fit_scaler(X)
    ref._opt = torch.optim.AdamW(list(ref.params.values()), lr=SMALL.learning_rate, weight_decay=0.5)
    ref.fit(X, Y, epochs=4, weight_decay=0.5)
    for name, p in ours.params.items():
        torch.testing.assert_close(p, ref.params[name], rtol=1e-5, atol=1e-6)
    plain = InverseMaps(SMALL, seed=0)
    plain.fit_scaler(X)
    plain.fit(X, Y, epochs=4)
    assert not torch.allclose(plain.params["w1"], ours.params["w1"], rtol=1e-3, atol=1e-4)
    assert _weight_norm(ours) < _weight_norm(plain)  # the decay pulled the weights in
    before = {k: v.clone() for k, v in ours.params.items()}
    # -0.1, NaN, and a step that would flip the weights' sign are refused
    for bad in (-0.1, float("nan"), 1.0 / SMALL.learning_rate):
        with pytest.raises(ValueError, match="decoupled_decay"):
            ours.fit(X, Y, epochs=1, decoupled_decay=bad)
    for k, v in ours.params.items():  # a refused fit leaves the maps as they were
        assert torch.equal(v, before[k])


def test_weights_steer_the_fit():
    X, Y = _synthetic(3000)
    Y2 = Y.copy()
    Y2[:, 1500:] = 1.0 - Y2[:, 1500:]  # two contradicting halves with the same kind of inputs
    w = np.r_[np.ones(1500), np.full(1500, 1e-3)]
    maps = InverseMaps(SMALL, seed=0)
    maps.fit_scaler(X)
    maps.fit(X, Y2, w)
    assert maps.loss(X[:, :1500], Y2[:, :1500]) < maps.loss(X[:, 1500:], Y2[:, 1500:])


def test_the_loss_a_fit_reports_is_the_weighted_loss_over_all_its_data():
    X, Y = _synthetic(20000)  # more than one block of the loss pass
    w = np.random.default_rng(5).uniform(0.0, 3.0, size=(4, 20000))
    w[2, :15000] = 0.0  # one leg with most of its samples left out
    maps = InverseMaps(SMALL, seed=2)
    maps.fit_scaler(X)
    reported, _ = maps.fit(X, Y, w, epochs=1)
    assert reported == pytest.approx(maps.loss(X, Y, w), rel=1e-5)
    assert reported != pytest.approx(maps.loss(X, Y), rel=1e-3)  # the weights count


def test_predict_one_tick_matches_batch_and_torch():
    X, Y = _synthetic(500)
    maps = InverseMaps(SMALL, seed=3)
    maps.fit_scaler(X)
    maps.fit(X, Y, epochs=2)
    one = maps.predict(X[:, 7])
    np.testing.assert_allclose(one, maps.predict_batch(X[:, 7:8])[:, 0], atol=1e-12)
    xs = torch.as_tensor((X[:, 7:8] - maps.x_mean[:, None]) / maps.x_std[:, None], dtype=torch.float32)
    with torch.no_grad():
        ref = maps._forward(xs).numpy()[:, 0]
    np.testing.assert_allclose(one, np.clip(ref, 0, 1), atol=1e-5)


def test_batch_prediction_clips_inputs_to_the_babbling_range_when_asked():
    X, Y = _synthetic(500)
    maps = InverseMaps(SMALL, seed=3)
    maps.fit_scaler(X)
    maps.fit(X, Y, epochs=2)
    far = X[:, :3] * 5.0  # well beyond the babbling range in every input
    clipped = np.clip(far, maps.x_lo[:, None], maps.x_hi[:, None])
    np.testing.assert_allclose(maps.predict_batch(far, clip=False, clip_inputs=True),
                               maps.predict_batch(clipped, clip=False), rtol=0, atol=1e-13)
    assert not np.allclose(maps.predict_batch(far, clip=False), maps.predict_batch(clipped, clip=False))
    np.testing.assert_allclose(maps.predict_batch(far, clip_inputs=True)[:, 1], maps.predict(far[:, 1]), atol=1e-12)


@pytest.mark.parametrize("hidden_activation, output_activation, ensemble",
                         [("tanh", "linear", 1), ("tanh", "linear", 3), ("relu", "sigmoid", 2),
                          ("sigmoid", "linear", 1), ("linear", "linear", 1)])
def test_slopes_are_the_derivatives_of_the_answer(hidden_activation, output_activation, ensemble):
    X, Y = _synthetic(500)
    cfg = MapConfig(hidden=16, hidden_activation=hidden_activation, output_activation=output_activation,
                    ensemble=ensemble)
    maps = InverseMaps(cfg, seed=3)
    maps.fit_scaler(X)
    maps.fit(X, Y, epochs=2)
    x = X[:, 11]
    raw, slopes = maps.predict_slopes(x)
    np.testing.assert_allclose(raw, maps.predict_batch(x[:, None], clip=False)[:, 0], atol=1e-12)
    assert slopes.shape == (4, 3, 6)
    for i in range(6):
        h = 1e-5 * maps.x_std[:, i]
        up, down = x.copy(), x.copy()
        up[:, i] += h
        down[:, i] -= h
        fd = (maps.predict_batch(up[:, None], clip=False)[:, 0] - maps.predict_batch(down[:, None], clip=False)[:, 0])
        np.testing.assert_allclose(slopes[:, :, i], fd / (2 * h[:, None]), rtol=1e-4, atol=1e-7)
    # Beyond the babbling range the answer is the one at the clipped input, slopes included.
    far = x * 50.0
    raw_far, slopes_far = maps.predict_slopes(far)
    raw_in, slopes_in = maps.predict_slopes(np.clip(far, maps.x_lo, maps.x_hi))
    np.testing.assert_allclose(raw_far, raw_in, atol=1e-12)
    np.testing.assert_allclose(slopes_far, slopes_in, atol=1e-12)


def test_batch_prediction_in_blocks_matches_sample_by_sample():
    # predict_batch (and so the fit's final loss) runs in blocks of _BLOCK samples; a batch over
    # several blocks, the last one partial, must give what each sample gives alone.
    n = 2 * inverse_map._BLOCK + 37
    X, Y = _synthetic(n, seed=4)
    maps = InverseMaps(SMALL, seed=5)
    maps.fit_scaler(X)
    maps.fit(X, Y, epochs=1)
    many = maps.predict_batch(X, clip=False)
    assert many.shape == (4, n, 3)
    picks = [0, 1, inverse_map._BLOCK - 1, inverse_map._BLOCK, 2 * inverse_map._BLOCK, n - 1]
    for i in picks:
        np.testing.assert_allclose(many[:, i], maps.predict_batch(X[:, i:i + 1], clip=False)[:, 0], rtol=0, atol=1e-13)
    err = ((many - Y) ** 2).mean(axis=2)
    assert maps.loss(X, Y) == pytest.approx(float(err.mean()), rel=1e-12)
    np.testing.assert_array_equal(maps.predict_batch(X), np.clip(many, 0.0, 1.0))


def test_same_seed_same_maps_other_seed_other_maps():
    X, Y = _synthetic(1000)
    preds = []
    for seed in (5, 5, 6):
        maps = InverseMaps(SMALL, seed=seed)
        maps.fit_scaler(X)
        maps.fit(X, Y, epochs=2)
        preds.append(maps.predict_batch(X[:, :50]))
    np.testing.assert_array_equal(preds[0], preds[1])
    assert not np.array_equal(preds[0], preds[2])


@pytest.mark.slow
def test_a_fit_on_more_threads_gives_the_same_weights_and_sets_torch_back():
    X, Y = _synthetic(3000)
    weights = []
    for threads in (0, 2, 1):
        maps = InverseMaps(MapConfig(), seed=3)  # the defaults: 3 networks of 32 per leg, threads 1
        maps.fit_scaler(X)
        maps.fit(X, Y, epochs=30, threads=threads)
        assert torch.get_num_threads() == maps.config.threads == 1
        weights.append({k: v.detach().clone() for k, v in maps.params.items()})
    for other in weights[1:]:
        for k in weights[0]:
            assert torch.equal(weights[0][k], other[k]), k
    with pytest.raises(ValueError, match="threads"):
        maps.fit(X, Y, epochs=1, threads=-1)


def test_save_load_gives_the_same_predictions_and_training_continues_alike(tmp_path):
    X, Y = _synthetic(1000)
    maps = InverseMaps(SMALL, seed=1)
    maps.fit_scaler(X)
    maps.fit(X, Y, epochs=2)
    maps.save(tmp_path / "maps.pt")
    back = InverseMaps.load(tmp_path / "maps.pt")
    np.testing.assert_array_equal(maps.predict_batch(X), back.predict_batch(X))
    # Adam state and batch order travel too: one more epoch on each gives the same weights.
    maps.fit(X, Y, epochs=1)
    back.fit(X, Y, epochs=1)
    np.testing.assert_array_equal(maps.predict_batch(X), back.predict_batch(X))


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no inverse maps"):
        InverseMaps.load(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="does not hold inverse maps"):
        InverseMaps.load(tmp_path / "junk.pt")


@pytest.mark.parametrize("kwargs, match", [
    ({"hidden": 0}, "hidden"), ({"hidden_activation": "gelu"}, "hidden_activation"),
    ({"output_activation": "softmax"}, "output_activation"), ({"learning_rate": 0.0}, "learning_rate"),
    ({"batch_size": 0}, "batch_size"), ({"epochs_babble": 0}, "epochs"),
    ({"ensemble": 0}, "ensemble"), ({"ensemble": 17}, "ensemble"),
])
def test_bad_config_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        InverseMaps(MapConfig(**kwargs))


def _member(maps: InverseMaps, k: int) -> InverseMaps:
    """Member k of an ensemble's maps, as maps of its own (same scaler and settings)."""
    state = maps.state()
    rows = slice(4 * k, 4 * k + 4)
    state["config"]["ensemble"] = 1
    state["params"] = {name: p[rows] for name, p in state["params"].items()}
    state["optimizer"] = None  # the ensemble's Adam moments do not fit one member
    return InverseMaps.from_state(state)


@pytest.mark.parametrize("output_activation", ["linear", "sigmoid"])
def test_an_ensemble_answers_with_the_mean_of_its_networks(output_activation):
    X, Y = _synthetic(3000)
    cfg = MapConfig(hidden=16, epochs_babble=5, batch_size=128, ensemble=3, output_activation=output_activation,
                    clip_quantile=0.05)
    maps = InverseMaps(cfg, seed=0)
    maps.fit_scaler(X)
    loss, _ = maps.fit(X, Y)
    members = [_member(maps, k) for k in range(3)]
    # The members were trained apart: different weights, different answers.
    a, b = members[0].predict_batch(X[:, :200]), members[1].predict_batch(X[:, :200])
    assert np.abs(a - b).max() > 1e-3
    raw = np.mean([m.predict_batch(X, clip=False) for m in members], axis=0)
    np.testing.assert_allclose(maps.predict_batch(X, clip=False), raw, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(maps.predict_batch(X), np.clip(raw, 0, 1), rtol=1e-12, atol=1e-12)
    # One tick: inputs clipped to the babbling range first (a far input), then the mean.
    x = X[:, 7].copy()
    x[0, 4] = 1e4
    xc = np.clip(x, members[0]._np["lo"], members[0]._np["hi"])
    expected = np.clip(np.mean([m.predict_batch(xc[:, None], clip=False)[:, 0] for m in members], axis=0), 0, 1)
    np.testing.assert_allclose(maps.predict(x), expected, rtol=1e-10, atol=1e-12)
    # The loss the fit reports is that of the ensemble's answer.
    assert loss == pytest.approx(maps.loss(X, Y), rel=1e-4)


def test_an_ensemble_learns_and_keeps_its_size_through_save_and_load(tmp_path):
    X, Y = _synthetic()
    maps = InverseMaps(MapConfig(hidden=16, epochs_babble=20, batch_size=128, ensemble=3), seed=0)
    maps.fit_scaler(X)
    loss, _ = maps.fit(X, Y)
    baseline = float(((Y - Y.mean(axis=1, keepdims=True)) ** 2).mean())
    assert loss < 0.05 * baseline
    maps.save(tmp_path / "maps.pt")
    back = InverseMaps.load(tmp_path / "maps.pt")
    assert back.config.ensemble == 3 and back.params["w1"].shape[0] == 12
    np.testing.assert_array_equal(back.predict_batch(X[:, :500]), maps.predict_batch(X[:, :500]))
    # Warm-started retraining goes on from the same state in both.
    maps.fit(X, Y, epochs=1)
    back.fit(X, Y, epochs=1)
    np.testing.assert_array_equal(back.predict_batch(X[:, :500]), maps.predict_batch(X[:, :500]))
    with pytest.raises(ValueError, match="architecture"):
        maps.set_config(MapConfig(hidden=16, ensemble=2))

