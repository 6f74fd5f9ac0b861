"""g2p_common.messages: the drivers' message builders and the motor command check (pure)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from g2p_common.arrays import clip
from g2p_common.messages import joint_state_msg, motor_command_msg, parse_motor_command, tendon_state_msg
from g2p_common.names import JOINT_NAMES, TENDON_NAMES
from g2p_common.robot import RobotState
from g2p_common.timeutil import s_to_stamp, stamp_to_ns
from g2p_common.validate import BadArrayError, finite_array
from g2p_msgs.msg import MotorCommand


def _state() -> RobotState:
    return RobotState(time_s=1.25, position=np.arange(8) * 0.1, velocity=-np.arange(8.0),
                      effort=np.full(8, math.nan), tension=np.linspace(0, 11, 12), command=np.full(12, 2.5))


def test_joint_state_in_the_documented_joint_order_with_stamp():
    msg = joint_state_msg(_state(), s_to_stamp(1.25))
    assert list(msg.name) == list(JOINT_NAMES)
    assert list(msg.position) == pytest.approx(list(np.arange(8) * 0.1))
    assert list(msg.velocity) == list(-np.arange(8.0))
    assert all(math.isnan(e) for e in msg.effort)
    assert stamp_to_ns(msg.header.stamp) == 1_250_000_000


def test_tendon_state_names_tension_command():
    msg = tendon_state_msg(_state(), s_to_stamp(1.25))
    assert list(msg.names) == list(TENDON_NAMES)
    assert list(msg.tension) == pytest.approx(list(np.linspace(0, 11, 12)))
    assert list(msg.command) == [2.5] * 12


def test_motor_command_round_trip_and_rejections():
    stamp_ns, volts = parse_motor_command(motor_command_msg(np.arange(12.0), s_to_stamp(0.03)))
    assert stamp_ns == 30_000_000 and list(volts) == list(np.arange(12.0))
    for bad in ([1.0] * 11, [1.0] * 13, [], [math.nan] + [0.0] * 11, [math.inf] * 12):
        msg = MotorCommand(voltage=bad)
        with pytest.raises(BadArrayError):
            parse_motor_command(msg)
    with pytest.raises(BadArrayError):
        motor_command_msg(np.ones(3), s_to_stamp(0.0))


def test_finite_array_checks_every_value_and_returns_a_copy():
    src = np.array([[1.0, 2.0], [3.0, 4.0]])
    out = finite_array(src, 4, "x")
    out[0] = 9.0
    assert src[0, 0] == 1.0 and out.dtype == np.float64 and out.shape == (4,)
    # Large finite values pass; NaN or inf among them do not, and the message counts them.
    assert list(finite_array([1e200, -1e300, 0.5], 3, "x")) == [1e200, -1e300, 0.5]
    for bad in ([1e200, math.nan, 1.0], [math.inf, 1.0, 2.0], [-math.inf] * 3):
        with pytest.raises(BadArrayError, match=r"x: \d value\(s\) are NaN or infinite"):
            finite_array(bad, 3, "x")
    with pytest.raises(BadArrayError, match="expected 3 values, got 2"):
        finite_array([1.0, 2.0], 3, "x")
    assert finite_array([], None, "x").size == 0


def test_clip_gives_np_clip_values():
    rng = np.random.default_rng(0)
    x = np.r_[rng.normal(0.0, 2.0, 200), math.nan, math.inf, -math.inf]
    lo, hi = rng.uniform(-1.0, 0.0, x.size), rng.uniform(0.0, 1.0, x.size)
    np.testing.assert_array_equal(clip(x, lo, hi), np.clip(x, lo, hi))  # NaN where np.clip gives NaN
    np.testing.assert_array_equal(clip(x, -0.5, 0.5), np.clip(x, -0.5, 0.5))
