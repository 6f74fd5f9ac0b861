"""The learner's state machine in-process with the real MuJoCo plant and tension PI:
phases on the robot's clock, checkpoints, determinism, refusals."""
import dataclasses

import numpy as np
import pytest

from g2p_learner.pipeline import InProcessRig
from g2p_learner.session import BABBLE, IDLE, REFINE, LearnerConfig, LearnerSession, RequestError

FAST = LearnerConfig(epochs_babble=3, epochs_refine=1, hidden=16)


def _rig(seed: int = 0, **changes) -> InProcessRig:
    return InProcessRig(dataclasses.replace(FAST, seed=seed, **changes), rest_s=0.2, log=lambda s: None)


@pytest.mark.slow
def test_babble_then_trials_on_the_robot_clock():
    rig = _rig()
    b = rig.babble(4.0, seed=1)
    assert b.samples == 400 - 8 - 2 + 2 or b.samples > 380  # edges of the differentiator window
    assert abs((b.end_s - b.start_s) - 3.99) < 1e-6  # 400 ticks of 10 ms
    out = rig.refine(2, 2.0)
    assert [o.trial for o in out] == [1, 2]
    assert out[1].dataset_size > out[0].dataset_size > b.dataset_size
    assert all(len(o.rmse) == 8 and o.samples == 200 for o in out)


def test_modes_of_the_ticks():
    rig = _rig()
    s = rig.session
    assert s.tick(0.0, np.zeros(8))[1] == IDLE
    phase = s.begin_babble(0.045, seed=0)
    modes = [s.tick(0.01 * k, np.zeros(8))[1] for k in range(1, 8)]
    assert modes[:5] == [BABBLE] * 5 and modes[5:] == [IDLE, IDLE]
    assert phase.done.is_set() and len(phase.log) == 5
    with pytest.raises(RequestError, match="babble"):
        s.begin_trial(1.0, lambda t: (np.zeros(8),) * 3, "trot")  # no maps yet


def test_a_stale_tick_is_not_recorded():
    s = LearnerSession(FAST, log=lambda m: None)
    phase = s.begin_babble(1.0, seed=0)
    s.tick(1.00, np.zeros(8))
    s.tick(1.01, np.zeros(8))
    _, mode, _, _ = s.tick(1.005, np.zeros(8))  # older than the last tick
    assert mode == BABBLE and s.stale_ticks == 1 and len(phase.log) == 2


def test_busy_and_bad_durations_are_refused():
    s = LearnerSession(FAST, log=lambda m: None)
    s.begin_babble(1.0, seed=0)
    with pytest.raises(RequestError, match="busy"):
        s.begin_babble(1.0, seed=0)
    for d in (0.0, -1.0, float("inf"), 1e9):
        with pytest.raises(RequestError):
            LearnerSession(FAST, log=lambda m: None).begin_babble(d, seed=0)


@pytest.mark.slow
def test_same_seed_same_run_other_seed_other_run():
    def run(seed):
        rig = _rig(seed)
        rig.babble(3.0, seed=seed)
        o = rig.refine(1, 2.0)[0]
        return o.rmse, rig.plant.read().position

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


