"""The report of a sweep: a table grouped by one axis or more, box plots and learning curves.

Reads ``DIR/results.csv`` (the last row of each cell) and ``DIR/spec.yaml`` (the axes, the
names of named values, and the default grouping, threshold and table), and writes into
``DIR/report/``:

- ``summary.csv`` and ``summary.md``: per value of the axis (per combination of values, when
  grouped by several), the cells, how many failed, the median and quartiles of the RMSE (deg,
  mean over the joints) at trial 1 and at the threshold's trial, and the share of the group's
  cells (failed ones count as not meeting it) whose RMSE at that trial is at most the threshold;
- ``rmse_boxplot.png``: box plots of the RMSE per trial, one box per value of the axis;
- ``learning_curve.png``: the median RMSE per trial for each value of the axis, with bands
  over its cells (its seeds, and any other axis): quartiles, and min to max lighter.

With the ablation table (``report: {table: ablation}`` or ``--table ablation``), grouped by
``ROWS[,BLOCKS]`` (``learner,condition``), it writes instead of the two figures:

- ``ablation.csv`` and ``ablation.md``: per row and block, trial 1, trial 5, trial 15 and the
  median of trials 11-15 (each the median over the group's cells with the smallest and largest
  beside it), stuck legs, and the robot time until a trial first falls below 1 deg;
- ``ablation.png``: box plots of the median of trials 11-15 per row, one panel per block.

A value of a named axis is shown by its name in the SPEC of the last run, found by the cell's
key (so a renamed value shows its new name); a cell that is not in that SPEC shows the name
its row was written with.
"""
from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from g2p_learner.sweep_results import RESULTS_NAME, latest_by_key, read_rows
from g2p_learner.sweep_spec import GROUPS, Spec, SpecError, axis_value, cells, parse_spec, value_text

ABLATION_TRIALS = (1, 5, 15)  # the trials the ablation table shows (those a curriculum has)
LATE_TRIALS = (11, 15)  # the ablation's late column: median of these trials (both included)
STUCK_DEG = 10.0  # a leg whose worst joint is over this in the last trial counts as stuck
GOAL_DEG = 1.0  # robot time until a trial's RMSE first falls below this


class ReportError(ValueError):
    """No results to report, or an axis that is not one."""


def _over_groups(axis: str) -> bool:
    """Whether ``axis`` is a named axis over several groups (not seed, GROUP or GROUP.NAME)."""
    return axis != "seed" and axis.partition(".")[0] not in GROUPS


class Labels:
    """How a row shows the value of an axis, and where that value sorts.

    Args:
        spec: the sweep's SPEC (its named values give the names), or None.
    """

    def __init__(self, spec: Spec | None) -> None:
        self.by_key: dict[str, dict[str, str]] = {c.key: c.names for c in cells(spec)} if spec else {}
        self.order = {axis: {n: i for i, n in enumerate(names)} for axis, names in spec.names.items()} if spec else {}

    def _name(self, row: Mapping[str, Any], axis: str) -> str | None:
        """The name of the row's value of a named axis: from the SPEC, else as the row was written."""
        name = self.by_key.get(row["key"], {}).get(axis)
        if name is None and axis != "seed" and "." not in axis:
            name = row.get(axis) or None
        return None if name is None else str(name)

    def text(self, row: Mapping[str, Any], axis: str) -> str:
        """The value of ``axis`` in ``row``: the value's name for a named axis, else the value."""
        name = self._name(row, axis)
        if name is not None:
            return name
        return "-" if _over_groups(axis) else value_text(axis_value(row["settings"], axis))

    def sort_key(self, row: Mapping[str, Any], axis: str) -> tuple:
        """Named values in the SPEC's order (others after them, by name); numbers by value."""
        name = self._name(row, axis)
        if name is not None or _over_groups(axis):
            index = self.order.get(axis, {}).get(name)
            return (0, index, "") if index is not None else (1, 0, name or "-")
        return _sort_key(axis_value(row["settings"], axis))


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _log_axis(ax) -> None:
    """A log RMSE axis labelled in plain numbers (0.5, 1, 2, 5, ... deg)."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    ax.grid(True, which="major", axis="y", alpha=0.3)


def _groups(rows: Sequence[Mapping[str, Any]], by: Sequence[str],
            labels: Labels) -> dict[tuple[str, ...], list[Mapping[str, Any]]]:
    """The rows by their values of the ``by`` axes, in the axes' order."""
    groups: dict[tuple[str, ...], list[Mapping[str, Any]]] = {}
    order = sorted(rows, key=lambda r: tuple(labels.sort_key(r, a) for a in by))
    for r in order:
        groups.setdefault(tuple(labels.text(r, a) for a in by), []).append(r)
    return groups


