"""Presets of the learner: `paper` is the seed paper's G2P and nothing else, explicit settings win,
and every entry point (the config layer, the node's parameters, the pipeline, the offline trainer) takes it."""
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from g2p_common.params import ParamBinder
from g2p_learner import presets
from g2p_learner.offline_train import OfflineError, apply_settings
from g2p_learner.session import LearnerConfig


def test_default_preset_is_the_field_defaults_and_each_component_is_on_there():
    assert LearnerConfig.for_preset("default") == LearnerConfig()
    cfg = LearnerConfig()
    for c in presets.COMPONENTS:
        on = {k: getattr(cfg, k) for k in c.on}
        if presets.default_in_preset(c.name):
            assert on == dict(c.on), c.name
        else:
            assert on == dict(c.off), c.name
        assert set(c.on) == set(c.off), c.name
        assert dict(c.on) != dict(c.off), c.name


def test_each_component_names_the_module_that_holds_its_code():
    package = Path(presets.__file__).parent
    for c in presets.COMPONENTS:
        assert c.where and (package / c.where).is_file(), (c.name, c.where)


def test_paper_preset_leaves_every_component_out():
    paper = LearnerConfig.for_preset("paper")
    paper.validate()
    assert paper.preset == "paper"
    assert (paper.hidden, paper.ensemble, paper.hidden_activation) == (6, 1, "linear")
    assert paper.feedback and paper.task_memory_gain == 0 and paper.ki == 0 and not paper.contexts
    assert not paper.recover and paper.monotone_steps == 0 and not paper.cocontract
    assert paper.babble_weight == 1.0 and paper.delay_ticks == 0 and not paper.clip_inputs
    assert LearnerConfig().with_preset("paper") == paper


def test_explicit_settings_override_the_preset():
    cfg = LearnerConfig.for_preset("paper", hidden=12, seed=4)
    assert (cfg.hidden, cfg.seed, cfg.ensemble) == (12, 4, 1)
    with pytest.raises(ValueError, match="preset must be one of"):
        LearnerConfig.for_preset("papers")
    with pytest.raises(ValueError, match="preset must be one of"):
        LearnerConfig(preset="papers").validate()
    with pytest.raises(ValueError, match="unknown component"):
        presets.component("nonsense")


@pytest.mark.ros
def test_node_parameters_take_the_preset_and_the_grouped_names(ros_domain):
    from g2p_learner.learner_node import LearnerNodeConfig

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("learner_probe", context=ctx, parameter_overrides=[
        Parameter("preset", value="paper"), Parameter("maps.hidden", value=12), Parameter("seed", value=3)])
    try:
        binder = ParamBinder(node, LearnerNodeConfig())
        assert binder.config == dataclasses.replace(LearnerNodeConfig().with_preset("paper"), hidden=12, seed=3)
        assert node.get_parameter("maps.ensemble").value == 1  # the preset's, as declared
        assert node.get_parameter("feedback.ki").value == 0.0
        assert not node.has_parameter("hidden")
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_offline_settings_apply_the_preset_first():
    cfg = apply_settings(LearnerConfig(), {"maps.hidden": 12, "preset": "paper"}, strict=True)
    assert (cfg.preset, cfg.hidden, cfg.ensemble) == ("paper", 12, 1)
    nested = apply_settings(LearnerConfig(), {"feedback": {"kp": 300.0}, "hidden": 8}, strict=True)
    assert (nested.kp, nested.hidden) == (300.0, 8)
    with pytest.raises(OfflineError, match="preset"):
        apply_settings(LearnerConfig(), {"preset": "fast"}, strict=True)


def test_paper_preset_runs_without_any_addition():
    from g2p_learner.pipeline import InProcessRig
    from quad_sim_driver.plant import PlantConfig

    rig = InProcessRig(LearnerConfig.for_preset("paper", seed=2), PlantConfig(seed=2), log=lambda _line: None)
    rig.babble(10.0, 2)
    assert rig.session.delay is None and rig.session.delay_ticks == 0  # no delay estimation
    assert rig.session.maps.config.ensemble == 1
    (out,) = rig.refine(1, 3.0)
    assert out.recoveries == 0 and out.held == 0 and out.lifted == 0
    assert not rig.session.memory and np.isfinite(out.rmse_mean)


@pytest.mark.slow
def test_pipeline_takes_a_preset():
    res = subprocess.run([sys.executable, "-m", "g2p_learner.pipeline", "--preset", "paper", "--babble", "6",
                          "--trials", "1", "--trial-duration", "2", "--set", "maps.hidden=4"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "summary: preset paper" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "g2p_learner.pipeline", "--preset", "fast"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "invalid choice" in bad.stderr