@pytest.mark.slow
def test_later_trials_retrain_at_the_refinement_step_size():
    rig = _rig(learning_rate_refine=1e-4, learning_rate_refine_after=1)
    rig.babble(3.0, seed=1)
    assert rig.session.maps._opt.param_groups[0]["lr"] == FAST.learning_rate
    steps = []
    for _ in range(3):
        rig.refine(1, 2.0)
        steps.append(rig.session.maps._opt.param_groups[0]["lr"])
    assert steps == [FAST.learning_rate, 1e-4, 1e-4]  # the first trial's retraining, then the later ones
    rig.session.config = dataclasses.replace(rig.session.config, learning_rate_refine=0.0)  # off
    assert rig.session.refine_step_size() == FAST.learning_rate
    for bad in ({"learning_rate_refine": -1e-3}, {"learning_rate_refine": float("inf")},
                {"learning_rate_refine_after": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            dataclasses.replace(FAST, **bad).validate()


def _weight_norm_after_babbling(**changes) -> float:
    """Squared norm of all weights after 3 s of babbling with these settings."""
    r = _rig(**changes)
    r.babble(3.0, seed=1)
    return float(sum((p.detach() ** 2).sum() for p in r.session.maps.params.values()))


@pytest.mark.slow
def test_the_babbling_prior_decays_the_training_after_babbling_only():
    rig = _rig(babble_prior=0.6, weight_decay=1e-6)
    b = rig.babble(3.0, seed=1)
    decay = rig.session.maps._opt.param_groups[0]["weight_decay"]
    assert decay == pytest.approx(1e-6 + 0.6 / b.dataset_size)  # fades with the number of pairs
    rig.refine(1, 2.0)
    assert rig.session.maps._opt.param_groups[0]["weight_decay"] == 1e-6  # trials: weight_decay alone
    assert _weight_norm_after_babbling(babble_prior=50.0) < 0.8 * _weight_norm_after_babbling(babble_prior=0.0)
    for bad in (-1.0, float("nan"), 101.0):
        with pytest.raises(ValueError, match="babble_prior"):
            dataclasses.replace(FAST, babble_prior=bad).validate()


@pytest.mark.slow
def test_the_decoupled_babbling_decay_fades_with_the_pairs_and_spares_the_retrainings(monkeypatch):
    from g2p_learner import inverse_map

    calls, fit = [], inverse_map.InverseMaps.fit

    def recording_fit(self, *args, **kwargs):  # the real fit, with its decay noted
        calls.append(kwargs.get("decoupled_decay", 0.0))
        return fit(self, *args, **kwargs)

    monkeypatch.setattr(inverse_map.InverseMaps, "fit", recording_fit)
    rig = _rig(babble_decay=600.0)
    b = rig.babble(3.0, seed=1)
    rig.refine(1, 2.0)
    monkeypatch.undo()
    assert calls[0] == pytest.approx(min(600.0 / b.dataset_size, 1.0))  # the training after babbling
    assert calls[1:] == [0.0]  # the retraining after the trial: none
    assert _rig(babble_decay=1e5).session.config.babble_decay == 1e5
    assert _weight_norm_after_babbling(babble_decay=2000.0) < 0.9 * _weight_norm_after_babbling(babble_decay=0.0)
    for bad in (-1.0, float("nan"), float("inf"), 2e6):
        with pytest.raises(ValueError, match="babble_decay"):
            dataclasses.replace(FAST, babble_decay=bad).validate()


def _adam_steps(maps) -> int:
    return int(next(iter(maps._opt.state.values()))["step"])


@pytest.mark.slow
def test_a_retraining_on_little_data_takes_at_least_min_steps_refine():
    counts = {}
    for floor in (0, 40, 45):
        rig = _rig(min_steps_refine=floor, min_steps_babble=0, batch_size=256)
        rig.babble(3.0, seed=1)
        before = _adam_steps(rig.session.maps)
        rig.refine(1, 2.0)  # a few hundred pairs: a step or two of 256 per epoch, epochs_refine 1
        counts[floor] = _adam_steps(rig.session.maps) - before
        per_epoch = len(rig.session.dataset) // 256
    assert per_epoch >= 1 and counts[0] == per_epoch  # epochs_refine 1
    assert counts[40] == -(-40 // per_epoch) * per_epoch and counts[45] == -(-45 // per_epoch) * per_epoch
    assert counts[45] >= 45  # in whole epochs
    capped = _rig(min_steps_refine=40, max_steps_refine=10, min_steps_babble=0, batch_size=256)
    capped.babble(3.0, seed=1)
    before = _adam_steps(capped.session.maps)
    capped.refine(1, 2.0)
    assert _adam_steps(capped.session.maps) - before == 10  # max_steps_refine still caps
    with pytest.raises(ValueError, match="min_steps_refine"):
        dataclasses.replace(FAST, min_steps_refine=-1).validate()


@pytest.mark.slow
def test_checkpoint_round_trip_gives_the_same_predictions_and_progress(tmp_path):
    rig = _rig(checkpoint_dir=str(tmp_path / "ck"))
    rig.babble(3.0, seed=2)
    rig.refine(1, 2.0)
    folder = rig.session.save_checkpoint()
    assert sorted(p.name for p in folder.iterdir()) == ["dataset.npz", "maps.pt", "progress.json"]
    back = LearnerSession(dataclasses.replace(FAST, checkpoint_dir=str(folder), resume=True), log=lambda m: None)
    back.load_checkpoint()
    X, _ = rig.session.dataset.arrays()
    np.testing.assert_array_equal(back.maps.predict_batch(X), rig.session.maps.predict_batch(X))
    assert back.trials_done == 1 and len(back.dataset) == len(rig.session.dataset)
    assert back.outcomes[0].rmse == rig.session.outcomes[0].rmse
    # A second save replaces the first atomically; a missing folder is a clear error.
    rig.session.save_checkpoint()
    assert not (tmp_path / "ck.tmp").exists() and not (tmp_path / "ck.old").exists()
    with pytest.raises(FileNotFoundError, match="no learner checkpoint"):
        LearnerSession(FAST, log=lambda m: None).load_checkpoint(tmp_path / "elsewhere")


@pytest.mark.slow
def test_refine_state_tick_publishes_desired_and_trial_number():
    rig = _rig()
    rig.babble(3.0, seed=0)
    s = rig.session
    s.begin_trial(1.0, rig.task.sample, "trot")
    act, mode, trial, desired = s.tick(rig.plant.time_s, rig.plant.read().position)
    assert mode == REFINE and trial == 1 and act.shape == (12,)
    np.testing.assert_allclose(desired[0], rig.task.sample(0.0)[0])


@pytest.mark.slow
def test_trial_closes_on_the_centre_pose_and_holds_it_until_released():
    # No stuck-leg recovery: after 3 s of babbling a leg may stick, and its recovery would restart
    # its blend (tested elsewhere); here the reference must be the task's once the blend is over.
    rig = _rig(end_blend=0.5, start_blend=0.2, recover=False)
    rig.babble(3.0, seed=0)
    s = rig.session
    phase = s.begin_trial(1.0, rig.task.sample, "trot", rig.task.period_s)
    while not phase.done.is_set():
        rig.tick()
    assert len(phase.log) == 100 and len(phase.closing) == 50  # 1 s scored, 0.5 s closing
    centre = rig.task.sample(np.linspace(0, rig.task.period_s, 200, endpoint=False))[0].mean(axis=0)
    np.testing.assert_allclose(phase.controller.reference(1.5)[0], centre, atol=1e-12)
    np.testing.assert_allclose(phase.controller.reference(0.9)[0], rig.task.sample(0.9)[0])
    act, mode, _, _ = s.tick(rig.plant.time_s + 1.0, rig.plant.read().position)
    assert mode == IDLE and np.array_equal(act, phase.last_act)  # held between trials
    out = s.finish_trial(phase)
    assert out.samples == 100 and len(s.dataset.segments[-1]) == 150  # closing ticks are data too
    s.release_hold()
    act, mode, _, _ = s.tick(rig.plant.time_s + 2.0, rig.plant.read().position)
    assert mode == IDLE and not act.any()


@pytest.mark.slow
def test_the_tick_on_a_trials_duration_is_closing_whatever_the_float_error_of_its_time():
    # A trial that started at 31.72 s (seen in a CI run): the tick 4 s later comes out 3.9999999999999964 s
    # after the start in float seconds. It belongs to the closing part, live and rebuilt from a recording
    # alike (the offline trainer reads the duration back from the stamps: the first tick at or after it).
    t0, ticks = 31.72, 600
    assert round((t0 + 4.0) * 1e9) * 1e-9 - round(t0 * 1e9) * 1e-9 < 4.0
    rig = _rig(end_blend=2.0, recover=False)
    rig.babble(3.0, seed=0)
    s = rig.session
    phase = s.begin_trial(4.0, rig.task.sample, "trot", rig.task.period_s)
    times = [round((t0 + 0.01 * k) * 1e9) * 1e-9 for k in range(ticks + 2)]
    q = rig.plant.read().position
    modes = [s.tick(t, q)[1] for t in times]
    assert modes[:ticks] == [REFINE] * ticks and phase.done.is_set()
    assert len(phase.log) == 400 and len(phase.closing) == 200
    assert phase.closing.t_s[0] == times[400]
    rebuilt = s.recorded_phase(REFINE, [(t, q, q, np.zeros(12)) for t in times[:ticks]], 4.0, "trot")
    assert len(rebuilt.log) == 400 and len(rebuilt.closing) == 200


@pytest.mark.slow
def test_learning_again_from_the_records_gives_the_live_maps():
    """What an offline trainer does with a recorded run: the same records in order, the same maps."""
    rig = _rig(seed=6)
    rig.babble(3.0, seed=6)
    rig.refine(2, 2.0)
    live = rig.session
    again = LearnerSession(live.config, log=lambda m: None)
    babble, *trials = live.dataset.segments
    again.learn_babble(babble)
    for seg in trials:
        again.learn_trial(seg)
    X, _ = live.dataset.arrays()
    np.testing.assert_array_equal(again.maps.predict_batch(X), live.maps.predict_batch(X))
    assert again.trials_done == 2


@pytest.mark.slow
def test_integral_feedback_waits_for_ki_after_trials():
    rig = _rig(ki=500.0, ki_after=2)
    rig.babble(3.0, seed=1)
    gains = []
    for _ in range(3):
        phase = rig.session.begin_trial(1.0, rig.task.sample, rig.kind, getattr(rig.task, "period_s", None))
        gains.append(phase.controller.fb.ki)
        rig._run_phase(phase)
        rig.session.finish_trial(phase)
    assert gains == [0.0, 0.0, 500.0]
    # ki still follows a delay read from babbling (the same factor as kp and kv)
    rig.session.delay_ticks = 2
    phase = rig.session.begin_trial(1.0, rig.task.sample, rig.kind, getattr(rig.task, "period_s", None))
    assert phase.controller.fb.ki == pytest.approx(250.0)
    rig._run_phase(phase)
    rig.session.finish_trial(phase)
    with pytest.raises(ValueError, match="ki_after"):
        dataclasses.replace(FAST, ki_after=-1).validate()


@pytest.mark.slow
def test_pipeline_idle_before_picks_another_noise_draw(tmp_path):
    """`--idle-before` changes the run only through the idle ticks (a repeat is the same to the bit)."""
    import json

    from g2p_learner.pipeline import main

    quick = ["--babble", "3", "--trials", "1", "--trial-duration", "2", "--seed", "1",
             "--set", "epochs_babble=2", "--set", "min_steps_babble=20", "--set", "ensemble=1",
             "--set", "hidden=16"]

    def run(idle: str, name: str) -> dict:
        out = tmp_path / name
        assert main([*quick, "--idle-before", idle, "--json", str(out)]) == 0
        return json.loads(out.read_text())

    a, b, c = run("0.5", "a.json"), run("0.5", "b.json"), run("0", "c.json")
    assert a["babble_loss"] == b["babble_loss"] and a["rmse_deg"] == b["rmse_deg"]
    assert a["babble_loss"] != c["babble_loss"]
    with pytest.raises(SystemExit, match="idle-before"):
        main([*quick, "--idle-before", "-1"])
