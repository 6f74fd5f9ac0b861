"""The condition library: which maps a trial belongs to, new conditions, return, weights, save/load."""
import dataclasses

import numpy as np
import pytest

from g2p_learner.contexts import TRANSITION, ContextConfig, ContextLibrary
from g2p_learner.dataset import N_INPUTS, N_LEGS, N_OUTPUTS
from g2p_learner.inverse_map import InverseMaps, MapConfig

ON = ContextConfig(enabled=True, ratio=3.0, share=0.1, max_contexts=3, memory=3)


def _plant(X: np.ndarray, gain: float) -> np.ndarray:
    """A smooth stand-in for a leg's inverse: activations from kinematics, scaled by ``gain``."""
    base = 0.5 + 0.15 * np.tanh(X[..., :3] + 0.5 * X[..., 3:])
    return np.clip(0.5 + gain * (base - 0.5) + 0.1 * (gain - 1.0), 0.0, 1.0)


def _trial(seed: int, n: int = 600):
    X = np.random.default_rng(seed).normal(size=(N_LEGS, n, N_INPUTS))
    return X, np.ones((N_LEGS, n), dtype=bool)


def _trained_maps(gain: float = 1.0) -> InverseMaps:
    X, _ = _trial(100, 3000)
    maps = InverseMaps(MapConfig(hidden=16, epochs_babble=40, learning_rate=1e-2), seed=0)
    maps.fit_scaler(X)
    maps.fit(X, _plant(X, gain))
    return maps


def _assign(lib, maps, seed, gain, config=ON, rmse=float("nan")):
    X, mask = _trial(seed)
    return lib.assign(maps, X, _plant(X, gain), mask, config, rmse)


def test_disabled_library_labels_everything_with_one_condition():
    lib, maps = ContextLibrary(), _trained_maps()
    lib.label()
    for seed, gain in ((1, 1.0), (2, 3.0), (3, 1.0)):
        out, a = _assign(lib, maps, seed, gain, ContextConfig())
        assert out is maps and a.context == 0 and not a.new
    assert lib.labels == [0, 0, 0, 0] and lib.count == 1


def test_changed_plant_starts_a_condition_and_the_old_one_comes_back_untouched():
    lib, maps = ContextLibrary(), _trained_maps()
    lib.label()  # the babbling
    for seed in (1, 2, 3):
        maps, a = _assign(lib, maps, seed, 1.0)
        assert a.context == 0 and not (a.new or a.probe) and not a.ratio > ON.ratio
    X, _ = _trial(50)
    before = maps.predict_batch(X)
    maps, a = _assign(lib, maps, 4, 2.0)  # a much stronger plant: the maps predict it badly
    assert a.new and a.context == 1 and a.ratio > ON.ratio
    assert lib.count == 2 and list(lib.stored) == [0]
    np.testing.assert_array_equal(maps.predict_batch(X), before)  # warm-started from the maps in use
    # The new condition learns its plant; its maps drift away from the stored ones.
    Xn, _ = _trial(200, 3000)
    maps.fit(Xn, _plant(Xn, 2.0), epochs=20)
    for seed in (5, 6):
        maps, a = _assign(lib, maps, seed, 2.0)
        assert a.context == 1 and not (a.new or a.probe)
    # The old plant again: the stored maps run the next trial, as they were ...
    maps, a = _assign(lib, maps, 7, 1.0)
    assert a.probe and a.context == 0 and a.ratio > ON.ratio
    np.testing.assert_array_equal(maps.predict_batch(X), before)
    # ... and they predict it as well as their own trials: recognised.
    maps, a = _assign(lib, maps, 8, 1.0)
    assert a.recognised and a.context == 0 and not a.new
    # Its usual loss starts again from the next trial (run by the maps retrained on the return):
    # that trial is not judged, even one they predict worse than they predicted the return ...
    assert lib.losses[0] == [] and len(lib.rmses[0]) == 0
    assert lib.labels == [0, 0, 0, 0, 1, 1, 1, TRANSITION, 0]
    assert list(lib.stored) == [1]
    maps, a = _assign(lib, maps, 9, 1.3)
    assert a.context == 0 and not (a.new or a.probe or a.recognised) and np.isnan(a.ratio)
    assert len(lib.losses[0]) == 1
    # ... and the one after is judged against it.
    maps, a = _assign(lib, maps, 10, 1.3)
    assert a.context == 0 and not (a.new or a.probe) and np.isfinite(a.ratio)