def _legend(by: Sequence[str], value: Sequence[str]) -> str:
    return ", ".join(f"{a} = {v}" for a, v in zip(by, value, strict=True))


def _sort_key(value: Any) -> tuple:
    if value is None:
        return (0, 0.0, "")
    if isinstance(value, int | float) and not isinstance(value, bool):
        return (1, float(value), "")
    return (2, 0.0, value_text(value))


def _trial_value(row: Mapping[str, Any], trial: int) -> float:
    """RMSE (deg) of a cell at ``trial`` (its last trial if it ran fewer); NaN if it failed."""
    rm = row.get("rmse_deg") or []
    if row["status"] != "ok" or not rm:
        return float("nan")
    return float(rm[min(trial, len(rm)) - 1])


def _quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    v = np.asarray([x for x in values if np.isfinite(x)])
    if not len(v):
        return (float("nan"),) * 3
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return float(med), float(q1), float(q3)


def summary_rows(rows: Sequence[Mapping[str, Any]], by: Sequence[str], trial: int, deg: float,
                 labels: Labels | None = None) -> list[dict[str, Any]]:
    """One summary row per value of the ``by`` axes (a column each)."""
    out = []
    for value, group in _groups(rows, by, labels or Labels(None)).items():
        first = [_trial_value(r, 1) for r in group]
        at = [_trial_value(r, trial) for r in group]
        m1, a1, b1 = _quartiles(first)
        mk, ak, bk = _quartiles(at)
        meets = sum(1 for v in at if np.isfinite(v) and v <= deg)
        out.append({**dict(zip(by, value, strict=True)), "cells": len(group),
                    "failed": sum(r["status"] != "ok" for r in group),
                    "trial1_median_deg": m1, "trial1_q1_deg": a1, "trial1_q3_deg": b1,
                    f"trial{trial}_median_deg": mk, f"trial{trial}_q1_deg": ak, f"trial{trial}_q3_deg": bk,
                    f"share_trial{trial}_le_{deg:g}_deg": meets / len(group)})
    return out


