"""What the DAQ-side loop needs of its I/O: read encoders and analog inputs, write voltages.

Two implementations: :mod:`quad_hw_bridge.nidaqmx_backend` (the real DAQ cards) and
:mod:`quad_hw_bridge.sim_backend` (the simulated plant, for hardware-in-the-loop runs
without hardware). Both are pure Python without rclpy. Times are seconds of the DAQ loop's
monotonic clock.
"""
from __future__ import annotations

import abc

import numpy as np

from quad_hw_bridge.protocol import AnalogKind


class DaqBackendError(RuntimeError):
    """Reading or writing the I/O failed; the loop zeroes the motors and reports a fault."""


class DaqBackend(abc.ABC):
    """Encoders in, amplifier voltages out."""

    analog_kind: AnalogKind = AnalogKind.NONE
    is_sim: bool = False
    #: True if the backend can sample the robot at the tick's scheduled instant even when the
    #: loop wakes late (a simulation; hardware-timed sampling). The loop then reads at, and
    #: stamps the STATE with, the scheduled time, so samples lie on the control period's grid.
    #: False (software-timed reads): the time at which the loop actually read.
    samples_on_schedule: bool = False

    @abc.abstractmethod
    def read(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Sample the inputs at ``t_s``.

        Returns:
            (8 raw encoder counts as int64, 12 analog readings in the unit of ``analog_kind``).

        Raises:
            DaqBackendError: if the I/O failed.
        """

    @abc.abstractmethod
    def write(self, voltage: np.ndarray, t_s: float) -> None:
        """Output 12 amplifier voltages (already limited) from ``t_s`` on.

        Raises:
            DaqBackendError: if the I/O failed.
        """

    @abc.abstractmethod
    def reset(self, t_s: float) -> None:
        """Motors off and, where possible, the robot back in its initial state."""

    def tick(self, t_s: float) -> None:  # noqa: B027 - optional hook
        """Called once per control tick (e.g. to feed a hardware watchdog)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Zero all outputs and release the I/O. Safe to call twice."""
