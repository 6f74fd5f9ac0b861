"""config/recorder.yaml holds the recorder's defaults, and the node accepts it."""
from __future__ import annotations

import dataclasses

import yaml
from conftest import REPO

from g2p_learner.recorder_node import RecorderConfig, validate_recorder_config


def test_recorder_yaml_matches_the_defaults():
    params = yaml.safe_load((REPO / "config" / "recorder.yaml").read_text())["recorder"]["ros__parameters"]
    defaults = RecorderConfig()
    assert set(params) == {f.name for f in dataclasses.fields(defaults)}
    for name, value in params.items():
        want = getattr(defaults, name)
        assert (tuple(value) if isinstance(value, list) else value) == want, name
    validate_recorder_config(defaults)
