"""Benchmark: real-time factor of the bare plant and of sim_driver in lockstep over ROS.

    python bench/bench_sim.py                 # plant alone, then driver + 1-hop commander
    python bench/bench_sim.py --hops 3        # driver -> activation relay -> command relay -> driver
    python bench/bench_sim.py --seconds 20 --control-rate 100

1. Bare physics: QuadPlant write / step(control period) / read in a Python loop, default
   plant, as the in-process experiments use it (and raw mj_step for reference).
2. The driver in lockstep against a minimal commander over real DDS (its own domain): the
   sim time advanced per wall second, read from the driver's /diagnostics. With --hops 3
   the tick goes through two relay nodes, like learner -> tension_controller -> driver.
Prints both real-time factors and their ratio. Keep the machine otherwise quiet.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

import numpy as np

ROLES = ("activation_relay", "command_relay")


def bench_plant(sim_s: float, control_rate: float) -> tuple[float, float]:
    import mujoco

    from quad_sim_driver.plant import PlantConfig, QuadPlant

    period = 1.0 / control_rate
    plant = QuadPlant(PlantConfig(sample_period_s=period))
    rng = np.random.default_rng(0)
    commands = rng.uniform(0.0, 6.0, (200, 12))
    ticks = round(sim_s / period)
    t0 = time.perf_counter()
    for k in range(ticks):
        plant.write(commands[k % 200])
        plant.step(period)
        plant.read()
    plant_rtf = sim_s / (time.perf_counter() - t0)
    steps = round(sim_s / plant.model.opt.timestep)
    t0 = time.perf_counter()
    mujoco.mj_step(plant.model, plant.data, steps)
    raw_rtf = sim_s / (time.perf_counter() - t0)
    return plant_rtf, raw_rtf


def run_relay(role: str) -> int:
    """A relay node: joint_states -> activation, or activation -> motor_command (stamps kept)."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from g2p_common import qos
    from g2p_common.executor import SlicedEventsExecutor
    from g2p_common.node_main import run_node
    from g2p_msgs.msg import Activation, MotorCommand

    class Relay(Node):
        def __init__(self) -> None:
            super().__init__(role)
            if role == "activation_relay":
                self._pub = self.create_publisher(Activation, "/quad/activation", qos.CONTROL)
                self.create_subscription(JointState, "/quad/joint_states", self._to_activation, qos.CONTROL)
            else:
                self._pub = self.create_publisher(MotorCommand, "/quad/motor_command", qos.CONTROL)
                self.create_subscription(Activation, "/quad/activation", self._to_command, qos.CONTROL)
            self._act = [0.2] * 12
            self._volts = [2.0] * 12

        def _to_activation(self, msg: JointState) -> None:
            out = Activation(activation=self._act, mode=Activation.IDLE)
            out.header.stamp = msg.header.stamp
            self._pub.publish(out)

        def _to_command(self, msg: Activation) -> None:
            out = MotorCommand(voltage=self._volts)
            out.header.stamp = msg.header.stamp
            self._pub.publish(out)

    return run_node(Relay, ["--ros-args"], executor_factory=SlicedEventsExecutor)


def bench_ros(seconds: float, hops: int, control_rate: float) -> tuple[float, dict]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    env = {**os.environ, "ROS_DOMAIN_ID": str(90 + os.getpid() % 10), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update(env)
    py = sys.executable
    cmds = [[py, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "-p", f"control_rate:={control_rate}",
             "-p", "diagnostics_period:=0.5", "-p", "lockstep_timeout:=2.0"]]
    if hops == 1:
        cmds.append([py, "-m", "quad_sim_driver.commander_node"])
    else:
        cmds += [[py, __file__, "--role", r] for r in ROLES]
    procs = [subprocess.Popen(c, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True) for c in cmds]
    samples: list[tuple[float, float, dict]] = []
    rclpy.init()
    node = Node("bench_probe")

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == "sim_driver":
                values = {kv.key: kv.value for kv in s.values}
                samples.append((time.monotonic(), float(values["sim_time_s"]), values))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and (len(samples) < 2 or samples[-1][1] < 1.0):
            rclpy.spin_once(node, timeout_sec=0.1)
        if len(samples) < 2:
            raise RuntimeError("the driver did not start ticking within 60 s")
        start = samples[-1]
        end_wall = time.monotonic() + seconds
        while time.monotonic() < end_wall:
            rclpy.spin_once(node, timeout_sec=0.1)
        end = samples[-1]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
    return (end[1] - start[1]) / (end[0] - start[0]), end[2]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall seconds of the ROS measurement")
    parser.add_argument("--sim-seconds", type=float, default=20.0, help="sim seconds of the plant measurement")
    parser.add_argument("--hops", type=int, choices=(1, 3), default=1)
    parser.add_argument("--control-rate", type=float, default=100.0)
    parser.add_argument("--role", choices=ROLES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        return run_relay(args.role)
    plant_rtf, raw_rtf = bench_plant(args.sim_seconds, args.control_rate)
    print(f"bare physics: QuadPlant loop {plant_rtf:6.1f} x real time (raw mj_step {raw_rtf:.1f} x), "
          f"control {args.control_rate:g} Hz, physics 1 kHz")
    ros_rtf, counters = bench_ros(args.seconds, args.hops, args.control_rate)
    per_tick_ms = 1e3 / (ros_rtf * args.control_rate)
    print(f"sim_driver lockstep, {args.hops} hop(s) per tick over ROS: {ros_rtf:6.1f} x real time "
          f"({per_tick_ms:.2f} ms wall per tick)")
    print(f"ratio ROS lockstep / bare physics: {ros_rtf / plant_rtf:.3f}")
    print(f"per tick: driver work {counters['tick_work_ms']} ms (physics, messages), "
          f"wait for the command {counters['command_wait_ms']} ms (the rest of the chain)")
    print("driver counters: " + ", ".join(f"{k}={counters[k]}" for k in
                                          ("ticks", "lockstep_timeouts", "stale_commands", "rejected_commands")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