def _two_conditions():
    """A library after a change: condition 1 (gain 2) in use, condition 0 (gain 1) stored."""
    lib, maps = ContextLibrary(), _trained_maps()
    for seed in (1, 2, 3):
        maps, _ = _assign(lib, maps, seed, 1.0, rmse=0.01)
    maps, a = _assign(lib, maps, 4, 2.0, rmse=0.05)
    assert a.new and a.context == 1
    Xn, _ = _trial(200, 3000)
    maps.fit(Xn, _plant(Xn, 2.0), epochs=20)
    for seed in (5, 6):
        maps, _ = _assign(lib, maps, seed, 2.0, rmse=0.01)
    return lib, maps


@pytest.mark.parametrize("tried_better", [False, True])
def test_a_change_that_fits_no_stored_condition_starts_a_new_one(tried_better):
    lib, maps = _two_conditions()
    X, _ = _trial(50)
    cond1 = maps.predict_batch(X)
    cond0 = InverseMaps.from_state(lib.stored[0]).predict_batch(X)
    maps, a = _assign(lib, maps, 7, -1.0, rmse=0.05)  # a third plant: condition 0 is tried ...
    assert a.probe and a.context == 0
    maps.fit(*_trial_pairs(9, -1.0), epochs=2)  # (the session trains the tried maps on the trial)
    tried = maps.predict_batch(X)
    # ... and fails. The new condition 2 starts from the maps that ran their trial better.
    maps, a = _assign(lib, maps, 8, -1.0, rmse=0.04 if tried_better else 0.06)
    assert a.new and a.context == 2 and lib.current == 2
    np.testing.assert_array_equal(maps.predict_batch(X), tried if tried_better else cond1)
    np.testing.assert_array_equal(InverseMaps.from_state(lib.stored[0]).predict_batch(X), cond0)  # put back
    assert lib.labels == [0, 0, 0, 1, 1, 1, 2, 2] and sorted(lib.stored) == [0, 1]


def test_a_tried_condition_that_runs_the_task_as_well_as_before_is_taken_back():
    """Held-out loss alone can miss a return: the RMSE of the tried condition's trial decides too."""
    lib, maps = ContextLibrary(), _trained_maps()
    for seed in (1, 2, 3):
        maps, _ = _assign(lib, maps, seed, 1.0, rmse=0.010)
    maps, a = _assign(lib, maps, 4, 2.0, rmse=0.030)
    assert a.new and a.context == 1
    for seed in (5, 6):
        maps, _ = _assign(lib, maps, seed, 2.0, rmse=0.010)
    maps, a = _assign(lib, maps, 7, -1.0, rmse=0.2)
    assert a.probe and a.context == 0
    # Predicted badly (a plant unlike condition 0's), but run within 1.5 x its usual RMSE.
    maps, a = _assign(lib, maps, 8, -1.0, rmse=0.014)
    assert a.recognised and a.context == 0 and a.ratio > ON.ratio
    assert lib.rmses[0] == [0.010, 0.010, 0.010, 0.014] and lib.rmses[1] == [0.010, 0.010]


@pytest.mark.parametrize("gain, rmse, rmse_change, changed", [
    (1.05, 0.05, 3.0, True),  # predicted 2.5 x worse than usual (under ratio 3, over half of it), run 5 x worse
    (1.05, 0.02, 3.0, False),  # run only 2 x worse
    (1.02, 0.05, 3.0, False),  # run 5 x worse but predicted as usual (1.3 x): a bad trial, not another body
    (1.05, 0.05, 0.0, False),  # the second sign off
])
def test_a_trial_run_far_worse_than_usual_says_a_change_at_half_the_ratio(gain, rmse, rmse_change, changed):
    lib, maps = ContextLibrary(), _trained_maps()
    for seed in (1, 2, 3):
        maps, _ = _assign(lib, maps, seed, 1.0, rmse=0.01)
    config = dataclasses.replace(ON, rmse_change=rmse_change)
    _, a = _assign(lib, maps, 4, gain, config, rmse=rmse)
    assert ON.ratio / 2 < a.ratio < ON.ratio if gain == 1.05 else a.ratio < ON.ratio / 2
    assert a.new is changed and lib.current == int(changed)
    assert ("RMSE 5.0x the usual" in a.describe()) is changed


