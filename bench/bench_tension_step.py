"""Step response of the tendon tension loop: rise time, overshoot, steady-state error, settling.

All twelve activations step together from ``--low`` to ``--high`` and back (the legs move
under the co-contraction, as they would in use); the tensions are read once per control tick.

Two ways to run it (from the repository root, after ``source scripts/env.sh``):

    python bench/bench_tension_step.py                # real nodes: sim_driver (lockstep) +
                                                      # tension_controller over DDS
    python bench/bench_tension_step.py --inprocess    # QuadPlant + TensionController in one process
    python bench/bench_tension_step.py --inprocess --sweep   # plant changes: delay x motor strength

Prints one line per step (worst tendon and median over the twelve). Sim time only: figures
do not depend on the machine's load.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from g2p_common.names import N_TENDONS
from quad_hw_bridge.tension_pi import StepMetrics, TensionController, TensionPIConfig, step_metrics

REPO = Path(__file__).resolve().parents[1]
DT_S = 0.01


def schedule(k: int, ticks_per_phase: int, low: float, high: float) -> float:
    """Activation at tick k: low, high, low, each for ticks_per_phase ticks."""
    return high if ticks_per_phase <= k < 2 * ticks_per_phase else low


def run_inprocess(low: float, high: float, phase_s: float, command_delay_s: float = 0.003,
                  strength: float = 1.0, seed: int = 0, pi: TensionPIConfig | None = None):
    """Plant and controller in lockstep in this process; returns (times, tensions (m, 12))."""
    from quad_sim_driver.plant import PlantConfig, QuadPlant

    plant = QuadPlant(PlantConfig(seed=seed, command_delay_s=command_delay_s,
                                  motor_strength=(strength,) * N_TENDONS))
    ctrl = TensionController(pi or TensionPIConfig(), 0.1, DT_S)
    n = round(phase_s / DT_S)
    times, tensions = [], []
    for k in range(3 * n):
        t = plant.time_s
        state = plant.read()
        ctrl.set_tension(state.tension)
        ctrl.set_activation(np.full(N_TENDONS, schedule(k, n, low, high)), t)
        plant.write(ctrl.command(t))
        plant.step(DT_S)
        times.append(t)
        tensions.append(state.tension)
    return np.array(times), np.array(tensions)


def run_ros(low: float, high: float, phase_s: float, extra_driver: list[str], extra_ctrl: list[str]):
    """The real sim_driver and tension_controller nodes; this process plays the learner."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from g2p_common.qos import CONTROL
    from g2p_common.timeutil import stamp_to_s
    from g2p_msgs.msg import Activation, TendonState

    env = {**os.environ, "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", str(60 + os.getpid() % 30)),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update(env)
    py = sys.executable
    procs = [
        subprocess.Popen([py, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", *extra_driver],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True),
        # The file first: with rclpy, a -p before --params-file makes the file win over every -p.
        subprocess.Popen([py, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args",
                          "--params-file", str(REPO / "config/tension_controller.yaml"), "-p", "use_sim_time:=true",
                          *extra_ctrl],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True),
    ]
    n = round(phase_s / DT_S)
    rclpy.init()
    node = Node("bench_tension_step")
    tension: dict[float, np.ndarray] = {}
    done = threading.Event()
    start: list[float] = []
    pub = node.create_publisher(Activation, "/quad/activation", CONTROL)

    def on_tendon(msg: TendonState) -> None:
        tension[stamp_to_s(msg.header.stamp)] = np.array(msg.tension)

    def on_joints(msg: JointState) -> None:
        t = stamp_to_s(msg.header.stamp)
        if not start:
            start.append(t)
        k = round((t - start[0]) / DT_S)
        if k >= 3 * n:
            done.set()
            return
        out = Activation()
        out.header.stamp = msg.header.stamp
        out.activation = [schedule(k, n, low, high)] * N_TENDONS
        pub.publish(out)

    node.create_subscription(TendonState, "/quad/tendon_state", on_tendon, CONTROL)
    node.create_subscription(JointState, "/quad/joint_states", on_joints, CONTROL)
    wall0 = time.monotonic()
    try:
        while not done.is_set() and time.monotonic() - wall0 < 300:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            p.send_signal(2)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
    if not done.is_set():
        raise SystemExit("the lockstep loop did not finish within 300 s; are the nodes starting?")
    times = np.array(sorted(t for t in tension if t - start[0] < 3 * n * DT_S - 1e-9))
    return times - start[0] + 0.0, np.array([tension[t] for t in times]), time.monotonic() - wall0


def analyse(times: np.ndarray, tensions: np.ndarray, phase_s: float, low: float, high: float,
            pi: TensionPIConfig) -> list[tuple[str, list[StepMetrics]]]:
    t0 = times[0]
    times = times - t0
    out = []
    for name, t_step, a_from, a_to in (("up", phase_s, low, high), ("down", 2 * phase_s, high, low)):
        window = (times >= t_step - 0.05) & (times < t_step + phase_s - 1e-9)
        before = (times >= t_step - 0.05) & (times < t_step)
        target = float(pi.setpoint_n(np.array([a_to]))[0])
        per = [step_metrics(times[window], tensions[window, i], t_step, float(tensions[before, i].mean()), target)
               for i in range(tensions.shape[1])]
        out.append((f"{name} {pi.setpoint_n(np.array([a_from]))[0]:.2f}->{target:.2f} N", per))
    return out


def _nan_stat(values: np.ndarray, fn) -> float:
    finite = values[np.isfinite(values)]
    return float(fn(finite)) if finite.size else float("nan")


def report(label: str, results) -> None:
    for name, per in results:
        rise = np.array([m.rise_time_s for m in per])
        over = np.array([m.overshoot_pct for m in per])
        sse = np.array([m.steady_state_error_n for m in per])
        settle = np.array([m.settling_time_s for m in per])
        print(f"{label:<26} {name:<22} rise {_nan_stat(rise, np.max) * 1e3:5.1f} ms "
              f"(median {_nan_stat(rise, np.median) * 1e3:5.1f})  "
              f"overshoot {over.max():5.1f} % ({np.median(over):5.1f})  "
              f"ss error {sse.max():.3f} N ({np.median(sse):.3f})  "
              f"settling {_nan_stat(settle, np.max) * 1e3:5.0f} ms ({_nan_stat(settle, np.median) * 1e3:5.0f})"
              + (f"  [{int(np.isnan(settle).sum())} of {settle.size} never settled]" if np.isnan(settle).any() else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--inprocess", action="store_true", help="plant and controller in this process, no ROS")
    ap.add_argument("--sweep", action="store_true", help="with --inprocess: command delay x motor strength")
    ap.add_argument("--low", type=float, default=0.1, help="activation before and after the step")
    ap.add_argument("--high", type=float, default=0.5, help="activation during the step")
    ap.add_argument("--phase", type=float, default=1.0, help="seconds of sim time per phase")
    ap.add_argument("--kp", type=float, default=None, help="override kp_v_per_n")
    ap.add_argument("--ki", type=float, default=None, help="override ki_v_per_n_s")
    ap.add_argument("--delay-steps", type=int, default=None, help="override response_delay_steps")
    args = ap.parse_args()
    pi = TensionPIConfig()
    overrides = {k: v for k, v in (("kp_v_per_n", args.kp), ("ki_v_per_n_s", args.ki),
                                   ("response_delay_steps", args.delay_steps)) if v is not None}
    if overrides:
        pi = dataclasses.replace(pi, **overrides)
    print(f"PI: kp {pi.kp_v_per_n} V/N, ki {pi.ki_v_per_n_s} V/(N s), feed-forward {pi.feedforward_v_per_n:.4f} V/N, "
          f"reference lag {pi.reference_lag_s} s, delay {pi.response_delay_steps} step(s); control {1 / DT_S:g} Hz")
    if args.inprocess:
        cases = [(0.003, 1.0)]
        if args.sweep:
            cases = [(d, s) for d in (0.003, 0.01, 0.02, 0.05) for s in (1.0, 0.6, 1.4)]
        for delay, strength in cases:
            times, tensions = run_inprocess(args.low, args.high, args.phase, delay, strength, pi=pi)
            report(f"in-process d={delay * 1e3:g}ms s={strength:g}", analyse(times, tensions, args.phase,
                                                                              args.low, args.high, pi))
        if args.sweep and args.delay_steps is None:
            print("with response_delay_steps = 1 + round(command_delay / control period):")
            for delay in (0.01, 0.02, 0.05):
                matched = dataclasses.replace(pi, response_delay_steps=1 + round(delay / DT_S))
                times, tensions = run_inprocess(args.low, args.high, args.phase, delay, 1.0, pi=matched)
                report(f"in-process d={delay * 1e3:g}ms steps={matched.response_delay_steps}",
                       analyse(times, tensions, args.phase, args.low, args.high, matched))
    else:
        extra_ctrl = [f"-p {k}:={v}" for k, v in overrides.items()]
        extra_ctrl = [a for item in extra_ctrl for a in item.split(" ")]
        times, tensions, wall_s = run_ros(args.low, args.high, args.phase, [], extra_ctrl)
        report("ROS lockstep (nodes)", analyse(times, tensions, args.phase, args.low, args.high, pi))
        print(f"{len(times)} ticks in {wall_s:.1f} s of wall time (start-up included)")


if __name__ == "__main__":
    main()
