"""Benchmark: real-time factor of the bare plant and of sim_driver in lockstep over ROS.

    python bench/bench_sim.py                 # models, pipeline, then driver + 1-hop commander
    python bench/bench_sim.py --hops 3        # driver -> activation relay -> command relay -> driver
    python bench/bench_sim.py --seconds 20 --control-rate 100
    python bench/bench_sim.py --skip-ros --skip-pipeline   # the two models only

1. The packaged model (quad.xml, 2 ms step) against the reference (quad_reference.xml, 1 ms
   step), alternated in one run: raw mj_step, and the QuadPlant write / step(control period)
   / read loop as the in-process experiments use it, in robot seconds per wall second, with
   their ratios; then MuJoCo's own per-stage timers (mjData.timer) and solver iterations.
2. The in-process pipeline (plant + tension PI + learner, g2p_learner.pipeline.InProcessRig)
   on each model: babbling and trials, robot seconds per wall second of the ticks (training
   left out) and of the whole.
3. The driver in lockstep against a minimal commander over real DDS (its own domain): the
   sim time advanced per wall second, read from the driver's /diagnostics. With --hops 3
   the tick goes through two relay nodes, like learner -> tension_controller -> driver.
Prints the real-time factors and their ratios. Keep the machine otherwise quiet.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROLES = ("activation_relay", "command_relay")


MODELS = ("reference", "packaged")


def make_plant(which: str, cfg=None):
    """The plant on the reference model (1 ms) or on the packaged one (its default step)."""
    from quad_sim_driver.model import REFERENCE_MODEL_PATH, REFERENCE_PHYSICS_DT_S
    from quad_sim_driver.plant import PlantConfig, QuadPlant, replace

    cfg = cfg or PlantConfig()
    if which == "reference":
        return QuadPlant(replace(cfg, physics_dt_s=REFERENCE_PHYSICS_DT_S), model_path=REFERENCE_MODEL_PATH)
    return QuadPlant(cfg)


def bench_plant(sim_s: float, control_rate: float, which: str = "packaged") -> tuple[float, float]:
    """(plant loop, raw mj_step) robot seconds per wall second on one model."""
    import mujoco

    from quad_sim_driver.plant import PlantConfig

    period = 1.0 / control_rate
    plant = make_plant(which, PlantConfig(sample_period_s=period))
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


RECORDED = Path(__file__).resolve().parents[1] / "tests" / "data" / "sim_commands.npz"


def cpu_rates(sim_s: float, control_rate: float, recorded: bool = False) -> dict[str, tuple[float, float]]:
    """(plant loop, raw mj_step under the same commands) robot s per CPU s of this process, per model.

    CPU time leaves out what other processes take of the cores: the ratio holds on a busy machine.
    With ``recorded``, the commands are the recorded babbling voltages of tests/data (a new
    value every tick, as the tension PI sends them) instead of a new uniform draw every tick.
    """
    import mujoco

    from quad_sim_driver.plant import PlantConfig

    period = 1.0 / control_rate
    if recorded:
        commands = np.load(RECORDED)["babble_mv"] / 1000.0
    else:
        commands = np.random.default_rng(0).uniform(0.0, 6.0, (200, 12))
    ticks = min(round(sim_s / period), len(commands))
    sim_s = ticks * period
    out = {}
    for which in MODELS:
        plant = make_plant(which, PlantConfig(sample_period_s=period))
        t0 = time.process_time()
        for k in range(ticks):
            plant.write(commands[k % len(commands)])
            plant.step(period)
            plant.read()
        loop = sim_s / (time.process_time() - t0)
        m, d = plant.model, plant.data
        steps = round(period / m.opt.timestep)
        t0 = time.process_time()
        for k in range(ticks):
            d.ctrl[:] = commands[k % len(commands)]
            mujoco.mj_step(m, d, steps)
        out[which] = (loop, sim_s / (time.process_time() - t0))
    return out


def compare_models(sim_s: float, control_rate: float, repeats: int) -> dict[str, tuple[float, float]]:
    """Median (plant loop, raw) rates of each model, the two alternated ``repeats`` times."""
    runs: dict[str, list[tuple[float, float]]] = {w: [] for w in MODELS}
    for _ in range(repeats):
        for which in MODELS:
            runs[which].append(bench_plant(sim_s, control_rate, which))
    out = {}
    for which in MODELS:
        arr = np.array(runs[which])
        out[which] = (float(np.median(arr[:, 0])), float(np.median(arr[:, 1])))
    return out


def stage_profile(which: str, sim_s: float = 5.0) -> tuple[dict[str, float], float, float]:
    """MuJoCo's per-stage timers (us per step), mean solver iterations and constraint rows per step."""
    import mujoco

    plant = make_plant(which)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(0)
    steps_per_tick = round(0.01 / m.opt.timestep)
    mujoco.mj_step(m, d, 100)
    for i in range(len(d.timer)):
        d.timer[i].duration, d.timer[i].number = 0.0, 0
    iters, rows = [], []
    for _ in range(round(sim_s / 0.01)):
        d.ctrl[:] = rng.uniform(0.0, 6.0, m.nu)
        for _ in range(steps_per_tick):
            mujoco.mj_step(m, d)
            iters.append(int(d.solver_niter[0]))
            rows.append(d.nefc)
    stages = {}
    for i in range(len(d.timer)):
        t = d.timer[i]
        if t.number:
            stages[mujoco.mjtTimer(i).name.removeprefix("mjTIMER_").lower()] = 1e6 * t.duration / t.number
    return stages, float(np.mean(iters)), float(np.mean(rows))


