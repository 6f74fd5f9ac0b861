"""Lifelong adaptation in-process: learner settings compared on one plant change, from one start.

Runs the in-process rig (``g2p_learner.pipeline.InProcessRig``: MuJoCo plant, tension PI, learner
session) through babbling and the paper's refinement trials once, keeps that learner as a
checkpoint, and then, for each variant, continues from the checkpoint with the variant's learner
settings: trials on the original plant (the variant's own baseline), trials on the changed plant,
trials on the original plant again. It prints, per variant, the RMSE of every trial and the two
goals of ``scripts/run_adaptation.sh``: back within ``--ratio`` x the baseline (the median of the
baseline trials) within ``--within`` refinements, and the original plant again (median of its
trials) no worse than the baseline + ``--tolerance``.

    python bench/bench_adaptation.py --change mass_scale=1.3 \\
        --change motor_strength=0.6,1,0.75,1,1,1,1,1,1,1,1,1 \\
        --variant defaults --variant ki=500 --variant weighting=recency,weighting_floor=0.3

The start is kept in ``--start DIR`` (reused when it holds a checkpoint, so variants can be added
later against the same start).
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--babble", type=float, default=300.0)
    p.add_argument("--trials", type=int, default=15, help="trials before the start is kept")
    p.add_argument("--baseline", type=int, default=3, help="trials on the original plant per variant")
    p.add_argument("--changed", type=int, default=8, help="trials on the changed plant")
    p.add_argument("--restored", type=int, default=3, help="trials on the original plant again")
    p.add_argument("--change", action="append", default=[], metavar="NAME=VALUE", help="plant change")
    p.add_argument("--variant", action="append", default=[], metavar="NAME=VALUE,...",
                   help="learner settings of one variant ('defaults' for none)")
    p.add_argument("--start", default="", help="folder of the kept start (default: a temporary one)")
    p.add_argument("--ratio", type=float, default=1.5)
    p.add_argument("--within", type=int, default=5)
    p.add_argument("--tolerance", type=float, default=0.1)
    p.add_argument("--verbose", action="store_true", help="print the learner's log lines")
    args = p.parse_args()

    from g2p_learner.pipeline import InProcessRig, setting_changes
    from g2p_learner.session import LearnerConfig
    from quad_sim_driver.plant import PlantConfig

    if not args.change:
        raise SystemExit("give the plant change, e.g. --change mass_scale=1.3")
    plant0 = PlantConfig(seed=args.seed)
    change = setting_changes(plant0, [pair for c in args.change for pair in c.split(";") if pair])
    variants = args.variant or ["defaults"]
    base = LearnerConfig(seed=args.seed)
    settings = {v: ({} if v == "defaults" else setting_changes(base, v.split(","))) for v in variants}

    tmp = None
    if args.start:
        start = Path(args.start)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="g2p-adapt-")
        start = Path(tmp.name) / "start"
    quiet = lambda line: None  # noqa: E731
    if not (start / "progress.json").is_file():
        rig = InProcessRig(base, plant_config=plant0, log=quiet)
        rig.babble(args.babble, args.seed)
        first = rig.refine(args.trials)
        rig.session.save_checkpoint(start)
        print(f"start: {args.babble:g} s babbling, {args.trials} trials, last "
              f"{np.degrees(first[-1].rmse_mean):.2f} deg; kept in {start}")
    else:
        print(f"start: reusing {start}")

    print(f"change: {change}")
    print("variant | baseline trials | changed trials | original again | back within "
          f"{args.ratio:g}x after | original again <= baseline + {100 * args.tolerance:g} %")
    for name, over in settings.items():
        rig = InProcessRig(dataclasses.replace(base, **over), plant_config=plant0,
                           log=print if args.verbose else quiet)
        rig.session.load_checkpoint(start)
        outs = {"pre": rig.refine(args.baseline)}
        original = rig.plant.config
        rig.plant.set_config(dataclasses.replace(original, **change))
        outs["changed"] = rig.refine(args.changed)
        rig.plant.set_config(original)
        outs["post"] = rig.refine(args.restored)
        pre, changed, post = ([float(np.degrees(o.rmse_mean)) for o in outs[k]] for k in ("pre", "changed", "post"))
        # The plant condition each trial's data went to (with contexts on): after each trial.
        conditions = " ".join("".join(str(o.context) for o in outs[k]) for k in ("pre", "changed", "post"))
        b = statistics.median(pre)
        back = next((k for k, v in enumerate(changed) if v <= args.ratio * b), None)
        met_back = back is not None and back <= args.within
        restored = statistics.median(post)
        met_orig = restored <= b * (1 + args.tolerance)
        fmt = lambda vs: " ".join(f"{v:.2f}" for v in vs)  # noqa: E731
        print(f"{name} | {fmt(pre)} (median {b:.2f}) | {fmt(changed)} | {fmt(post)} (median {restored:.2f}) | "
              f"{'never' if back is None else back} ({'met' if met_back else 'MISSED'}) | "
              f"{'met' if met_orig else 'MISSED'}" + (f" | conditions {conditions}" if over.get("contexts") else ""))
        sys.stdout.flush()
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
