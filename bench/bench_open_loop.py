"""How far can any open-loop command hold the trot on this plant? A replay experiment.

With feedback off, G2P sends what its maps answer for the task's desired kinematics: a command
fixed in advance, the same every cycle. This bench asks what the best such command could do.
It learns in-process with the defaults (babbling, then feedback-on trials), then runs one more
feedback-on trial and records, tick by tick, the activations that produced it, with a copy of
the whole rig (MuJoCo state, command queue, sensor-noise stream, tension controllers) taken at
the trial's first tick. Those activations are then sent open loop, no feedback, from copies of
that rig:

- exactly as it was: the replay must give the recorded trial's RMSE (the simulation is
  deterministic), which checks that the replay is faithful;
- with another draw of the sensor noise (the tension controller's readings differ by
  their noise, nothing else);
- with every joint's starting angle moved by a small amount;
- with the same joint torques at the least co-contraction the tendons allow (see
  ``least_cocontraction``), exactly and with the starting angles moved by 0.0001 rad.

Any gap between the first row and the others is the plant's open-loop sensitivity. The maps
alone give a command of the same kind (fixed in advance); if the command that did track the
task cannot hold it from almost the same state, better maps cannot be expected to. It also
prints the legs' static stiffness along the cycle, gravity's and the tendons'.

    python bench/bench_open_loop.py --seed 1
    python bench/bench_open_loop.py --seed 2 --plant friction_scale=0
    python bench/bench_open_loop.py --seed 2 --task orbit --task-set features=1.1,0.9,1.2,1.0,0.8,1.1,1.0,0.9,1.2,1.0
"""
from __future__ import annotations

import argparse
import copy
import sys
import time

import numpy as np

MARKS_S = (2.0, 4.0, 6.0, 10.0, 20.0)


def _parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--babble", type=float, default=300.0, help="babbling duration (s of robot time)")
    p.add_argument("--trials", type=int, default=15, help="feedback-on trials before the recorded one")
    p.add_argument("--trial-duration", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="learner setting")
    p.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE", help="plant setting")
    p.add_argument("--task", default="trot", help="trot or orbit")
    p.add_argument("--task-set", action="append", default=[], metavar="NAME=VALUE",
                   help="task parameter, e.g. --task-set features=1.1,0.9,1.2,1.0,0.8,1.1,1.0,0.9,1.2,1.0")
    p.add_argument("--shifts", default="0.0001,0.001,0.01", help="starting-angle shifts to try (rad, comma-separated)")
    return p.parse_args(argv)


def record_trial(rig, duration_s: float):
    """Run one feedback-on trial; returns (rig copy at its first tick, times, activations, angles, RMSE)."""
    task = rig.task
    phase = rig.session.begin_trial(duration_s, task.sample, rig.kind, getattr(task, "period_s", None))
    snapshot = (copy.deepcopy(rig.plant), copy.deepcopy(rig.tension))
    times, acts, angles = [], [], []
    t0 = None
    while not phase.done.is_set():
        state = rig.plant.read()
        act, _ = rig.tick()
        t0 = state.time_s if t0 is None else t0
        times.append(state.time_s - t0)
        acts.append(act)
        angles.append(state.position)
    outcome = rig.session.finish_trial(phase, retrain=False)
    n = round(duration_s / rig.dt_s)
    return snapshot, np.array(times[:n]), np.array(acts[:n]), np.array(angles[:n]), outcome


