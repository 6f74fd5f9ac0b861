"""The simulated plant behind the DAQ protocol: hardware-in-the-loop runs without hardware.

The :class:`~quad_sim_driver.plant.QuadPlant` is paced by the DAQ loop's wall clock: before
every read and every write the plant is stepped up to the current time, so a command acts
from the physics step at which it arrived (plus the plant's own ``command_delay``) and a
sample shows the plant at the moment of the tick. Encoder angles leave the plant quantised
and are turned back into raw counts with the DAQ side's calibration, so the bridge sees
exactly what real encoders would give. Network latency, jitter and loss are emulated by the
DAQ loop (see :class:`quad_hw_bridge.daq_core.LinkEmulator`), not here.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from g2p_common.names import N_TENDONS
from quad_hw_bridge.daq_backend import DaqBackend, DaqBackendError
from quad_hw_bridge.daq_config import DaqServerConfig
from quad_hw_bridge.protocol import AnalogKind
from quad_sim_driver.plant import PhysicsError, PlantConfig, QuadPlant

log = logging.getLogger("quad_hw_bridge.sim")


def plant_config(cfg: DaqServerConfig) -> PlantConfig:
    """The plant settings that the DAQ configuration implies.

    Raises:
        ValueError: if the control period is not a whole number of physics steps, or the
            calibration's resolution is not the plant encoder's (4 x pulses per revolution).
    """
    if cfg.counts_per_rev % 4:
        raise ValueError(f"counts_per_rev {cfg.counts_per_rev} must be 4 x the simulated encoder's pulses per rev")
    period = cfg.period_s
    steps = period / cfg.physics_dt
    if abs(steps - round(steps)) > 1e-6:
        raise ValueError(f"1/control_rate = {period} s must be a whole number of physics_dt = {cfg.physics_dt} s")
    return PlantConfig(
        seed=int(cfg.seed), physics_dt_s=float(cfg.physics_dt), sample_period_s=period,
        mass_scale=cfg.mass_scale, damping_scale=cfg.damping_scale, friction_scale=cfg.friction_scale,
        motor_strength=tuple(cfg.motor_strength), command_delay_s=cfg.command_delay,
        encoder_ppr=cfg.counts_per_rev // 4,
    )


class SimBackend(DaqBackend):
    """QuadPlant behind the DAQ backend interface, stepped to the wall clock.

    Args:
        cfg: DAQ configuration (plant settings, calibration, control rate).
        t0_s: the DAQ clock at which plant time 0 is (the loop's start).

    Raises:
        ValueError: on plant settings the plant refuses.
    """

    analog_kind = AnalogKind.TENSION_N
    is_sim = True
    # The plant is stepped to the scheduled tick time before a read, so a tick the loop
    # serves late (a busy machine) still samples the plant on the period's grid.
    samples_on_schedule = True

    def __init__(self, cfg: DaqServerConfig, t0_s: float) -> None:
        self.plant = QuadPlant(plant_config(cfg))
        self._calib = cfg.calibration()
        self._t0_s = t0_s - self.plant.time_s
        self._dt = float(cfg.physics_dt)

    def advance(self, t_s: float) -> None:
        """Step the plant up to DAQ time ``t_s`` (whole physics steps; never backwards).

        Raises:
            DaqBackendError: if the simulation diverged (the plant is reset).
        """
        behind_s = (t_s - self._t0_s) - self.plant.time_s
        n = math.floor(behind_s / self._dt + 1e-9)
        if n <= 0:
            return
        try:
            self.plant.step(n * self._dt)
        except PhysicsError as exc:
            self.plant.reset()
            raise DaqBackendError(f"simulated plant diverged and was reset: {exc}") from exc

    def read(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        self.advance(t_s)
        state = self.plant.read()
        return self._calib.to_counts(state.position), np.asarray(state.tension, dtype=np.float64)

    def write(self, voltage: np.ndarray, t_s: float) -> None:
        self.advance(t_s)
        self.plant.write(voltage)

    def reset(self, t_s: float) -> None:
        self.advance(t_s)
        self.plant.reset()
        self.plant.write(np.zeros(N_TENDONS))

    def close(self) -> None:
        self.plant.close()