def _early(lib, maps, seed, gain, config=ON):
    return lib.propose_early(maps, *_trial_pairs(seed, gain), np.ones((N_LEGS, 600), bool), config)


def test_a_change_seen_mid_trial_lets_a_stored_condition_run_the_rest():
    lib, maps = _two_conditions()
    X, _ = _trial(50)
    stored0 = InverseMaps.from_state(lib.stored[0]).predict_batch(X)
    cond1 = maps.predict_batch(X)
    # The first part of a trial on the same plant: no switch.
    assert _early(lib, maps, 20, 2.0) is None
    # The first part of a trial on the original plant: condition 0, as stored, is proposed ...
    labels = list(lib.labels)
    p = _early(lib, maps, 21, 1.0)
    assert p.context == 0 and p.ratio > ON.ratio
    assert lib.current == 1 and lib.probe is None and lib.labels == labels  # (a proposal changes nothing)
    # ... and runs the rest of the trial; the maps in use are stored as they were.
    early = lib.take_early(p)
    assert lib.current == 0 and list(lib.stored) == [1]
    np.testing.assert_array_equal(early.predict_batch(X), stored0)
    np.testing.assert_array_equal(InverseMaps.from_state(lib.stored[1]).predict_batch(X), cond1)
    assert _early(lib, early, 22, 1.0) is None  # no second switch while it is tried
    # The part before the switch is the transition, the rest is judged as the try: recognised.
    lib.pending_part(0.05)
    maps, a = _assign(lib, early, 23, 1.0, rmse=0.012)
    assert a.recognised and a.context == 0 and maps is early
    assert lib.labels == [0, 0, 0, 1, 1, 1, TRANSITION, 0]
    with pytest.raises(ValueError, match="switch"):
        lib.pending_part(0.05)


def test_a_part_run_far_worse_than_usual_says_a_change_mid_trial_at_half_the_ratio():
    lib, maps = _two_conditions()  # condition 1's usual RMSE 0.01
    X, Y = _trial_pairs(21, 2.02)  # predicted about 2.3 x worse than usual: under ratio 3, over half of it
    mask = np.ones((N_LEGS, 600), bool)
    assert lib.propose_early(maps, X, Y, mask, ON) is None
    assert lib.propose_early(maps, X, Y, mask, ON, rmse=0.02) is None  # run 2 x worse: not enough
    p = lib.propose_early(maps, X, Y, mask, ON, rmse=0.05)
    assert p.context == 0 and ON.ratio / 2 < p.ratio < ON.ratio
    assert p.describe().endswith("RMSE 5.0x the usual)") and lib.current == 1  # (a proposal changes nothing)


def test_a_mid_trial_try_that_fails_starts_a_new_condition_with_the_whole_trial():
    lib, maps = _two_conditions()
    X, _ = _trial(50)
    cond0 = InverseMaps.from_state(lib.stored[0]).predict_batch(X)
    early = lib.take_early(_early(lib, maps, 21, -1.0))
    early.fit(*_trial_pairs(9, -1.0), epochs=2)  # (the session trains the tried maps on the trial)
    lib.pending_part(0.05)
    maps, a = _assign(lib, early, 23, -1.0, rmse=0.2)  # a third plant: condition 0 does not fit
    assert a.new and a.context == 2
    assert lib.labels == [0, 0, 0, 1, 1, 1, 2, 2] and sorted(lib.stored) == [0, 1]
    np.testing.assert_array_equal(InverseMaps.from_state(lib.stored[0]).predict_batch(X), cond0)  # put back


