"""The one interface behind which the simulated and the real robot sit.

The ROS-side driver node (``sim_driver`` or ``hw_bridge``) owns a :class:`RobotBackend`;
nothing above the driver can tell which one runs. All arrays follow the joint and tendon orders
of :mod:`g2p_common.names`.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotState:
    """One sample of the robot.

    Attributes:
        time_s: time of the sample (robot time: sim time, or the DAQ clock).
        position: 8 joint angles (rad), as the encoders report them.
        velocity: 8 joint velocities (rad/s), estimated causally from the angles.
        effort: 8 joint torques (N m) where known, else NaN.
        tension: 12 measured tendon tensions (N).
        command: 12 amplifier voltages (V) last applied.
    """

    time_s: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    tension: np.ndarray
    command: np.ndarray


class RobotBackend(abc.ABC):
    """Read state, write command, reset: what a driver node needs of a robot."""

    @abc.abstractmethod
    def read(self) -> RobotState:
        """The latest state."""

    @abc.abstractmethod
    def write(self, voltage: np.ndarray) -> None:
        """Send 12 amplifier voltages (V); the backend clamps them to its range."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Put the robot back in its initial state, motors off."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (sockets, devices); motors are left off."""
