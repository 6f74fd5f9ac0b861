"""The shipped parameter files step the simulated plant at the packaged model's own time step."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from quad_hw_bridge import daq_config
from quad_sim_driver.plant import PlantConfig
from quad_sim_driver.sim_driver_node import DriverConfig, plant_config, validate_driver_config

REPO = Path(__file__).resolve().parents[1]
MODEL_STEP_S = PlantConfig().physics_dt_s


def _params(name: str, node: str) -> dict:
    return yaml.safe_load((REPO / "config" / name).read_text())[node]["ros__parameters"]


def test_sim_driver_yaml_steps_the_physics_at_the_model_step():
    params = _params("sim_driver.yaml", "sim_driver")
    cfg = DriverConfig(physics_rate=float(params["physics_rate"]), control_rate=float(params["control_rate"]))
    validate_driver_config(cfg)
    assert plant_config(cfg).physics_dt_s == pytest.approx(MODEL_STEP_S, rel=1e-12)


def test_daq_sim_yaml_steps_the_physics_at_the_model_step():
    cfg = daq_config.build(daq_config.load_params_file(REPO / "config" / "daq_sim.yaml"))
    assert cfg.physics_dt == pytest.approx(MODEL_STEP_S, rel=1e-12)
