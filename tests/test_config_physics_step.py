"""The shipped parameter files step the simulated plant of the node graph at 1 ms.

The packaged model steps at 2 ms in-process, where learning was measured at the level of the
1 ms model. Over the node graph one experiment at 2 ms lost a leg from trial 10 on while the
same experiment at 1 ms ended at 0.28 deg (docs/results.md, "Physics step over the graph"), so
the graph keeps the reference model's 1 ms step until more runs decide.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from quad_hw_bridge import daq_config
from quad_sim_driver.model import REFERENCE_PHYSICS_DT_S
from quad_sim_driver.sim_driver_node import DriverConfig, plant_config, validate_driver_config

REPO = Path(__file__).resolve().parents[1]


def _params(name: str, node: str) -> dict:
    return yaml.safe_load((REPO / "config" / name).read_text())[node]["ros__parameters"]


def test_sim_driver_yaml_steps_the_graph_physics_at_1_ms():
    params = _params("sim_driver.yaml", "sim_driver")
    cfg = DriverConfig(physics_rate=float(params["physics_rate"]), control_rate=float(params["control_rate"]))
    validate_driver_config(cfg)
    assert plant_config(cfg).physics_dt_s == pytest.approx(REFERENCE_PHYSICS_DT_S, rel=1e-12)


def test_daq_sim_yaml_steps_the_physics_at_1_ms():
    cfg = daq_config.build(daq_config.load_params_file(REPO / "config" / "daq_sim.yaml"))
    assert cfg.physics_dt == pytest.approx(REFERENCE_PHYSICS_DT_S, rel=1e-12)
