"""The whole learning loop in one process, without ROS: plant + tension PI + learner session.

Each control tick does what the lockstep node graph does: the plant's state at t_k goes to
the learner, which answers with activations stamped t_k; the tension PI turns them into
voltages with the tendon tensions of t_k; the plant applies them from t_k to t_k+1 (after its
command delay). Training happens between phases with the robot idle (zero activation), as in
the graph. It runs the physics about a hundred times faster than real time, which makes it
the place to tune the learner; what is tuned here is then confirmed over the real graph.

    python -m g2p_learner.pipeline --babble 300 --trials 15 --trial-duration 20 [--preset paper]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from g2p_learner.param_names import field_name
from g2p_learner.presets import PRESET_NAMES
from g2p_learner.session import BabbleOutcome, LearnerConfig, LearnerSession, TrialOutcome


def step_open_loop(plant, tension, state, activation: np.ndarray, dt_s: float) -> None:
    """One tick after ``state`` was read: the tension PI turns ``activation`` into voltages with
    the state's tensions, and the plant applies them for ``dt_s``."""
    tension.set_tension(state.tension)
    tension.set_activation(activation, state.time_s)
    plant.write(tension.command(state.time_s))
    plant.step(dt_s)


class InProcessRig:
    """A simulated robot, its tension controllers and a learner, stepped together.

    Args:
        learner: the learner's settings.
        plant_config: the plant's settings (``quad_sim_driver.plant.PlantConfig``); default plant if None.
        task: the task to refine (an object with ``sample(t_s) -> (q, q', q'')`` and ``kind``);
            the default trot if None.
        rest_s: robot time the legs idle before the oracle's trial. Babbling runs and trials
            start at the first tick after they are armed, as over the graph when the learner
            resumes the driver it paused to train.
        log: progress lines go here.
    """

    def __init__(self, learner: LearnerConfig, plant_config=None, task=None, rest_s: float = 1.0,
                 log: Callable[[str], None] = print) -> None:
        from quad_hw_bridge.tension_pi import TensionController, TensionPIConfig
        from quad_sim_driver.plant import PlantConfig, QuadPlant
        from trajectory_gen.tasks import make_task

        self.dt_s = 1.0 / learner.control_rate
        cfg = plant_config or PlantConfig()
        cfg = dataclasses.replace(cfg, sample_period_s=self.dt_s)
        self.plant = QuadPlant(cfg)
        self.plant.reset()
        self.tension = TensionController(TensionPIConfig(), watchdog_timeout_s=0.1, nominal_dt_s=self.dt_s)
        self.session = LearnerSession(learner, log=log)
        self.session.background_checks = False  # tick for tick the same run every time
        self.task = task or make_task("trot")
        self.kind = getattr(self.task, "kind", "trot")
        self.rest_s = rest_s
        self.log = log
        self.ticks = 0

    def tick(self) -> tuple[np.ndarray, int]:
        """One control tick of the whole loop; returns (activation, mode)."""
        state = self.plant.read()
        act, mode, _, _ = self.session.tick(state.time_s, state.position)
        step_open_loop(self.plant, self.tension, state, act, self.dt_s)
        self.ticks += 1
        return act, mode

    def idle(self, duration_s: float) -> None:
        for _ in range(round(duration_s / self.dt_s)):
            self.tick()

    def _run_phase(self, phase) -> None:
        while not phase.done.is_set():
            self.tick()

    def babble(self, duration_s: float, seed: int = 0) -> BabbleOutcome:
        phase = self.session.begin_babble(duration_s, seed)
        self._run_phase(phase)
        return self.session.finish_babble(phase)

    def oracle_trial(self, duration_s: float) -> np.ndarray:
        """One trial driven open loop by the inverse-dynamics oracle; returns the per-joint RMSE (rad).

        The learner is not involved: for scale only (see :mod:`g2p_learner.oracle`).
        """
        from g2p_learner.oracle import InverseDynamicsOracle
        from g2p_learner.refinement import rmse_last_half

        pi = self.tension.pi.config
        oracle = InverseDynamicsOracle(self.plant, self.task.sample, pi.pretension_n, pi.max_tension_n)
        self.idle(self.rest_s)
        t0 = self.plant.time_s
        ts, qs, qd = [], [], []
        for _ in range(round(duration_s / self.dt_s)):
            state = self.plant.read()
            t = state.time_s - t0
            step_open_loop(self.plant, self.tension, state, oracle.activation(t), self.dt_s)
            ts.append(t)
            qs.append(state.position)
            qd.append(self.task.sample(t)[0])
        return rmse_last_half(np.array(ts), np.array(qd), np.array(qs), duration_s)

    def refine(self, trials: int, duration_s: float | None = None) -> list[TrialOutcome]:
        duration_s = duration_s or self.session.config.trial_duration
        out = []
        for k in range(trials):
            phase = self.session.begin_trial(duration_s, self.task.sample, self.kind,
                                             getattr(self.task, "period_s", None))
            self._run_phase(phase)
            o = self.session.finish_trial(phase)
            self.log(f"trial {k + 1}/{trials} (#{o.trial}): rmse {np.degrees(o.rmse_mean):.3f} deg "
                     f"(max joint {np.degrees(max(o.rmse)):.3f}), data {o.dataset_size}, "
                     f"loss {o.train_loss:.5f}, training {o.train_seconds:.2f} s, "
                     f"recoveries {o.recoveries} ({o.recovery_s:.1f} s), held {o.held}, lifted {o.lifted}")
            out.append(o)
        self.session.release_hold()
        return out


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--babble", type=float, default=300.0, help="babbling duration (s of robot time)")
    p.add_argument("--trials", type=int, default=15)
    p.add_argument("--trial-duration", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="default", choices=PRESET_NAMES,
                   help="paper: the seed paper's G2P as written; default: what measures best (--set overrides it)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="learner setting, e.g. --set feedback=false --set hidden=64")
    p.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE",
                   help="plant setting, e.g. --plant mass_scale=1.5 --plant command_delay_s=0.02")
    p.add_argument("--task", default="trot", help="trot or orbit")
    p.add_argument("--task-set", action="append", default=[], metavar="NAME=VALUE",
                   help="task parameter, e.g. --task-set amplitude=0.5,0.6 --task-set features=...")
    p.add_argument("--idle-before", type=float, default=0.0, metavar="S",
                   help="robot time the legs idle (activations 0) before the babbling; each value gives "
                        "another draw of the sensor noise, like the idle ticks before a call over the graph")
    p.add_argument("--oracle", action="store_true", help="also run one inverse-dynamics oracle trial (for scale)")
    p.add_argument("--json", default="", help="write the results to this file")
    return p.parse_args(argv)


