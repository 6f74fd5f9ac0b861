"""The learner's parameter file agrees with the defaults, and bad settings are refused."""
import dataclasses
import re

import pytest
import yaml
from conftest import REPO

from g2p_learner.config_yaml import render
from g2p_learner.param_names import GROUPS, flatten, param_name
from g2p_learner.session import LearnerConfig


def test_committed_parameter_file_matches_the_defaults():
    committed = (REPO / "config" / "learner.yaml").read_text()
    assert committed == render(), "regenerate with: python -m g2p_learner.config_yaml > config/learner.yaml"
    params = yaml.safe_load(committed)["learner"]["ros__parameters"]
    assert params["trial_duration"] == 20.0 and "seed" in params and params["preset"] == "default"
    # Groups count as one entry; they are listed commented out, so that the preset decides them.
    groups = re.findall(r"^    # (\w+):  # ", committed, flags=re.M)
    assert groups == list(GROUPS)
    assert len(params) + len(groups) <= 20
    # Uncommented, the groups are a valid parameter file of every setting, at the defaults.
    text = re.sub(r"^    # (\w+):  # .*$", r"    \1:", committed, flags=re.M)
    text = re.sub(r"^    #   (\w+): ", r"      \1: ", text, flags=re.M)
    values = flatten(yaml.safe_load(text)["learner"]["ros__parameters"])
    from g2p_learner.learner_node import LearnerNodeConfig
    cfg = LearnerNodeConfig()
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        assert values[param_name(f.name)] == (list(v) if isinstance(v, tuple) else v), f.name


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
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(LearnerConfig(), **changes).validate()
