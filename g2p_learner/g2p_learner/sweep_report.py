"""The report of a sweep: a table grouped by one axis, box plots and learning curves.

Reads ``DIR/results.csv`` (the last row of each cell) and ``DIR/spec.yaml`` (the axes, and
the default grouping and threshold), and writes into ``DIR/report/``:

- ``summary.csv`` and ``summary.md``: per value of the axis, the cells, how many failed, the
  median and quartiles of the RMSE (deg, mean over the joints) at trial 1 and at the
  threshold's trial, and the share of the group's cells (failed ones count as not meeting it)
  whose RMSE at that trial is at most the threshold;
- ``rmse_boxplot.png``: box plots of the RMSE per trial, one box per value of the axis;
- ``learning_curve.png``: the median RMSE per trial for each value of the axis, with bands
  over its cells (its seeds, and any other axis): quartiles, and min to max lighter.
"""
from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from g2p_learner.sweep_results import RESULTS_NAME, latest_by_key, read_rows
from g2p_learner.sweep_spec import SpecError, axis_value, parse_spec, value_text


class ReportError(ValueError):
    """No results to report, or an axis that is not one."""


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


def _groups(rows: Sequence[Mapping[str, Any]], by: str) -> dict[str, list[Mapping[str, Any]]]:
    groups: dict[str, list[Mapping[str, Any]]] = {}
    order = sorted(rows, key=lambda r: _sort_key(axis_value(r["settings"], by)))
    for r in order:
        groups.setdefault(value_text(axis_value(r["settings"], by)), []).append(r)
    return groups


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


def summary_rows(rows: Sequence[Mapping[str, Any]], by: str, trial: int, deg: float) -> list[dict[str, Any]]:
    """One summary row per value of ``by``."""
    out = []
    for value, group in _groups(rows, by).items():
        first = [_trial_value(r, 1) for r in group]
        at = [_trial_value(r, trial) for r in group]
        m1, a1, b1 = _quartiles(first)
        mk, ak, bk = _quartiles(at)
        meets = sum(1 for v in at if np.isfinite(v) and v <= deg)
        out.append({by: value, "cells": len(group), "failed": sum(r["status"] != "ok" for r in group),
                    "trial1_median_deg": m1, "trial1_q1_deg": a1, "trial1_q3_deg": b1,
                    f"trial{trial}_median_deg": mk, f"trial{trial}_q1_deg": ak, f"trial{trial}_q3_deg": bk,
                    f"share_trial{trial}_le_{deg:g}_deg": meets / len(group)})
    return out


def markdown(table: Sequence[Mapping[str, Any]], by: str, trial: int, deg: float) -> str:
    """The summary as a Markdown table."""
    trials = [1] if trial == 1 else [1, trial]
    head = [by, "cells", "failed", *(f"trial {t} median [q1, q3] (deg)" for t in trials),
            f"trial {trial} <= {deg:g} deg"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        stats = [f"{r[f'trial{t}_median_deg']:.2f} [{r[f'trial{t}_q1_deg']:.2f}, {r[f'trial{t}_q3_deg']:.2f}]"
                 for t in trials]
        share = 100 * r[f"share_trial{trial}_le_{deg:g}_deg"]
        lines.append(f"| {r[by]} | {r['cells']} | {r['failed']} | " + " | ".join(stats) + f" | {share:.0f}% |")
    return "\n".join(lines)


def _curves(group: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """Cells x trials RMSE (deg), NaN-padded; failed cells left out."""
    ok = [r["rmse_deg"] for r in group if r["status"] == "ok" and r.get("rmse_deg")]
    n = max((len(c) for c in ok), default=0)
    out = np.full((len(ok), n), np.nan)
    for i, c in enumerate(ok):
        out[i, : len(c)] = c
    return out


def boxplot(rows: Sequence[Mapping[str, Any]], by: str, path: Path) -> None:
    """Box plots of the RMSE per trial, one box per value of ``by`` side by side."""
    plt = _pyplot()
    groups = _groups(rows, by)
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
        ax.plot([], [], color=color, lw=6, alpha=0.5, label=f"{by} = {value}")
    ax.set_xticks(range(1, trials + 1), [str(k) for k in range(1, trials + 1)])
    ax.set_xlim(0.5, trials + 0.5)
    ax.set_xlabel("trial")
    ax.set_ylabel("RMSE, mean over the joints (deg)")
    _log_axis(ax)
    ax.set_title(f"RMSE per trial by {by}")
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def learning_curve(rows: Sequence[Mapping[str, Any]], by: str, path: Path) -> None:
    """Median RMSE per trial for each value of ``by``, quartile and min-max bands over its cells."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    trials = 1
    for value, group in _groups(rows, by).items():
        c = _curves(group)
        if not c.size:
            continue
        k = np.arange(1, c.shape[1] + 1)
        trials = max(trials, c.shape[1])
        with np.errstate(all="ignore"):
            lo, q1, med, q3, hi = np.nanpercentile(c, [0, 25, 50, 75, 100], axis=0)
        (line,) = ax.plot(k, med, marker="o", ms=3, label=f"{by} = {value} ({len(c)} cells)")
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


def write_report(folder: str | Path, by: str | None = None, threshold_trial: int | None = None,
                 threshold_deg: float | None = None) -> str:
    """Write the report of the sweep in ``folder`` into ``folder/report``; returns the Markdown table.

    Raises:
        ReportError: if there are no results, or ``by`` is not an axis of the SPEC.
    """
    folder = Path(folder)
    rows = list(latest_by_key(read_rows(folder / RESULTS_NAME)).values())
    if not rows:
        raise ReportError(f"no results in {folder / RESULTS_NAME}")
    axes = ["seed"]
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
    by = by or "seed"
    if by not in axes and not any(axis_value(r["settings"], by) is not None for r in rows):
        raise ReportError(f"--by {by}: not an axis of this sweep; axes: {', '.join(axes)}")
    trial = threshold_trial or max(len(r.get("rmse_deg") or [1]) for r in rows)
    deg = threshold_deg if threshold_deg is not None else 1.5
    if trial < 1 or deg <= 0:
        raise ReportError("the threshold needs a trial >= 1 and an RMSE > 0 deg")
    out = folder / "report"
    out.mkdir(exist_ok=True)
    table = summary_rows(rows, by, trial, deg)
    with (out / "summary.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, list(table[0]))
        w.writeheader()
        w.writerows(table)
    md = markdown(table, by, trial, deg)
    (out / "summary.md").write_text(md + "\n")
    boxplot(rows, by, out / "rmse_boxplot.png")
    learning_curve(rows, by, out / "learning_curve.png")
    return md