def _coerce(template, text: str):
    if isinstance(template, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"expected true or false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(template, tuple):
        parts = [float(v) for v in text.split(",")]
        return tuple(parts * len(template) if len(parts) == 1 else parts)
    return type(template)(text)


def setting_changes(obj, pairs: Sequence[str]) -> dict:
    """``NAME=VALUE`` strings as {field: value}, each value of the type of ``obj``'s field (SystemExit if unknown).

    NAME is a field of ``obj`` or, for the learner, its parameter name (``maps.hidden``).
    """
    changes = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        name = field_name(name)
        if not (hasattr(obj, name) and name in {f.name for f in dataclasses.fields(obj)}):
            raise SystemExit(f"unknown setting {name!r}")
        changes[name] = _coerce(getattr(obj, name), value)
    return changes


def _apply(obj, pairs: list[str]):
    return dataclasses.replace(obj, **setting_changes(obj, pairs))


def task_settings(pairs: Sequence[str]) -> dict:
    """``NAME=V`` or ``NAME=V1,V2,...`` strings as make_task keyword arguments (a float or a list)."""
    kwargs = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        vals = [float(v) for v in value.split(",")]
        kwargs[name] = vals if len(vals) > 1 else vals[0]
    return kwargs


def main(argv: Sequence[str] | None = None) -> int:
    """Run a babble + refine curriculum in-process and print one line per trial."""
    from quad_sim_driver.plant import PlantConfig
    from trajectory_gen.tasks import make_task

    args = _parse(argv)
    if not 0.0 <= args.idle_before <= 3600.0:
        raise SystemExit(f"--idle-before must be in 0..3600 s, got {args.idle_before}")
    learner = _apply(LearnerConfig.for_preset(args.preset, seed=args.seed), args.set)
    plant = _apply(PlantConfig(seed=args.seed), args.plant)
    task = make_task(args.task, **task_settings(args.task_set))
    t0 = time.perf_counter()
    rig = InProcessRig(learner, plant, task)
    rig.idle(args.idle_before)
    b = rig.babble(args.babble, args.seed)
    results = rig.refine(args.trials, args.trial_duration)
    wall = time.perf_counter() - t0
    oracle = float(np.degrees(np.mean(rig.oracle_trial(args.trial_duration)))) if args.oracle else float("nan")
    rm = [np.degrees(o.rmse_mean) for o in results]
    last5 = float(np.median(rm[-5:])) if len(rm) >= 5 else float("nan")
    print(f"summary: preset {learner.preset}, first {rm[0]:.3f} deg, last {rm[-1]:.3f} deg, "
          f"median of last 5 {last5:.3f} deg, "
          f"babble loss {b.train_loss:.5f}, wall {wall:.1f} s, sim {rig.plant.time_s:.0f} s, "
          f"retrain {np.mean([o.train_seconds for o in results]):.2f} s mean"
          + (f", oracle {oracle:.3f} deg" if args.oracle else ""))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"learner": dataclasses.asdict(learner), "plant": dataclasses.asdict(plant),
                       "rmse_deg": rm, "joint_rmse_deg": [np.degrees(o.rmse).tolist() for o in results],
                       "babble_loss": b.train_loss,
                       "train_s": [o.train_seconds for o in results], "wall_s": wall, "oracle_deg": oracle},
                      f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