def test_nothing_is_switched_mid_trial_without_a_stored_condition():
    lib, maps = ContextLibrary(), _trained_maps()
    for seed in (1, 2, 3):
        maps, _ = _assign(lib, maps, seed, 1.0)
    assert _early(lib, maps, 4, 2.0) is None
    lib, maps = _two_conditions()
    assert _early(lib, maps, 4, 1.0, ContextConfig()) is None  # library off


def _trial_pairs(seed, gain):
    X, _ = _trial(seed)
    return X, _plant(X, gain)


def test_a_full_library_goes_on_with_the_condition_in_use():
    lib, maps = ContextLibrary(), _trained_maps()
    cfg = ContextConfig(enabled=True, ratio=3.0, max_contexts=1)
    for seed in (1, 2):
        maps, _ = _assign(lib, maps, seed, 1.0, cfg)
    kept, a = _assign(lib, maps, 3, 2.0, cfg)
    assert kept is maps and a.context == 0 and not (a.new or a.probe) and a.ratio > 3.0 and lib.count == 1


def test_other_conditions_get_their_share_of_the_weight():
    lib = ContextLibrary()
    lib.labels, lib.current, lib.losses = [0, 0, 1], 1, {0: [], 1: []}
    sizes = np.array([100, 50, 20])
    base = np.ones((N_LEGS, 170))
    base[:, :100] = 0.1  # babbling at a tenth
    f = lib.segment_factors(sizes, base, share=0.1)
    w = base * f
    own, other = w[:, 150:].sum(axis=1), w[:, :150].sum(axis=1)
    np.testing.assert_allclose(other, 0.1 * own)
    np.testing.assert_array_equal(f[:, 150:], 1.0)
    # Other conditions are never weighed up, only down.
    lib.current = 0
    np.testing.assert_array_equal(lib.segment_factors(sizes, base, share=1.0), 1.0)
    with pytest.raises(ValueError, match="labels"):
        lib.segment_factors(np.array([100, 70]), base, share=0.1)


def test_a_condition_with_many_trials_borrows_less_and_one_that_babbled_nothing():
    lib = ContextLibrary()
    kinds = ["babble"] + ["trial"] * 12 + ["trial"] * 8
    lib.labels, lib.current = [0] + [0] * 12 + [1] * 8, 1
    assert lib.borrowed_share(kinds, 0.3, 10) == 0.3  # young: eight trials of its own
    assert lib.borrowed_share(kinds, 0.3, 0) == 0.3  # off
    assert lib.borrowed_share(kinds, 0.3, 5) == pytest.approx(0.3 * 5 / 8)  # no babbling of its own
    lib.current = 0  # twelve trials (the babbling is no trial) and the babbling: its own data suffice
    assert lib.borrowed_share(kinds, 0.3, 5) == 0.0
    assert lib.borrowed_share(kinds, 0.3, 12) == 0.3  # still young
    assert lib.borrowed_share(kinds, 0.3, 0) == 0.3
    lib.labels[0] = 1  # the babbling was another condition's
    assert lib.borrowed_share(kinds, 0.3, 5) == pytest.approx(0.3 * 5 / 12)
    lib.labels[0] = 0
    lib.labels[-1] = TRANSITION  # a transition trial belongs to no condition
    lib.current = 1
    assert lib.borrowed_share(kinds, 0.3, 7) == 0.3  # seven trials of its own
    with pytest.raises(ValueError, match="labels"):
        lib.borrowed_share(kinds[:-1], 0.3, 5)


def test_library_saves_and_loads(tmp_path):
    lib, maps = ContextLibrary(), _trained_maps()
    lib.label()
    for seed, gain in ((1, 1.0), (2, 1.0), (3, 1.0), (4, 2.0)):
        maps, _ = _assign(lib, maps, seed, gain)
    lib.save(tmp_path / "contexts.pt")
    back = ContextLibrary.load(tmp_path / "contexts.pt", len(lib.labels))
    assert back.labels == lib.labels and back.current == lib.current == 1 and back.losses == lib.losses
    X, _ = _trial(7)
    np.testing.assert_array_equal(InverseMaps.from_state(back.stored[0]).predict_batch(X),
                                  InverseMaps.from_state(lib.stored[0]).predict_batch(X))
    with pytest.raises(ValueError, match="segments"):
        ContextLibrary.load(tmp_path / "contexts.pt", 3)
    (tmp_path / "bad.pt").write_bytes(b"not a library")
    with pytest.raises(ValueError, match="condition library"):
        ContextLibrary.load(tmp_path / "bad.pt", 5)
    fresh = ContextLibrary.load(tmp_path / "missing.pt", 4)  # an older checkpoint: one condition
    assert fresh.labels == [0, 0, 0, 0] and fresh.count == 1