def bench_pipeline(which: str, babble_s: float, trials: int, trial_s: float) -> tuple[float, float, float]:
    """Robot seconds of babbling + trials in-process per wall second of the ticks (training left
    out), per wall second of the whole, and per CPU second of this process (the whole)."""
    from g2p_learner.pipeline import InProcessRig
    from g2p_learner.session import LearnerConfig
    from quad_sim_driver.plant import PlantConfig

    rig = InProcessRig(LearnerConfig(seed=1), PlantConfig(seed=1), log=lambda line: None)
    rig.plant = make_plant(which, rig.plant.config)
    rig.plant.reset()
    t_robot0 = rig.plant.time_s
    t0, cpu0 = time.perf_counter(), time.process_time()
    b = rig.babble(babble_s, 1)
    results = rig.refine(trials, trial_s)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    robot = rig.plant.time_s - t_robot0
    train = b.train_seconds + sum(o.train_seconds for o in results)
    return robot / (wall - train), robot / wall, robot / cpu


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


def bench_ros(seconds: float, hops: int, control_rate: float, physics_rate: float | None = None) -> tuple[float, dict]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    env = {**os.environ, "ROS_DOMAIN_ID": str(90 + os.getpid() % 10), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update(env)
    py = sys.executable
    cmds = [[py, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "-p", f"control_rate:={control_rate}",
             "-p", "diagnostics_period:=0.5", "-p", "lockstep_timeout:=2.0"]
            + (["-p", f"physics_rate:={physics_rate}"] if physics_rate else [])]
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
    parser.add_argument("--physics-rate", type=float, default=None,
                        help="the driver's physics_rate (Hz); its default if not given")
    parser.add_argument("--repeats", type=int, default=3, help="alternations of the two models (median)")
    parser.add_argument("--pipeline-babble", type=float, default=30.0, help="robot s of babbling in-process")
    parser.add_argument("--pipeline-trials", type=int, default=2, help="trials of 10 s in-process")
    parser.add_argument("--skip-pipeline", action="store_true", help="leave the in-process pipeline out")
    parser.add_argument("--skip-ros", action="store_true", help="leave the ROS lockstep out")
    parser.add_argument("--role", choices=ROLES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        return run_relay(args.role)
    rates = compare_models(args.sim_seconds, args.control_rate, args.repeats)
    for which in MODELS:
        plant = make_plant(which)
        dt_ms = 1e3 * plant.model.opt.timestep
        loop, raw = rates[which]
        print(f"{which:9s} model ({dt_ms:g} ms step): raw mj_step {raw:6.1f} x real time "
              f"({1e6 * dt_ms / 1e3 / raw:.1f} us a step), QuadPlant loop {loop:6.1f} x "
              f"({1e6 / (loop * args.control_rate):.0f} us a {1e3 / args.control_rate:g} ms tick)")
    (ref_loop, ref_raw), (new_loop, new_raw) = rates["reference"], rates["packaged"]
    print(f"packaged / reference: raw mj_step {new_raw / ref_raw:.2f} x, QuadPlant loop {new_loop / ref_loop:.2f} x "
          f"(median of {args.repeats} alternated runs of {args.sim_seconds:g} robot s each)")
    for recorded in (False, True) if RECORDED.is_file() else (False,):
        cpu = cpu_rates(args.sim_seconds, args.control_rate, recorded)
        print(f"per CPU second, {'recorded babbling' if recorded else 'uniform random'} commands: " + ", ".join(
            f"{w} raw {cpu[w][1]:.1f} x, loop {cpu[w][0]:.1f} x" for w in MODELS)
            + f"; packaged / reference: raw {cpu['packaged'][1] / cpu['reference'][1]:.2f} x, "
              f"loop {cpu['packaged'][0] / cpu['reference'][0]:.2f} x")
    for which in MODELS:
        stages, iters, rows = stage_profile(which)
        top = ", ".join(f"{k} {v:.2f}" for k, v in stages.items() if k != "step")
        print(f"{which:9s} mjData.timer us per step: step {stages.get('step', float('nan')):.2f} ({top}); "
              f"solver {iters:.2f} iterations, {rows:.0f} constraint rows per step")
    plant_rtf = new_loop
    if not args.skip_pipeline:
        pipe = {w: bench_pipeline(w, args.pipeline_babble, args.pipeline_trials, 10.0) for w in MODELS}
        for which in MODELS:
            ticks, whole, cpu = pipe[which]
            print(f"{which:9s} in-process pipeline ({args.pipeline_babble:g} s babbling, {args.pipeline_trials} "
                  f"trials of 10 s): ticks {ticks:6.1f} x real time, with training {whole:6.1f} x; "
                  f"{cpu:6.1f} robot s per CPU s")
        new, ref = pipe["packaged"], pipe["reference"]
        print(f"in-process pipeline packaged / reference: ticks {new[0] / ref[0]:.2f} x, "
              f"with training {new[1] / ref[1]:.2f} x, per CPU second {new[2] / ref[2]:.2f} x")
    if args.skip_ros:
        return 0
    ros_rtf, counters = bench_ros(args.seconds, args.hops, args.control_rate, args.physics_rate)
    per_tick_ms = 1e3 / (ros_rtf * args.control_rate)
    print(f"sim_driver lockstep, {args.hops} hop(s) per tick over ROS: {ros_rtf:6.1f} x real time "
          f"({per_tick_ms:.2f} ms wall per tick)")
    print(f"ratio ROS lockstep / bare physics (packaged model's QuadPlant loop): {ros_rtf / plant_rtf:.3f}")
    print(f"per tick: driver work {counters['tick_work_ms']} ms (physics, messages), "
          f"wait for the command {counters['command_wait_ms']} ms (the rest of the chain)")
    print("driver counters: " + ", ".join(f"{k}={counters[k]}" for k in
                                          ("ticks", "lockstep_timeouts", "stale_commands", "rejected_commands")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
