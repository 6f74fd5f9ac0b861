"""Messages of the robot drivers, built and checked in one place.

The simulated driver (``sim_driver``) and the hardware bridge (``hw_bridge``) publish the same
``/quad/joint_states`` and ``/quad/tendon_state`` from a :class:`g2p_common.robot.RobotState`
and accept the same ``/quad/motor_command``; these helpers make sure the two cannot differ
(names, order, units, stamps).
"""
from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from g2p_common.names import JOINT_NAMES, N_TENDONS, TENDON_NAMES
from g2p_common.robot import RobotState
from g2p_common.timeutil import stamp_to_ns
from g2p_common.validate import finite_array
from g2p_msgs.msg import MotorCommand, TendonState

_JOINT_NAMES = list(JOINT_NAMES)
_TENDON_NAMES = list(TENDON_NAMES)


def _doubles(values: np.ndarray) -> array.array:
    """A float64 message field from a numpy array (the fastest assignment rclpy accepts)."""
    return array.array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


def joint_state_msg(state: RobotState, stamp: Time, frame_id: str = "") -> JointState:
    """``sensor_msgs/JointState`` of the eight joints in the joint order (g2p_common.names).

    Args:
        state: the sample (position rad, velocity rad/s, effort N m; NaN effort where unknown).
        stamp: the time of the sample (sim time in simulation).
        frame_id: header frame, empty by default.

    Returns:
        a new message.
    """
    msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.name = _JOINT_NAMES
    msg.position = _doubles(state.position)
    msg.velocity = _doubles(state.velocity)
    msg.effort = _doubles(state.effort)
    return msg


def tendon_state_msg(state: RobotState, stamp: Time) -> TendonState:
    """``g2p_msgs/TendonState``: measured tensions (N) and last applied voltages (V), 12 each.

    Args:
        state: the sample.
        stamp: the time of the sample.

    Returns:
        a new message.
    """
    msg = TendonState()
    msg.header.stamp = stamp
    msg.names = _TENDON_NAMES
    msg.tension = _doubles(state.tension)
    msg.command = _doubles(state.command)
    return msg


def motor_command_msg(voltage: np.ndarray, stamp: Time) -> MotorCommand:
    """``g2p_msgs/MotorCommand`` with 12 amplifier voltages (V), stamped with the tick it answers.

    Raises:
        BadArrayError: if ``voltage`` is not 12 finite numbers.
    """
    msg = MotorCommand()
    msg.header.stamp = stamp
    msg.voltage = _doubles(finite_array(voltage, N_TENDONS, "motor command voltage"))
    return msg


def parse_motor_command(msg: MotorCommand) -> tuple[int, np.ndarray]:
    """Check a received motor command.

    Args:
        msg: the message.

    Returns:
        (stamp in ns, the 12 voltages as a new float64 array). Clamping to the amplifier's
        range is left to the backend.

    Raises:
        BadArrayError: if the voltage array does not hold exactly 12 finite values.
    """
    return stamp_to_ns(msg.header.stamp), finite_array(msg.voltage, N_TENDONS, "motor command voltage")
