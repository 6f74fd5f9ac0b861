"""A minimal motor commander: answers every joint state with a stamped MotorCommand.

Not part of the learning graph: it stands in for the learner + tension controller chain
when the driver alone is exercised (tests, the lockstep benchmark, a quick look at the
model). The voltages are a fixed function of the joint state's stamp, so that two runs
with the same seed give the same commands::

    python -m quad_sim_driver.commander_node --ros-args -p offset_v:=2.0 -p amplitude_v:=2.0

Each motor i gets ``offset_v + amplitude_v * sin(2 pi t / period + 2 pi i / 12)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from g2p_common import qos
from g2p_common.executor import SlicedEventsExecutor
from g2p_common.messages import motor_command_msg
from g2p_common.names import N_TENDONS
from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_common.timeutil import stamp_to_s
from g2p_msgs.msg import MotorCommand


@dataclass(frozen=True)
class CommanderConfig:
    offset_v: float = field(default=2.0, metadata={"doc": "mean voltage of every motor (V)", "dynamic": True})
    amplitude_v: float = field(default=2.0, metadata={"doc": "sine amplitude (V)", "dynamic": True})
    period: float = field(default=1.0, metadata={"doc": "sine period (s of stamp time)", "dynamic": True})


def command_for(t_s: float, cfg: CommanderConfig) -> np.ndarray:
    """The 12 voltages the commander sends for the state stamped ``t_s``."""
    phase = 2.0 * math.pi * (t_s / cfg.period + np.arange(N_TENDONS) / N_TENDONS)
    return cfg.offset_v + cfg.amplitude_v * np.sin(phase)


def _check(cfg: CommanderConfig) -> None:
    if not cfg.period > 0:
        raise ValueError(f"period must be > 0, got {cfg.period}")


class CommanderNode(Node):
    def __init__(self) -> None:
        super().__init__("sim_commander")
        self._params = ParamBinder(self, CommanderConfig(), _check)
        self._pub = self.create_publisher(MotorCommand, "/quad/motor_command", qos.CONTROL)
        self.create_subscription(JointState, "/quad/joint_states", self._on_state, qos.CONTROL)

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp
        self._pub.publish(motor_command_msg(command_for(stamp_to_s(stamp), self._params.config), stamp))


def main(args: list[str] | None = None) -> int:
    return run_node(CommanderNode, args, executor_factory=SlicedEventsExecutor)


if __name__ == "__main__":
    raise SystemExit(main())