def markdown(table: Sequence[Mapping[str, Any]], by: Sequence[str], trial: int, deg: float) -> str:
    """The summary as a Markdown table."""
    trials = [1] if trial == 1 else [1, trial]
    head = [*by, "cells", "failed", *(f"trial {t} median [q1, q3] (deg)" for t in trials),
            f"trial {trial} <= {deg:g} deg"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        stats = [f"{r[f'trial{t}_median_deg']:.2f} [{r[f'trial{t}_q1_deg']:.2f}, {r[f'trial{t}_q3_deg']:.2f}]"
                 for t in trials]
        share = 100 * r[f"share_trial{trial}_le_{deg:g}_deg"]
        lines.append("| " + " | ".join(str(r[a]) for a in by) + f" | {r['cells']} | {r['failed']} | "
                     + " | ".join(stats) + f" | {share:.0f}% |")
    return "\n".join(lines)


# ----------------------------------------------------------------------- the ablation table
def _late_window(trials: int) -> tuple[int, int]:
    """The trials of the late column: 11-15, or the last half of a shorter curriculum."""
    if trials >= LATE_TRIALS[0]:
        return LATE_TRIALS[0], min(trials, LATE_TRIALS[1])
    return trials // 2 + 1, trials


def _late(rm: Sequence[float]) -> float:
    lo, hi = _late_window(len(rm))
    return float(np.median(rm[lo - 1:hi]))


def _stuck(row: Mapping[str, Any]) -> int:
    """Legs whose worst joint is over STUCK_DEG in the last trial (joints in leg order, hip then knee)."""
    joints = (row.get("joint_rmse_deg") or [[]])[-1]
    legs = np.asarray(joints, dtype=float).reshape(-1, 2).max(axis=1)
    return int(np.sum(legs > STUCK_DEG))


def _time_to_goal(row: Mapping[str, Any]) -> float:
    """Robot s, babbling plus trials, until a trial's RMSE first falls below GOAL_DEG; inf if never."""
    cur = row["settings"]["curriculum"]
    for k, v in enumerate(row["rmse_deg"], start=1):
        if v < GOAL_DEG:
            return float(cur["babble_s"]) + k * float(cur["trial_s"])
    return math.inf


def _spread(values: Sequence[float]) -> tuple[float, float, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return (float(np.median(v)), float(v.min()), float(v.max())) if v.size else (math.nan,) * 3


def ablation_rows(rows: Sequence[Mapping[str, Any]], by: Sequence[str],
                  labels: Labels | None = None) -> list[dict[str, Any]]:
    """One row of the ablation table per value of the ``by`` axes; failed cells count in
    ``failed`` and as not reaching the goal, and are left out of the other columns."""
    out = []
    for value, group in _groups(rows, by, labels or Labels(None)).items():
        ok = [r for r in group if r["status"] == "ok" and r.get("rmse_deg")]
        row: dict[str, Any] = {**dict(zip(by, value, strict=True)), "cells": len(group),
                               "failed": len(group) - len(ok)}
        for k in ABLATION_TRIALS:
            row[f"trial{k}"] = _spread([r["rmse_deg"][k - 1] if len(r["rmse_deg"]) >= k else math.nan for r in ok])
        row["late"] = _spread([_late(r["rmse_deg"]) for r in ok])
        row["stuck_legs"] = sum(_stuck(r) for r in ok)
        goal = [_time_to_goal(r) for r in ok] + [math.inf] * (len(group) - len(ok))
        row["goal_reached"] = sum(math.isfinite(g) for g in goal)
        row["goal_s"] = float(np.median(goal)) if row["goal_reached"] == len(goal) else math.inf
        out.append(row)
    return out


def _blocks(by: Sequence[str], table: Sequence[Mapping[str, Any]]) -> dict[tuple[str, ...], list[Mapping]]:
    """The table's rows by their values of the axes after the first, in the table's order of those."""
    blocks: dict[tuple[str, ...], list[Mapping]] = {}
    order = {}
    for r in table:
        order.setdefault(tuple(r[a] for a in by[1:]), len(order))
    for r in sorted(table, key=lambda r: order[tuple(r[a] for a in by[1:])]):
        blocks.setdefault(tuple(r[a] for a in by[1:]), []).append(r)
    return blocks


def ablation_markdown(table: Sequence[Mapping[str, Any]], by: Sequence[str], trials: int) -> str:
    """The ablation table as Markdown: rows by the first axis, one block per value of the others."""
    shown = [k for k in ABLATION_TRIALS if k <= trials]
    lo, hi = _late_window(trials)
    late = f"median {lo}-{hi}" if hi > lo else f"median {lo}"
    lines = [f"median over the cells [min-max], deg; stuck legs: worst joint over {STUCK_DEG:g} deg in the "
             f"last trial, summed over the cells; robot s: babbling plus trials until a trial first falls "
             f"below {GOAL_DEG:g} deg (median; '-' (reached/cells) when not every cell gets there)"]
    for block, members in _blocks(by, table).items():
        if block:
            lines += ["", ", ".join(f"{a} {v}" for a, v in zip(by[1:], block, strict=True))]
        head = [by[0], "cells", "failed", *(f"trial {k}" for k in shown), late, "stuck legs",
                f"robot s to < {GOAL_DEG:g} deg"]
        lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in members:
            stats = [_spread_text(r[f"trial{k}"]) for k in shown] + [_spread_text(r["late"])]
            goal = f"{r['goal_s']:.0f}" if math.isfinite(r["goal_s"]) else f"- ({r['goal_reached']}/{r['cells']})"
            lines.append(f"| {r[by[0]]} | {r['cells']} | {r['failed']} | " + " | ".join(stats)
                         + f" | {r['stuck_legs']} | {goal} |")
    return "\n".join(lines)


def _spread_text(s: Sequence[float]) -> str:
    return f"{s[0]:.2f} [{s[1]:.2f}-{s[2]:.2f}]" if math.isfinite(s[0]) else "-"


def write_ablation_csv(table: Sequence[Mapping[str, Any]], by: Sequence[str], path: Path) -> None:
    """The ablation table as CSV: median, min and max of each trial column."""
    columns = [f"trial{k}" for k in ABLATION_TRIALS] + ["late"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*by, "cells", "failed", *(f"{c}_{s}_deg" for c in columns for s in ("median", "min", "max")),
                    "stuck_legs", "robot_s_to_goal", "cells_reaching_goal"])
        for r in table:
            w.writerow([*(r[a] for a in by), r["cells"], r["failed"], *(v for c in columns for v in r[c]),
                        r["stuck_legs"], r["goal_s"], r["goal_reached"]])


def ablation_boxplot(rows: Sequence[Mapping[str, Any]], by: Sequence[str], labels: Labels, path: Path) -> None:
    """Box plots of the median of the late trials per value of the first axis, a panel per block."""
    plt = _pyplot()
    groups = _groups([r for r in rows if r["status"] == "ok" and r.get("rmse_deg")], by, labels)
    blocks: dict[tuple[str, ...], dict[str, list[float]]] = {}
    for value, group in groups.items():
        blocks.setdefault(value[1:], {})[value[0]] = [_late(r["rmse_deg"]) for r in group]
    n_rows = max((len(b) for b in blocks.values()), default=1)
    fig, axes = plt.subplots(max(1, len(blocks)), 1, figsize=(max(6.0, 0.5 * n_rows + 2), 3.2 * max(1, len(blocks))),
                             squeeze=False)
    for ax, (block, data) in zip(axes[:, 0], blocks.items(), strict=False):
        ax.boxplot(list(data.values()))
        ax.set_xticks(range(1, len(data) + 1), list(data), rotation=60, ha="right", fontsize=7)
        _log_axis(ax)
        ax.set_ylabel("median RMSE, late trials (deg)")
        ax.set_title(", ".join(f"{a} {v}" for a, v in zip(by[1:], block, strict=True)) or f"by {by[0]}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _curves(group: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """Cells x trials RMSE (deg), NaN-padded; failed cells left out."""
    ok = [r["rmse_deg"] for r in group if r["status"] == "ok" and r.get("rmse_deg")]
    n = max((len(c) for c in ok), default=0)
    out = np.full((len(ok), n), np.nan)
    for i, c in enumerate(ok):
        out[i, : len(c)] = c
    return out


def boxplot(rows: Sequence[Mapping[str, Any]], by: Sequence[str], path: Path, labels: Labels | None = None) -> None:
    """Box plots of the RMSE per trial, one box per value of the ``by`` axes side by side."""
    plt = _pyplot()
    groups = _groups(rows, by, labels or Labels(None))
    curves = {v: _curves(g) for v, g in groups.items()}
    trials = max((c.shape[1] for c in curves.values()), default=0)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * trials * len(groups) + 2), 4.5))
    width = 0.8 / max(1, len(groups))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (value, c) in enumerate(curves.items()):
        data = [c[np.isfinite(c[:, k]), k] for k in range(c.shape[1])]
        pos = [k + 1 - 0.4 + width * (i + 0.5) for k in range(len(data))]
        keep = [(p, d) for p, d in zip(pos, data, strict=True) if len(d)]
        if not keep:
            continue
        color = colors[i % len(colors)]
        ax.boxplot([d for _, d in keep], positions=[p for p, _ in keep], widths=width * 0.9, patch_artist=True,
                   boxprops={"facecolor": color, "alpha": 0.5}, medianprops={"color": "black"},
                   flierprops={"markersize": 3})
        ax.plot([], [], color=color, lw=6, alpha=0.5, label=_legend(by, value))
    ax.set_xticks(range(1, trials + 1), [str(k) for k in range(1, trials + 1)])
    ax.set_xlim(0.5, trials + 0.5)
    ax.set_xlabel("trial")
    ax.set_ylabel("RMSE, mean over the joints (deg)")
    _log_axis(ax)
    ax.set_title(f"RMSE per trial by {', '.join(by)}")
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def learning_curve(rows: Sequence[Mapping[str, Any]], by: Sequence[str], path: Path,
                   labels: Labels | None = None) -> None:
    """Median RMSE per trial for each value of the ``by`` axes, quartile and min-max bands over its cells."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    trials = 1
    for value, group in _groups(rows, by, labels or Labels(None)).items():
        c = _curves(group)
        if not c.size:
            continue
        k = np.arange(1, c.shape[1] + 1)
        trials = max(trials, c.shape[1])
        with np.errstate(all="ignore"):
            lo, q1, med, q3, hi = np.nanpercentile(c, [0, 25, 50, 75, 100], axis=0)
        (line,) = ax.plot(k, med, marker="o", ms=3, label=f"{_legend(by, value)} ({len(c)} cells)")
        ax.fill_between(k, q1, q3, color=line.get_color(), alpha=0.3, lw=0)
        ax.fill_between(k, lo, hi, color=line.get_color(), alpha=0.1, lw=0)
    ax.set_xticks(range(1, trials + 1))
    ax.set_xlim(0.5, trials + 0.5)
    ax.set_xlabel("trial")
    ax.set_ylabel("RMSE, mean over the joints (deg)")
    _log_axis(ax)
    ax.set_title("learning curves: median, quartiles and range over the cells")
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _by(by: str | Sequence[str]) -> tuple[str, ...]:
    return tuple(a.strip() for a in by.split(",")) if isinstance(by, str) else tuple(by)


def write_report(folder: str | Path, by: str | Sequence[str] | None = None, threshold_trial: int | None = None,
                 threshold_deg: float | None = None, table: str | None = None) -> str:
    """Write the report of the sweep in ``folder`` into ``folder/report``.

    Args:
        folder: the sweep's results folder.
        by: the axis to group by, ``AXIS,AXIS`` or a list of axes (default the SPEC's ``report.by``).
        threshold_trial, threshold_deg: the summary's threshold (default the SPEC's).
        table: ``summary`` or ``ablation`` (default the SPEC's ``report.table``).

    Returns:
        The Markdown of the chosen table.

    Raises:
        ReportError: if there are no results, or an axis of ``by`` is not one of the SPEC's.
    """
    folder = Path(folder)
    rows = list(latest_by_key(read_rows(folder / RESULTS_NAME)).values())
    if not rows:
        raise ReportError(f"no results in {folder / RESULTS_NAME}")
    axes = ["seed"]
    spec = None
    spec_path = folder / "spec.yaml"
    if spec_path.exists():
        try:
            spec = parse_spec(yaml.safe_load(spec_path.read_text()))
        except (SpecError, yaml.YAMLError) as exc:
            raise ReportError(f"{spec_path}: {exc}") from None
        axes = spec.axis_names()
        by = by or spec.report_by
        threshold_trial = threshold_trial or spec.threshold_trial
        threshold_deg = threshold_deg or spec.threshold_deg
        table = table or spec.report_table
    by = _by(by or "seed")
    labels = Labels(spec)
    for a in by:
        if a not in axes and not any(r.get(a) for r in rows) and (
                _over_groups(a) or not any(axis_value(r["settings"], a) is not None for r in rows)):
            raise ReportError(f"--by {a}: not an axis of this sweep; axes: {', '.join(axes)}")
    trials = max(len(r.get("rmse_deg") or [1]) for r in rows)
    trial = threshold_trial or trials
    deg = threshold_deg if threshold_deg is not None else 1.5
    if trial < 1 or deg <= 0:
        raise ReportError("the threshold needs a trial >= 1 and an RMSE > 0 deg")
    out = folder / "report"
    out.mkdir(exist_ok=True)
    summary = summary_rows(rows, by, trial, deg, labels)
    with (out / "summary.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, list(summary[0]))
        w.writeheader()
        w.writerows(summary)
    md = markdown(summary, by, trial, deg)
    (out / "summary.md").write_text(md + "\n")
    if table == "ablation":
        abl = ablation_rows(rows, by, labels)
        write_ablation_csv(abl, by, out / "ablation.csv")
        md = ablation_markdown(abl, by, trials)
        (out / "ablation.md").write_text(md + "\n")
        ablation_boxplot(rows, by, labels, out / "ablation.png")
    else:
        boxplot(rows, by, out / "rmse_boxplot.png", labels)
        learning_curve(rows, by, out / "learning_curve.png", labels)
    return md
