"""Ablation bench: what each addition to the paper's G2P buys, over seeds and conditions, as a sweep.

A front over the sweep engine (``g2p_learner.sweep``, docs/sweeps.md): it loads the ablation's
SPEC (``config/sweep_ablation.yaml``: rows ``paper``, ``default``, ``default`` minus each
component on in it and ``paper`` plus each component of g2p_learner.presets.COMPONENTS;
conditions: the default plant, two changed plants, the orbit task, and 60 s of babbling; 5
seeds), keeps the part that ``--rows``, ``--conditions`` and ``--seeds`` pick and the
curriculum that ``--babble``, ``--trials`` and ``--trial-s`` set, and runs it as a sweep into
``--out``: one cell per (row, condition, seed), on a local Ray (``--workers N``), on a Ray
cluster (``--address``), or in this process (``--workers 0``). As with every sweep, the
cells found in ``OUT/results.csv`` are not run again (the bench resumes, and parts run into
the same ``--out`` add up), and a cell that fails is recorded with its error.

It prints the report's ablation table (``OUT/report/ablation.md``): per row and condition,
trial 1, trial 5, trial 15 and the median of trials 11-15 (each the median over seeds with
the smallest and largest beside it; with fewer than 11 trials the last column is the median
of the last half of the trials), stuck legs (legs whose worst joint is over 10 deg in the last
trial, summed over seeds), and the robot time, babbling plus trials, until a trial's RMSE
first falls below 1 deg (median over seeds; "-" when a seed never gets there). Beside it in
``OUT/report/``: ``ablation.csv`` and ``ablation.png`` (box plots of the median of trials
11-15 per row, one panel per condition), and the sweep's summary.

    python bench/bench_ablation.py --out results/ablation                     # the whole bench (hours)
    python bench/bench_ablation.py --out /tmp/abl --seeds 2 --conditions plant --rows paper,default,minus
    python bench/bench_ablation.py --out results/ablation --address HEAD_IP:6379   # on a Ray cluster

The full bench is 27 rows x 5 conditions x 5 seeds = 675 cells of 10 minutes of robot time
each; on the 2-core machine that is many hours: run it on a Ray cluster (docs/sweeps.md), or in
parts (``--conditions``, ``--rows``, ``--seeds``) into the same ``--out``.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from g2p_learner import sweep

SPEC = Path(__file__).resolve().parents[1] / "config" / "sweep_ablation.yaml"
ROWS, CONDITIONS = "learner", "condition"  # the SPEC's two named axes


def pick_rows(names: Sequence[str], words: str) -> list[str]:
    """Rows by name, or the groups ``minus`` and ``plus``, comma-separated (``all``: every row).

    Raises:
        SystemExit: on an unknown row.
    """
    if words == "all":
        return list(names)
    out: list[str] = []
    for word in words.split(","):
        if word == "minus":
            picked = [n for n in names if n.startswith("default-")]
        elif word == "plus":
            picked = [n for n in names if n.startswith("paper+")]
        elif word in names:
            picked = [word]
        else:
            raise SystemExit(f"unknown row {word!r}; rows: {', '.join(names)}, or minus, plus, all")
        out += [n for n in picked if n not in out]
    return out


def part(raw: Mapping[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """The part of the ablation's SPEC that the options pick (rows, conditions, seeds, curriculum).

    Raises:
        SystemExit: on an unknown row or condition, or a SPEC without the two axes.
    """
    spec = dict(raw)
    axes = dict(spec.get("axes") or {})
    if not isinstance(axes.get(ROWS), Mapping) or not isinstance(axes.get(CONDITIONS), Mapping):
        raise SystemExit(f"the SPEC needs named axes {ROWS!r} (rows) and {CONDITIONS!r} (conditions)")
    rows = pick_rows(list(axes[ROWS]), args.rows)
    conditions = list(axes[CONDITIONS]) if args.conditions is None else args.conditions.split(",")
    unknown = [c for c in conditions if c not in axes[CONDITIONS]]
    if unknown:
        raise SystemExit(f"unknown condition(s) {unknown}; conditions: {', '.join(axes[CONDITIONS])}")
    axes[ROWS] = {n: axes[ROWS][n] for n in rows}
    axes[CONDITIONS] = {c: axes[CONDITIONS][c] for c in conditions}
    spec["axes"] = axes
    if args.seeds is not None:
        spec["seeds"] = {"start": 1, "stop": args.seeds + 1}
    changes = {"babble_s": args.babble, "trials": args.trials, "trial_s": args.trial_s}
    spec["curriculum"] = {**(spec.get("curriculum") or {}), **{k: v for k, v in changes.items() if v is not None}}
    return spec


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="results folder (cells found there are not run again)")
    p.add_argument("--spec", default=str(SPEC), help="the ablation's SPEC (default config/sweep_ablation.yaml)")
    p.add_argument("--seeds", type=int, default=None, help="seeds 1..N (default the SPEC's: 1..5)")
    p.add_argument("--conditions", default=None, help="comma-separated condition names (default all)")
    p.add_argument("--rows", default="all", help="row names, or minus, plus, all (comma-separated)")
    p.add_argument("--babble", type=float, default=None,
                   help="babbling s of robot time (default the SPEC's, 300; babble60 keeps 60)")
    p.add_argument("--trials", type=int, default=None, help="trials (default the SPEC's, 15)")
    p.add_argument("--trial-s", type=float, default=None, help="s per trial (default the SPEC's, 20)")
    p.add_argument("--workers", type=int, default=None,
                   help="cells at a time (default all cores, or the cluster's CPUs); 0: in this process")
    p.add_argument("--address", default=None, help="join this Ray cluster (HEAD_IP:6379, or auto)")
    p.add_argument("--retry-failed", action="store_true", help="run again the cells recorded as failed")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--report-only", action="store_true", help="only print the table of the cells in --out")
    args = p.parse_args(argv)
    if args.report_only:
        return sweep.main(["--report", args.out, "--table", "ablation"])
    if args.seeds is not None and not 1 <= args.seeds <= 100:
        raise SystemExit(f"--seeds must be in 1..100, got {args.seeds}")
    spec = part(yaml.safe_load(Path(args.spec).read_text()), args)
    options = ["--out", args.out, *(["--workers", str(args.workers)] if args.workers is not None else []),
               *(["--address", args.address] if args.address else []),
               *(["--retry-failed"] if args.retry_failed else []), *(["--quiet"] if args.quiet else [])]
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", prefix="ablation_") as f:
        f.write(f"# {Path(args.spec).name}, the part bench_ablation.py {' '.join(argv or sys.argv[1:])} picks\n")
        yaml.safe_dump(spec, f, sort_keys=False)
        f.flush()
        return sweep.main([f.name, *options])


if __name__ == "__main__":
    sys.exit(main())
