"""The learner's parameter file agrees with the defaults, and bad settings are refused."""
import pytest
import yaml
from conftest import REPO

from g2p_learner.config_yaml import render
from g2p_learner.session import LearnerConfig


def test_committed_parameter_file_matches_the_defaults():
    committed = (REPO / "config" / "learner.yaml").read_text()
    assert committed == render(), "regenerate with: python -m g2p_learner.config_yaml > config/learner.yaml"
    params = yaml.safe_load(committed)["learner"]["ros__parameters"]
    assert params["trial_duration"] == 20.0 and "seed" in params


@pytest.mark.parametrize("changes, match", [
    ({"trial_duration": 0.0}, "trial_duration"), ({"lag_ticks": -1}, "lag_ticks"),
    ({"resume": True}, "checkpoint_dir"), ({"hidden": 0}, "hidden"), ({"kp": -1.0}, "kp"),
    ({"babble_high": 2.0}, "range"), ({"weighting": "newest"}, "weighting"), ({"smooth_window": 4}, "odd"),
    ({"min_steps_babble": -1}, "min_steps_babble"), ({"babble_weight": 0.0}, "babble_weight"),
    ({"stuck_error": 0.0}, "stuck_error"), ({"recover_max": float("nan")}, "recover_max"),
    ({"train_threads_paused": 0}, "train_threads_paused"), ({"train_threads_paused": 65}, "train_threads_paused"),
    ({"cocontract_ridge": 0.0}, "cocontract_ridge"), ({"cocontract_ridge": float("inf")}, "cocontract_ridge"),
])
def test_bad_settings_refused(changes, match):
    import dataclasses
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(LearnerConfig(), **changes).validate()