def replay(snapshot, acts: np.ndarray, sample, dt_s: float, *, noise_seed: int | None = None,
           shift_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Send ``acts`` open loop from a copy of ``snapshot``; returns (times, |error| per joint, rad)."""
    import mujoco

    from g2p_common.names import JOINT_NAMES
    from g2p_learner.pipeline import step_open_loop

    plant, tension = copy.deepcopy(snapshot[0]), copy.deepcopy(snapshot[1])
    if noise_seed is not None:
        plant.reseed_noise(noise_seed)
    if shift_rad:
        adr = [plant.model.joint(name).qposadr[0] for name in JOINT_NAMES]
        plant.data.qpos[adr] += shift_rad
        mujoco.mj_forward(plant.model, plant.data)
    times, errors = [], []
    t0 = plant.time_s
    for act in acts:
        state = plant.read()
        t = state.time_s - t0
        step_open_loop(plant, tension, state, act, dt_s)
        times.append(t)
        errors.append(np.abs(state.position - sample(t)[0]))
    return np.array(times), np.array(errors)


def least_cocontraction(plant, angles: np.ndarray, acts: np.ndarray, pretension_n: float,
                        max_tension_n: float) -> np.ndarray:
    """The same joint torques with the least tension: each leg's tensions moved along its null space.

    At every tick, each leg's three tensions (from ``acts``) are shifted along the null vector of
    its moment arms at that tick's measured pose (``angles``) until the lowest reaches the
    pretension: the torques stay, the co-contraction (and with it the tendons' negative
    stiffness) is the least the tendons allow.
    """
    from g2p_common.names import LEGS, leg_joint_indices, leg_tendon_indices

    span = max_tension_n - pretension_n
    out = acts.copy()
    for k, q in enumerate(angles):
        arms = plant.moment_arms(q)
        for leg in LEGS:
            j, m = list(leg_joint_indices(leg)), list(leg_tendon_indices(leg))
            n = np.linalg.svd(arms[np.ix_(m, j)].T)[2][-1]
            if n.sum() < 0:
                n = -n
            if not (n > 1e-9).all():
                continue  # no all-positive null vector at this pose: leave the tick as it was
            f = pretension_n + acts[k, m] * span
            f = f - ((f - pretension_n) / n).min() * n
            out[k, m] = np.clip((f - pretension_n) / span, 0.0, 1.0)
    return out


def static_stiffness(plant, sample, period_s: float, pretension_n: float, max_tension_n: float,
                     activations: dict[str, np.ndarray], poses: int = 6) -> list[str]:
    """One leg's static stiffness along the task (N m/rad): gravity's and the tendons' at fixed tensions.

    Under tension control a tendon adds no spring of its own, but its moment arm changes with
    the joint angles, so at fixed tensions it adds -d(R^T f)/dq. With gravity's restoring
    term, the smaller eigenvalue of their sum says whether a leg at rest, commanded open loop,
    is pushed back (> 0) or away (< 0) when it strays from its pose. ``activations``: label ->
    12 activations held fixed. Also printed: the largest eigenvalue of any one tendon's own
    term per newton; where it is <= 0, no tensions at or above the pretension do better than
    the pretension alone.
    """
    lines = []
    zero = np.zeros(8)
    h = 1e-4
    for t in np.arange(poses) * period_s / poses:
        q = sample(t)[0]
        # d(moment arms)/dq of the leg's two joints, (2 joints moved, 12 tendons, 8 joints), and
        # gravity's stiffness: both depend on the pose only.
        d_arms = np.zeros((2, 12, 8))
        k_gravity = np.zeros((2, 2))
        for j in range(2):
            dq = np.zeros(8)
            dq[j] = h
            d_arms[j] = (plant.moment_arms(q + dq) - plant.moment_arms(q - dq)) / (2 * h)
            k_gravity[:, j] = (plant.inverse_dynamics(q + dq, zero, zero)
                               - plant.inverse_dynamics(q - dq, zero, zero))[:2] / (2 * h)
        parts = [f"t {t:4.1f} s, hip {q[0]:+.2f} knee {q[1]:+.2f} rad:"]
        for label, a in activations.items():
            f = pretension_n + np.asarray(a) * (max_tension_n - pretension_n)
            k_tendon = -np.stack([d_arms[j].T @ f for j in range(2)], axis=1)[:2]
            total = np.linalg.eigvalsh(0.5 * (k_tendon + k_gravity + (k_tendon + k_gravity).T))
            parts.append(f"{label}: gravity {np.diag(k_gravity)[0]:.4f} {np.diag(k_gravity)[1]:.4f}, "
                         f"tendons {np.diag(k_tendon)[0]:+.4f} {np.diag(k_tendon)[1]:+.4f}, "
                         f"smallest of the sum {total[0]:+.4f}")
        # Each tendon's own term per newton: if none is positive anywhere, more tension on any
        # tendon only lowers the stiffness, and the pretension row is the most any command gets.
        own = []
        for i in range(3):
            k_i = -d_arms[:, i, :2].T
            own.append(np.linalg.eigvalsh(0.5 * (k_i + k_i.T))[-1])
        parts.append(f"largest eigenvalue of one tendon's own term, per newton: {max(own):+.1e}")
        lines.append(" ".join(parts[:1]) + "\n    " + "\n    ".join(parts[1:]))
    return lines


def _row(label: str, times: np.ndarray, errors: np.ndarray, duration_s: float) -> str:
    from g2p_learner.refinement import rmse_last_half

    zero = np.zeros_like(errors)
    rmse = np.degrees(rmse_last_half(times, zero, errors, duration_s))
    marks = []
    for mark in MARKS_S:
        window = (times > mark - 2.0) & (times <= mark)
        marks.append(f"{np.degrees(errors[window].mean()):7.2f}" if window.any() else "      -")
    return f"| {label:<52} | {rmse.mean():8.3f} | {rmse.max():8.2f} | " + " | ".join(marks) + " |"


def main(argv=None) -> int:
    from g2p_learner import pipeline
    from g2p_learner.session import LearnerConfig
    from quad_sim_driver.plant import PlantConfig
    from trajectory_gen.tasks import make_task

    args = _parse(argv)
    learner = pipeline._apply(LearnerConfig(seed=args.seed), args.set)
    plant = pipeline._apply(PlantConfig(seed=args.seed), args.plant)
    shifts = [float(s) for s in args.shifts.split(",") if s.strip()]
    wall0 = time.perf_counter()
    task = make_task(args.task, **pipeline.task_settings(args.task_set))
    rig = pipeline.InProcessRig(learner, plant, task, log=lambda line: None)
    rig.babble(args.babble, args.seed)
    results = rig.refine(args.trials, args.trial_duration) if args.trials > 0 else []
    print(f"learning: {args.babble:.0f} s babbling, {len(results)} feedback-on trials, RMSE (deg) "
          + " ".join(f"{np.degrees(o.rmse_mean):.2f}" for o in results))
    snapshot, times, acts, angles, outcome = record_trial(rig, args.trial_duration)
    desired = np.array([rig.task.sample(t)[0] for t in times])
    print(f"recorded feedback-on trial: {np.degrees(outcome.rmse_mean):.3f} deg (per joint "
          + " ".join(f"{v:.2f}" for v in np.degrees(outcome.rmse)) + ")")
    print("its activations, mean (min-max) per front-left tendon m0 m1 m2: "
          + ", ".join(f"{acts[:, i].mean():.3f} ({acts[:, i].min():.3f}-{acts[:, i].max():.3f})" for i in range(3)))
    print()
    header = " | ".join(f"{m - 2:4.0f}-{m:.0f} s" for m in MARKS_S)
    print("RMSE: mean over the 8 joints of each joint's RMSE over the trial's last half (deg); then the worst"
          " joint's; then the mean |error| over all joints in 2 s windows (deg)")
    print(f"| {'its activations sent open loop, from':<52} | RMSE     | worst jt | {header} |")
    print("|" + "---|" * (3 + len(MARKS_S)))
    print(_row("(the recorded trial itself, with feedback)", times, np.abs(angles - desired), args.trial_duration))
    sample = rig.task.sample
    pi = rig.tension.pi.config
    rows = [("the same rig state (same noise draws)", {}),
            ("the same state, another sensor-noise draw", {"noise_seed": args.seed + 7919})]
    rows += [(f"every starting angle moved by {s:g} rad", {"shift_rad": s}) for s in shifts]
    least = least_cocontraction(rig.plant, angles, acts, pi.pretension_n, pi.max_tension_n)
    rows += [("the same torques, least co-contraction, same rig", {"acts": least}),
             ("  the same, every starting angle moved by 0.0001 rad", {"acts": least, "shift_rad": 1e-4})]
    for label, kw in rows:
        t, e = replay(snapshot, kw.pop("acts", acts), sample, rig.dt_s, **kw)
        print(_row(label, t, e, args.trial_duration))
    print("\nstatic stiffness of the front-left leg along the task (N m/rad; hip, knee):")
    held = {"pretension alone": np.zeros(12), "the recorded trial's mean activations": acts.mean(axis=0)}
    for line in static_stiffness(rig.plant, sample, rig.task.period_s, pi.pretension_n, pi.max_tension_n, held):
        print("  " + line)
    print(f"\nwall {time.perf_counter() - wall0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
