"""A small real node for the fallback ``ros2`` tests: services, topics, parameters, sim time.

Endpoints (relative to the node, so ``--ros-args -r __node:=demo`` puts them under ``/demo``):

- services ``~/trigger`` (std_srvs/Trigger, counts calls), ``~/babble`` (g2p_msgs/Babble: answers
  ``samples = duration * 100`` and the seed in ``message``), ``~/refine`` (g2p_msgs/Refine: one
  TrialResult per trial), ``~/last_command`` (std_srvs/Trigger: the last ``~/command`` voltages
  and how many arrived, and the last ``~/stamped`` stamp, as YAML in ``message``), ``~/quit``
  (std_srvs/Trigger: the node shuts down without answering, as on Ctrl-C during a call);
- topics ``~/activation`` (g2p_msgs/Activation, reliable, every 50 ms of the node's clock),
  ``~/latched`` (std_msgs/String, transient local, once), and subscriptions ``~/command``
  (g2p_msgs/MotorCommand), ``~/stamped`` (std_msgs/Header);
- parameters from a frozen dataclass through the project's ParamBinder: ``gain`` (dynamic,
  must be > 0), ``weights`` (dynamic, two floats), ``seed`` (read-only), ``publish_clock``
  (read-only: publish ``/clock`` itself, running ``clock_speed`` times faster than wall time).
"""
from __future__ import annotations

import dataclasses
import sys

import yaml
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from g2p_common import qos
from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_common.timeutil import ns_to_stamp, stamp_to_ns
from g2p_msgs.msg import Activation, MotorCommand, TrialResult
from g2p_msgs.srv import Babble, Refine

CLOCK_PERIOD_S = 0.01
ACTIVATION_PERIOD_S = 0.05


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    gain: float = dataclasses.field(default=1.0, metadata={"doc": "a gain, > 0", "dynamic": True})
    weights: tuple = dataclasses.field(default=(1.0, 1.0), metadata={"doc": "two weights", "dynamic": True})
    seed: int = dataclasses.field(default=0, metadata={"doc": "fixed at start"})
    publish_clock: bool = dataclasses.field(default=False, metadata={"doc": "publish /clock"})
    clock_speed: float = dataclasses.field(default=2.0, metadata={"doc": "sim seconds per wall second"})


def validate(cfg: DemoConfig) -> None:
    if not cfg.gain > 0:
        raise ValueError(f"gain must be > 0, got {cfg.gain}")
    if len(cfg.weights) != 2:
        raise ValueError(f"weights takes 2 values, got {len(cfg.weights)}")


class DemoNode(Node):
    def __init__(self) -> None:
        super().__init__("cli_demo")
        self.params = ParamBinder(self, DemoConfig(), validate)
        cfg = self.params.config
        self.triggers = 0
        self.last_voltage: list[float] = []
        self.last_stamp_ns = -1
        self.create_service(Trigger, "~/trigger", self.on_trigger)
        self.create_service(Babble, "~/babble", self.on_babble)
        self.create_service(Refine, "~/refine", self.on_refine)
        self.create_service(Trigger, "~/last_command", self.on_last_command)
        self.create_service(Trigger, "~/quit", self.on_quit)
        self.commands = 0
        self.activation_pub = self.create_publisher(Activation, "~/activation", qos.CONTROL)
        latched = self.create_publisher(String, "~/latched", qos.LATCHED)
        latched.publish(String(data="cycle ready"))
        self.create_subscription(MotorCommand, "~/command", self.on_command, qos.CONTROL)
        self.create_subscription(Header, "~/stamped", self.on_stamped, 10)
        self.ticks = 0
        self.create_timer(ACTIVATION_PERIOD_S, self.on_tick)
        if cfg.publish_clock:
            self.sim_ns = 0
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
            self.create_timer(CLOCK_PERIOD_S, self.on_clock, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_clock(self) -> None:
        self.sim_ns += round(CLOCK_PERIOD_S * self.params.config.clock_speed * 1e9)
        self.clock_pub.publish(ClockMsg(clock=ns_to_stamp(self.sim_ns)))

    def on_tick(self) -> None:
        self.ticks += 1
        msg = Activation(mode=Activation.BABBLE, trial=self.ticks)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.activation = [0.5 * self.params.config.gain] * 12
        self.activation_pub.publish(msg)

    def on_trigger(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.triggers += 1
        response.success = True
        response.message = f"triggered {self.triggers}"
        return response

    def on_babble(self, request: Babble.Request, response: Babble.Response) -> Babble.Response:
        response.success = True
        response.samples = round(request.duration * 100)
        response.message = f"babbled {request.duration} s with seed {request.seed}"
        response.train_loss = 0.25
        return response

    def on_refine(self, request: Refine.Request, response: Refine.Response) -> Refine.Response:
        for k in range(request.trials):
            result = TrialResult(trial=k + 1, kind="trot", rmse_mean=0.1 / (k + 1))
            result.rmse = [0.1 / (k + 1)] * 8
            response.results.append(result)
        response.rmse_mean = [r.rmse_mean for r in response.results]
        response.success = True
        response.message = f"{request.trials} trials"
        return response

    def on_command(self, msg: MotorCommand) -> None:
        self.commands += 1
        self.last_voltage = list(msg.voltage)

    def on_quit(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        raise KeyboardInterrupt  # leaves the spin like Ctrl-C: clean shutdown, no answer

    def on_stamped(self, msg: Header) -> None:
        self.last_stamp_ns = stamp_to_ns(msg.stamp)

    def on_last_command(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = True
        response.message = yaml.safe_dump(
            {"voltage": self.last_voltage, "commands": self.commands, "stamp_ns": self.last_stamp_ns,
             "now_ns": self.get_clock().now().nanoseconds}, default_flow_style=True, width=1000).strip()
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(DemoNode, args)


if __name__ == "__main__":
    sys.exit(main(sys.argv))