@pytest.mark.parametrize("changes, match", [
    ({"ratio": 1.0}, "ratio"), ({"share": 0.0}, "share"), ({"max_contexts": 0}, "max_contexts"),
    ({"memory": 0}, "memory"), ({"ratio": float("nan")}, "ratio"), ({"rmse_change": 0.5}, "rmse_change"),
    ({"rmse_change": float("inf")}, "rmse_change"),
])
def test_bad_library_settings_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        ContextConfig(**changes).validate()


def test_shapes_of_the_stand_in():
    X, _ = _trial(0, 10)
    assert _plant(X, 1.0).shape == (N_LEGS, 10, N_OUTPUTS)


@pytest.mark.slow
def test_session_keeps_the_library_in_its_checkpoint(tmp_path):
    """Over the in-process rig (MuJoCo plant, tension PI): conditions survive a checkpoint."""
    from g2p_learner.pipeline import InProcessRig
    from g2p_learner.session import LearnerConfig, LearnerSession
    from quad_sim_driver.plant import PlantConfig

    cfg = LearnerConfig(epochs_babble=3, epochs_refine=1, hidden=16, seed=3, contexts=True, context_ratio=1.5,
                        context_memory=1, max_contexts=3, checkpoint_dir=str(tmp_path / "ckpt"))
    rig = InProcessRig(cfg, plant_config=PlantConfig(seed=3), rest_s=0.2, log=lambda s: None)
    rig.babble(4.0, seed=1)
    rig.refine(2, 2.0)
    rig.plant.set_config(dataclasses.replace(rig.plant.config, mass_scale=2.0))
    out = rig.refine(2, 2.0)
    lib = rig.session.contexts
    assert lib.count >= 2 and lib.current == out[-1].context
    assert len(lib.labels) == len(rig.session.dataset.segments) == 5 and lib.labels[0] == 0
    rig.session.save_checkpoint()
    back = LearnerSession(dataclasses.replace(cfg, resume=True), log=lambda s: None)
    back.load_checkpoint()
    assert back.contexts.labels == lib.labels and back.contexts.current == lib.current
    assert back.contexts.losses == lib.losses and sorted(back.contexts.stored) == sorted(lib.stored)
    X, _ = rig.session.dataset.arrays()
    for k in lib.stored:
        np.testing.assert_array_equal(InverseMaps.from_state(back.contexts.stored[k]).predict_batch(X),
                                      InverseMaps.from_state(lib.stored[k]).predict_batch(X))
    np.testing.assert_array_equal(back._weights(), rig.session._weights())


@pytest.mark.slow
def test_a_checkpoint_with_one_condition_keeps_its_usual_loss(tmp_path):
    """Resumed before any change, the library still knows the loss a change is measured against."""
    from g2p_learner.pipeline import InProcessRig
    from g2p_learner.session import LearnerConfig, LearnerSession
    from quad_sim_driver.plant import PlantConfig

    cfg = LearnerConfig(epochs_babble=3, epochs_refine=1, hidden=16, seed=3, contexts=True, context_ratio=1e6,
                        checkpoint_dir=str(tmp_path / "ckpt"))
    rig = InProcessRig(cfg, plant_config=PlantConfig(seed=3), rest_s=0.2, log=lambda s: None)
    rig.babble(4.0, seed=1)
    rig.refine(2, 2.0)
    lib = rig.session.contexts
    assert lib.count == 1 and len(lib.losses[0]) == 2
    rig.session.save_checkpoint()
    back = LearnerSession(dataclasses.replace(cfg, resume=True), log=lambda s: None)
    back.load_checkpoint()
    assert back.contexts.losses == lib.losses and back.contexts.labels == lib.labels


