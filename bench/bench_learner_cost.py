"""The learner's own cost, without ROS: per-tick refinement step and retraining time, in-process.

Runs the in-process rig (``g2p_learner.pipeline.InProcessRig``: MuJoCo plant, tension PI,
learner session, with the default ``LearnerConfig`` unless ``--set`` says otherwise) through
babbling and a few trials, and prints:

- per trial: the wall time of the learner's tick (``LearnerSession.tick``, which calls
  ``TrialController.step``) per tick, mean and median, against the rest of the in-process
  tick (plant, tension PI);
- per retraining: the time of ``InverseMaps.fit`` (as the session reports it) and of the data
  preparation before it (``Dataset.arrays`` and ``Dataset.weights``);
- a fingerprint of what was learned and sent: a hash of every activation of every trial tick,
  of the final maps' weights and the trials' RMSE (the losses are printed in full). Two code versions that
  compute the same thing print the same fingerprint for the same arguments.

    python bench/bench_learner_cost.py                       # 60 s babbling, 3 trials of 20 s
    python bench/bench_learner_cost.py --babble 300 --trials 15
    python bench/bench_learner_cost.py --retrain CHECKPOINT_DIR --repeat 3   # retraining alone

With ``--retrain`` it instead times warm retrainings (``InverseMaps.fit`` with the session's
settings: ``epochs_refine``, ``max_steps_refine``) on a saved checkpoint's data set and maps
(``dataset.npz`` and ``maps.pt``, e.g. ``bench_learning.py --keep DIR`` leaves them in DIR/maps),
each from the saved state, and prints their times and a hash of the trained weights.
"""
from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import time

import numpy as np


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--babble", type=float, default=60.0, help="babbling duration (s of robot time)")
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--trial-duration", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--sampler", choices=("cycle", "task"), default="cycle",
                   help="what the trials follow: cycle = the task's published cycle (360 points) through "
                        "g2p_common.cycle.CycleSampler, as the learner node does; task = the task's own sample")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="learner setting")
    p.add_argument("--retrain", default="", metavar="DIR", help="time retraining on DIR/dataset.npz and DIR/maps.pt")
    p.add_argument("--repeat", type=int, default=3, help="retrainings to time (with --retrain)")
    p.add_argument("--threads", default="1", metavar="N[,N...]",
                   help="with --retrain: torch threads of each retraining, in turn (e.g. 1,2: alternate)")
    return p.parse_args()


def retrain(args: argparse.Namespace) -> int:
    """Time warm retrainings on a saved data set and maps; print their times and the weights' hash."""
    from pathlib import Path

    from g2p_learner import pipeline
    from g2p_learner.dataset import Dataset
    from g2p_learner.inverse_map import InverseMaps
    from g2p_learner.session import LearnerConfig

    cfg = pipeline._apply(LearnerConfig(seed=args.seed), args.set)
    mc = cfg.maps()
    folder = Path(args.retrain)
    ds = Dataset.load(folder / "dataset.npz")
    counts = [int(v) for v in args.threads.split(",")]
    for k in range(args.repeat * len(counts)):
        threads = counts[k % len(counts)]
        maps = InverseMaps.load(folder / "maps.pt")
        t0 = time.perf_counter()
        X, Y = ds.arrays()
        w = ds.weights(cfg.weighting_config())
        t1 = time.perf_counter()
        loss, fit_s = maps.fit(X, Y, w, epochs=mc.epochs_refine, max_steps=mc.max_steps_refine, threads=threads)
        digest = hashlib.sha256()
        for p in sorted(maps.params):
            digest.update(maps.params[p].detach().numpy().tobytes())
        print(f"retraining {k + 1}: {X.shape[1]} pairs, {threads} thread(s), data preparation {t1 - t0:.3f} s, "
              f"fit {fit_s:.3f} s, loss {loss!r}, weights {digest.hexdigest()[:16]}")
    return 0


def main() -> int:
    from g2p_learner import pipeline
    from g2p_learner.session import LearnerConfig
    from quad_sim_driver.plant import PlantConfig

    args = _parse()
    if args.retrain:
        return retrain(args)
    learner = pipeline._apply(LearnerConfig(seed=args.seed), args.set)
    rig = pipeline.InProcessRig(learner, PlantConfig(seed=args.seed), log=lambda _line: None)
    session = rig.session
    if args.sampler == "cycle":
        from g2p_common.cycle import CycleSampler

        c = rig.task.cycle(360)
        sample = CycleSampler(c.times_s, c.q, c.qd, c.qdd, c.period_s, c.kind).sample
    else:
        sample = rig.task.sample

    # Time the learner's tick and the data preparation of each retraining by wrapping them
    # (the wrappers only measure; they call the real methods).
    tick_s: list[float] = []
    real_tick = session.tick

    def timed_tick(t_s, q):
        t0 = time.perf_counter()
        out = real_tick(t_s, q)
        tick_s.append(time.perf_counter() - t0)
        return out

    session.tick = timed_tick
    prep_s: list[float] = []
    ds = session.dataset
    real_arrays, real_weights = ds.arrays, ds.weights

    depth = [0]  # weights() calls arrays() itself: time only the outermost call

    def timed(fn):
        def inner(*a, **k):
            depth[0] += 1
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                depth[0] -= 1
                if depth[0] == 0:
                    prep_s.append(time.perf_counter() - t0)
        return inner

    ds.arrays, ds.weights = timed(real_arrays), timed(real_weights)

    t0 = time.perf_counter()
    b = rig.babble(args.babble, args.seed)
    print(f"babbling {args.babble:.0f} s: wall {time.perf_counter() - t0:.2f} s, training {b.train_seconds:.2f} s, "
          f"loss {b.train_loss!r}")
    digest = hashlib.sha256()
    rows = []
    for _ in range(args.trials):
        tick_s.clear()
        prep_s.clear()
        phase = session.begin_trial(args.trial_duration, sample, rig.kind, getattr(rig.task, "period_s", None))
        rig.idle(rig.rest_s)
        idle_ticks = len(tick_s)
        wall0 = time.perf_counter()
        while not phase.done.is_set():
            act, _ = rig.tick()
            digest.update(np.asarray(act, dtype=np.float64).tobytes())
        loop_s = time.perf_counter() - wall0
        trial_ticks = tick_s[idle_ticks:]
        prep_s.clear()
        o = session.finish_trial(phase)
        rows.append((o, trial_ticks, loop_s, sum(prep_s)))
    session.release_hold()
    for p in sorted(session.maps.params):
        digest.update(session.maps.params[p].detach().numpy().tobytes())

    print("trial  rmse_deg  learner_tick_us(mean/median)  rest_of_tick_us  fit_s  prep_s  recoveries  loss")
    for o, ticks, loop_s, prep in rows:
        n = len(ticks)
        learner_us = 1e6 * sum(ticks) / n
        rest_us = 1e6 * (loop_s - sum(ticks)) / n
        median_us = 1e6 * statistics.median(ticks)
        print(f"{o.trial:5d}  {np.degrees(o.rmse_mean):8.4f}  {learner_us:10.1f} / {median_us:7.1f}"
              f"  {rest_us:15.1f}  {o.train_seconds:5.3f}  {prep:6.3f}  {o.recoveries:10d}  {o.train_loss!r}")
        digest.update(repr(o.rmse).encode())
    print(f"fingerprint {digest.hexdigest()[:16]} (activations of every trial tick, final weights, RMSE)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
