"""Ablation bench: what each addition to the paper's G2P buys, in-process, over seeds and conditions.

Rows: the ``paper`` preset; the ``default`` preset; ``default`` minus each component that is on
in it; ``paper`` plus each component (g2p_learner.presets.COMPONENTS). Conditions: the default
plant, two changed plants, the orbit task, and a 60 s babbling run. Each (condition, row, seed)
is one in-process curriculum (InProcessRig: MuJoCo plant, tension PI, learner session), written
to ``OUT/runs/`` as JSON when it ends; a second call with the same ``--out`` skips the runs it
finds, so the bench resumes where it was stopped.

Columns, per row and condition: trial 1, trial 5, trial 15 and the median of trials 11-15,
each as the median over seeds with the smallest and largest seed beside it (with fewer than 11
trials, ``--trials``, the last column is the median of the last half of the trials); stuck legs (legs
whose worst joint is over 10 deg in the last trial, summed over seeds); and the robot time,
babbling plus trials, until a trial's RMSE first falls below 1 deg (median over seeds; "-"
when a seed never gets there). Output: the table on stdout, ``OUT/ablation.csv`` (rows),
``OUT/runs.csv`` (every run, every trial) and ``OUT/ablation.png`` (box plots of the median of
trials 11-15 over seeds, per row, one panel per condition).

    python bench/bench_ablation.py --out results/ablation                     # the whole bench (hours)
    python bench/bench_ablation.py --out /tmp/abl --seeds 2 --conditions plant --rows paper,default,minus

The full bench is 5 conditions x 27 rows x 5 seeds of 10 minutes of robot time each; on the
2-core machine that is many hours: run it where cores are free, or in parts (``--conditions``,
``--rows``, ``--seeds``) into the same ``--out``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from g2p_learner.presets import COMPONENTS, PRESET_NAMES, default_in_preset, with_component

STUCK_DEG = 10.0  # a leg whose worst joint is over this in the last trial counts as stuck
GOAL_DEG = 1.0  # robot time until a trial's RMSE first falls below this

# condition -> (plant settings, task, task settings, babbling s)
CONDITIONS: dict[str, tuple[dict, str, dict, float | None]] = {
    "plant": ({}, "trot", {}, None),
    "heavy": ({"mass_scale": 1.3, "friction_scale": 1.5}, "trot", {}, None),
    "delayed": ({"command_delay_s": 0.013}, "trot", {}, None),
    "orbit": ({}, "orbit", {}, None),
    "babble60": ({}, "trot", {}, 60.0),
}


@dataclass(frozen=True)
class Row:
    """One row of the table: a preset with some components switched."""

    name: str
    preset: str
    changes: dict


def all_rows() -> list[Row]:
    """paper, default, default minus each component on in it, paper plus each component."""
    rows = [Row("paper", "paper", {}), Row("default", "default", {})]
    rows += [Row(f"default-{c.name}", "default", with_component(c.name, False))
             for c in COMPONENTS if default_in_preset(c.name)]
    rows += [Row(f"paper+{c.name}", "paper", with_component(c.name, True)) for c in COMPONENTS]
    return rows


def pick_rows(spec: str) -> list[Row]:
    """Rows by name, or the groups ``minus`` and ``plus``, comma-separated (``all``: every row)."""
    rows = all_rows()
    if spec == "all":
        return rows
    out: list[Row] = []
    by_name = {r.name: r for r in rows}
    for word in spec.split(","):
        if word == "minus":
            out += [r for r in rows if r.name.startswith("default-")]
        elif word == "plus":
            out += [r for r in rows if r.name.startswith("paper+")]
        elif word in by_name:
            out.append(by_name[word])
        else:
            raise SystemExit(f"unknown row {word!r}; rows: {', '.join(by_name)}, or minus, plus, all")
    return out


def run_one(condition: str, row: Row, seed: int, babble_s: float, trials: int, trial_s: float) -> dict:
    """One curriculum; returns its record (per-trial mean RMSE and per-leg worst joint, deg)."""
    from g2p_learner.pipeline import InProcessRig
    from g2p_learner.session import LearnerConfig
    from quad_sim_driver.plant import PlantConfig
    from trajectory_gen.tasks import make_task

    plant_changes, task_kind, task_params, babble_override = CONDITIONS[condition]
    babble_s = babble_override if babble_override is not None else babble_s
    learner = LearnerConfig.for_preset(row.preset, seed=seed, **row.changes)
    plant = PlantConfig(seed=seed, **plant_changes)
    rig = InProcessRig(learner, plant, make_task(task_kind, **task_params), log=lambda _line: None)
    t0 = time.perf_counter()
    rig.babble(babble_s, seed)
    outs = rig.refine(trials, trial_s)
    legs = np.degrees(np.array([o.rmse for o in outs])).reshape(len(outs), 4, 2).max(axis=2)
    return {"condition": condition, "row": row.name, "seed": seed, "babble_s": babble_s, "trial_s": trial_s,
            "rmse_deg": [float(np.degrees(o.rmse_mean)) for o in outs], "leg_worst_deg": legs.tolist(),
            "recoveries": [o.recoveries for o in outs], "wall_s": time.perf_counter() - t0}


def _trial(rec: dict, k: int) -> float:
    r = rec["rmse_deg"]
    return r[k - 1] if len(r) >= k else float("nan")


def _late(rec: dict) -> float:
    r = rec["rmse_deg"]
    return float(np.median(r[10:15])) if len(r) >= 11 else float(np.median(r[len(r) // 2:]))


def _time_to_goal(rec: dict) -> float:
    for k, v in enumerate(rec["rmse_deg"], start=1):
        if v < GOAL_DEG:
            return rec["babble_s"] + k * rec["trial_s"]
    return float("inf")


def _stuck(rec: dict) -> int:
    return int(sum(v > STUCK_DEG for v in rec["leg_worst_deg"][-1]))


def summarise(records: list[dict]) -> dict:
    """One table row from the runs of one (condition, row) over seeds."""
    def spread(values: list[float]) -> tuple[float, float, float]:
        v = np.array(values, dtype=float)
        v = v[np.isfinite(v)]
        return (float(np.median(v)), float(v.min()), float(v.max())) if v.size else (math.nan,) * 3

    goal = [_time_to_goal(r) for r in records]
    return {"seeds": len(records), "t1": spread([_trial(r, 1) for r in records]),
            "t5": spread([_trial(r, 5) for r in records]), "t15": spread([_trial(r, 15) for r in records]),
            "late": spread([_late(r) for r in records]), "stuck": sum(_stuck(r) for r in records),
            "goal_s": float(np.median(goal)) if all(math.isfinite(g) for g in goal) else float("inf"),
            "goal_reached": sum(math.isfinite(g) for g in goal)}


def _cell(s: tuple[float, float, float]) -> str:
    return f"{s[0]:.2f} [{s[1]:.2f}-{s[2]:.2f}]"


def table(summary: dict[tuple[str, str], dict], conditions: list[str], rows: list[Row]) -> str:
    """The table as text (markdown), one block per condition."""
    lines = []
    for cond in conditions:
        lines += [f"\ncondition {cond}", "",
                  "| row | seeds | trial 1 (deg) | trial 5 | trial 15 | median 11-15 | stuck legs | "
                  f"robot s to < {GOAL_DEG:g} deg |", "|---|---|---|---|---|---|---|---|"]
        for row in rows:
            s = summary.get((cond, row.name))
            if s is None:
                continue
            goal = f"{s['goal_s']:.0f}" if math.isfinite(s["goal_s"]) else f"- ({s['goal_reached']}/{s['seeds']})"
            lines.append(f"| {row.name} | {s['seeds']} | {_cell(s['t1'])} | {_cell(s['t5'])} | {_cell(s['t15'])} | "
                         f"{_cell(s['late'])} | {s['stuck']} | {goal} |")
    return "\n".join(lines)


def write_outputs(out: Path, records: list[dict], summary: dict, conditions: list[str], rows: list[Row]) -> None:
    """ablation.csv, runs.csv and ablation.png in ``out``."""
    with open(out / "ablation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["condition", "row", "seeds", *(f"{c}_{s}" for c in ("trial1", "trial5", "trial15", "median11_15")
                                                   for s in ("median", "min", "max")),
                    "stuck_legs", "robot_s_to_goal", "seeds_reaching_goal"])
        for (cond, name), s in summary.items():
            w.writerow([cond, name, s["seeds"], *s["t1"], *s["t5"], *s["t15"], *s["late"], s["stuck"], s["goal_s"],
                        s["goal_reached"]])
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["condition", "row", "seed", "trial", "rmse_deg", "recoveries", "wall_s"])
        for r in records:
            for k, (v, n) in enumerate(zip(r["rmse_deg"], r["recoveries"], strict=True), start=1):
                w.writerow([r["condition"], r["row"], r["seed"], k, v, n, r["wall_s"]])
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(conditions), 1, figsize=(max(6.0, 0.5 * len(rows) + 2), 3.2 * len(conditions)),
                             squeeze=False)
    for ax, cond in zip(axes[:, 0], conditions, strict=True):
        names = [r.name for r in rows if any(x["condition"] == cond and x["row"] == r.name for x in records)]
        data = [[_late(x) for x in records if x["condition"] == cond and x["row"] == n] for n in names]
        if data:
            ax.boxplot(data)
            ax.set_xticks(range(1, len(names) + 1), names, rotation=60, ha="right", fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel("median RMSE 11-15 (deg)")
        ax.set_title(f"condition {cond}")
    fig.tight_layout()
    fig.savefig(out / "ablation.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="results folder (runs found there are not run again)")
    p.add_argument("--seeds", type=int, default=5, help="seeds 1..N")
    p.add_argument("--conditions", default=",".join(CONDITIONS), help=f"comma-separated: {', '.join(CONDITIONS)}")
    p.add_argument("--rows", default="all", help="row names, or minus, plus, all (comma-separated)")
    p.add_argument("--babble", type=float, default=300.0, help="babbling s of robot time (babble60: 60)")
    p.add_argument("--trials", type=int, default=15)
    p.add_argument("--trial-s", type=float, default=20.0)
    p.add_argument("--report-only", action="store_true", help="only summarise the runs found in --out")
    args = p.parse_args(argv)
    conditions = args.conditions.split(",")
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown:
        raise SystemExit(f"unknown condition(s) {unknown}; conditions: {', '.join(CONDITIONS)}")
    if not 1 <= args.seeds <= 100 or args.trials < 1 or not 0 < args.trial_s <= 3600 or not 0 < args.babble <= 3600:
        raise SystemExit("need 1..100 seeds, at least one trial, and durations in (0, 3600] s")
    rows = pick_rows(args.rows)
    assert set(r.preset for r in rows) <= set(PRESET_NAMES)
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    import torch
    torch.set_num_threads(1)
    records = []
    todo = [(c, r, s) for c in conditions for r in rows for s in range(1, args.seeds + 1)]
    for i, (cond, row, seed) in enumerate(todo, start=1):
        path = out / "runs" / f"{cond}__{row.name}__s{seed}.json"
        if path.is_file():
            records.append(json.loads(path.read_text()))
            continue
        if args.report_only:
            continue
        rec = run_one(cond, row, seed, args.babble, args.trials, args.trial_s)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(rec))
        tmp.replace(path)
        records.append(rec)
        print(f"[{i}/{len(todo)}] {cond} {row.name} seed {seed}: trial 1 {rec['rmse_deg'][0]:.2f}, "
              f"last {rec['rmse_deg'][-1]:.2f} deg, wall {rec['wall_s']:.0f} s", file=sys.stderr, flush=True)
    summary = {}
    for cond in conditions:
        for row in rows:
            mine = [r for r in records if r["condition"] == cond and r["row"] == row.name]
            if mine:
                summary[(cond, row.name)] = summarise(mine)
    print(f"ablation: {args.babble:g} s babbling (babble60: 60 s), {args.trials} trials of {args.trial_s:g} s; "
          f"median over seeds [min-max]")
    print(table(summary, conditions, rows))
    write_outputs(out, records, summary, conditions, rows)
    print(f"\nwritten {out / 'ablation.csv'}, {out / 'runs.csv'}, {out / 'ablation.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