@pytest.mark.slow
@pytest.mark.parametrize("background", [False, True])
def test_session_switches_maps_mid_trial_and_splits_the_record(background):
    """Over the in-process rig: a change seen early in a trial hands the rest to a stored condition.

    ``background``: the look runs in a thread beside the ticks, as in the learner node.
    """
    import copy

    from g2p_learner.pipeline import InProcessRig
    from g2p_learner.session import LearnerConfig
    from quad_sim_driver.plant import PlantConfig

    lines = []
    # No decay after babbling: 4 s of babbling (392 pairs) would take the largest (babble_decay's cap
    # of 1), and this test is about the hand-over, not about maps from a few seconds of babbling
    # (three networks per leg, the scenario this test was written on: with five, these maps track
    # the part before the switch at 0.52 rad, over the RMSE's bound below).
    cfg = LearnerConfig(epochs_babble=3, epochs_refine=1, hidden=16, ensemble=3, seed=3, contexts=True,
                        context_check_s=1.0, babble_prior=0.0, babble_decay=0.0)
    rig = InProcessRig(cfg, plant_config=PlantConfig(seed=3), rest_s=0.2, log=lines.append)
    rig.session.background_checks = background
    rig.babble(4.0, seed=1)
    rig.refine(1, 2.0)
    session, lib = rig.session, rig.session.contexts
    # A stored condition, and a usual loss no trial can match: the next trial's first second says "changed".
    lib.stored[1] = copy.deepcopy(session.maps.state())
    lib.losses[1], lib.rmses[1] = [], []
    lib.losses[0] = [[1e-12] * N_LEGS]
    X, _ = session.dataset.arrays()
    stored = InverseMaps.from_state(lib.stored[1]).predict_batch(X)
    n_seg = len(session.dataset.segments)
    parts = []
    propose = lib.propose_early

    def look(*args, **kwargs):  # the library's own look, recording the part's RMSE it was given
        parts.append(args[6] if len(args) > 6 else kwargs.get("rmse"))
        return propose(*args, **kwargs)

    lib.propose_early = look
    out = rig.refine(1, 2.0)[0]
    assert any("s in: plant changed" in line and "stored condition 1" in line for line in lines)
    # The look had the RMSE of the part so far (its last half), for the second sign.
    assert len(parts) == 1 and np.isfinite(parts[0]) and 0 < parts[0] < 0.5
    segs = session.dataset.segments[n_seg:]
    assert [(s.kind, s.index) for s in segs] == [("trial", 2), ("trial", 2)]
    # The look starts at the first tick 1 s in; the switch is at the first tick after it ends.
    switch_s = segs[1].t_s[0] - segs[0].t_s[0]
    assert segs[0].t_s[-1] < segs[1].t_s[0]
    assert switch_s == pytest.approx(1.01, abs=0.015) if not background else 1.0 < switch_s < 2.0
    closing = len(segs[0]) + len(segs[1]) - out.samples  # the closing blend's ticks are in the record too
    assert abs(closing - cfg.end_blend * cfg.control_rate) <= 1
    # The try had no usual to fail against: taken back, the part before the switch is the transition.
    assert lib.labels[-2:] == [TRANSITION, 1] and lib.current == out.context == 1 and 0 in lib.stored
    assert not np.array_equal(session.maps.predict_batch(X), stored)  # trained on since
    assert len(lib.labels) == len(session.dataset.segments)


def test_a_leg_that_got_stuck_does_not_make_a_change():
    lib, maps = ContextLibrary(), _trained_maps()
    for seed in (1, 2, 3):
        maps, _ = _assign(lib, maps, seed, 1.0)
    X, mask = _trial(4)
    Y = _plant(X, 1.0)
    Y[0] = np.random.default_rng(0).uniform(0, 1, Y[0].shape)  # leg 0 babbled free all trial
    stuck = np.array([True, False, False, False])
    kept, a = lib.assign(maps, X, Y, mask, ON, stuck_legs=stuck)
    assert kept is maps and not (a.new or a.probe) and a.ratio < ON.ratio
    _, a = lib.assign(maps, X, Y, mask, ON)  # the same record, the leg not known to be stuck
    assert a.new


def test_a_young_condition_gets_more_training_steps():
    from g2p_learner.dataset import Segment
    from g2p_learner.session import LearnerConfig, LearnerSession

    cfg = LearnerConfig(contexts=True, max_steps_refine=600, context_young_steps=1500, context_share_trials=2)
    session = LearnerSession(cfg, log=lambda s: None)
    t = np.arange(300) * 0.01
    for i, kind in enumerate(["babble", "trial", "trial", "trial"]):
        session.dataset.append(Segment(kind, i, t, 0.3 * np.sin(t[:, None] + np.arange(8)), np.full((300, 12), 0.1)))
    lib = session.contexts
    lib.labels = [0, 0, 0, 0]
    assert session._step_cap() == 600  # one condition: nothing is young
    lib.labels, lib.current, lib.losses, lib.rmses = [0, 0, 0, 1], 1, {0: [], 1: []}, {0: [], 1: []}
    assert session._step_cap() == 1500  # the new condition's first trial
    lib.labels = [0, 0, 1, 1]
    assert session._step_cap() == 1500  # its second: still at most context_share_trials
    lib.labels = [0, 1, 1, 1]
    assert session._step_cap() == 600  # its third
    lib.current = 0
    assert session._step_cap() == 1500  # condition 0 has no trial of its own left in this stand-in
    for changes in ({"contexts": False}, {"context_young_steps": 0}, {"max_steps_refine": 0}):
        session.config = dataclasses.replace(cfg, **changes)
        assert session._step_cap() == session.config.max_steps_refine
    session.config = dataclasses.replace(cfg, context_share_trials=0)  # the age rules off
    lib.labels, lib.current = [0, 0, 0, 1], 1
    assert session._step_cap() == 600
    with pytest.raises(ValueError, match="context_young_steps"):
        dataclasses.replace(cfg, context_young_steps=-1).validate()


def test_a_new_condition_retrains_at_the_first_step_size_until_it_has_trials_of_its_own():
    from g2p_learner.dataset import Segment
    from g2p_learner.session import LearnerConfig, LearnerSession

    # context_learning_rate_after counts a condition's own trials (the default 0: the small step
    # from a new body's first trial); learning_rate_refine_after counts the session's.
    cfg = LearnerConfig(contexts=True, learning_rate=3e-3, learning_rate_refine=1e-3, learning_rate_refine_after=4,
                        context_learning_rate_after=2)
    session = LearnerSession(cfg, log=lambda s: None)
    t = np.arange(300) * 0.01
    kinds = ["babble"] + ["trial"] * 5
    for i, kind in enumerate(kinds):
        session.dataset.append(Segment(kind, i, t, 0.3 * np.sin(t[:, None] + np.arange(8)), np.full((300, 12), 0.1)))
    session.trials_done = 5
    lib = session.contexts
    lib.labels = [0] * 6
    assert session.refine_step_size() == 1e-3  # one condition: the trials of the session count (5 > 4)
    lib.labels, lib.current, lib.losses, lib.rmses = [0, 0, 0, 0, 0, 1], 1, {0: [], 1: []}, {0: [], 1: []}
    assert session.refine_step_size() == 3e-3  # a new body's first trial
    lib.labels = [0, 0, 0, 1, 1, 1]
    assert session.refine_step_size() == 1e-3  # its third, past context_learning_rate_after
    lib.current = 0
    assert session.refine_step_size() == 3e-3  # condition 0 has two trials of its own in this stand-in
    session.set_config(dataclasses.replace(cfg, context_learning_rate_after=0))
    lib.labels, lib.current = [0, 0, 0, 0, 0, 1], 1
    assert session.refine_step_size() == 1e-3  # the default: a new body takes the small step at once
    session.set_config(dataclasses.replace(cfg, contexts=False))  # the library off: the session's trials
    assert session.refine_step_size() == 1e-3
