"""A sweep's results: ``DIR/results.csv``, one row per cell, appended as each cell ends.

CSV, not Parquet: a row is appended with one write and an fsync, so a crash or a kill loses
only the cells still running (a Parquet file cannot be appended to; it would be rewritten or
split into one file per cell), and it opens in any tool without pandas and pyarrow.

Each row holds the cell's settings twice: one column per setting (``plant.mass_scale``, ...),
for spreadsheets and ``pandas.read_csv``, and the whole of them as JSON (``settings``), which
is what the cell's key hashes. A named axis (``learner: {paper: ..., default: ...}``) adds a
column of the value's name (``learner``: ``paper``), written as the cell ran. Per-trial
results are JSON lists: ``rmse_deg`` (mean over the joints, trial 1 first),
``joint_rmse_deg`` (8 per trial, in the joint order fl_hip, fl_knee, ..., hr_knee),
``stuck_legs`` (the legs that needed a stuck-leg recovery in each trial), ``train_s``
(retraining after each trial).
"""
from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

RESULTS_NAME = "results.csv"
HEAD = ["key", "status", "error", "seed"]
TAIL = ["first_rmse_deg", "last_rmse_deg", "rmse_deg", "joint_rmse_deg", "stuck_legs", "train_s",
        "babble_loss", "babble_train_s", "sim_s", "wall_s", "commit", "host", "pid",
        "started_utc", "finished_utc", "settings"]
JSON_COLUMNS = ("rmse_deg", "joint_rmse_deg", "stuck_legs", "train_s", "settings")


def setting_columns(settings: Mapping[str, Any]) -> list[str]:
    """``GROUP.NAME`` of every setting of a cell (the curriculum's four and the explicit others)."""
    return [f"{g}.{n}" for g in ("curriculum", "plant", "task", "learner") for n in settings[g]]


def _cell_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(value, separators=(",", ":"))


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results file, JSON columns decoded; a torn last line (a kill mid-write) is left out."""
    p = Path(path)
    if not p.exists():
        return []
    text = p.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = []
    for row in csv.DictReader(io.StringIO(text)):
        try:
            for c in JSON_COLUMNS:
                row[c] = json.loads(row[c]) if row.get(c) else None
        except json.JSONDecodeError:
            continue  # a row cut short in the middle: as if not written
        rows.append(row)
    return rows


def latest_by_key(rows: Iterable[Mapping[str, Any]]) -> dict[str, Mapping[str, Any]]:
    """The last row of each key (a failed cell run again with ``--retry-failed`` has two)."""
    out: dict[str, Mapping[str, Any]] = {}
    for row in rows:
        out[row["key"]] = row
    return out


class ResultsFile:
    """``DIR/results.csv``, opened for appending with a header that holds ``setting_names``
    (the named axes' columns and the settings' ``GROUP.NAME``).

    A header without some of these columns (a changed SPEC with a new axis) is widened once,
    by writing the file anew beside the old one and renaming it over.
    """

    def __init__(self, folder: str | Path, setting_names: Iterable[str]) -> None:
        self.path = Path(folder) / RESULTS_NAME
        self.path.parent.mkdir(parents=True, exist_ok=True)
        old_header: list[str] = []
        if self.path.exists():
            with self.path.open(newline="") as f:
                old_header = next(csv.reader(f), [])
        middle = [c for c in old_header if c not in HEAD and c not in TAIL]
        middle += [c for c in setting_names if c not in middle]
        self.columns = HEAD + middle + TAIL
        if old_header != self.columns:
            self._rewrite(old_header)
        self._fh = self.path.open("a", newline="")

    def _rewrite(self, old_header: list[str]) -> None:
        rows = []
        if old_header:
            text = self.path.read_text()
            text = text[: text.rfind("\n") + 1]
            rows = list(csv.DictReader(io.StringIO(text)))
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, self.columns, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one row and make it durable before returning."""
        settings = row.get("settings") or {}
        flat = {f"{g}.{n}": v for g in ("curriculum", "plant", "task", "learner")
                for n, v in settings.get(g, {}).items()}
        values = {**flat, **row}
        buf = io.StringIO()
        csv.writer(buf).writerow([_cell_text(values.get(c)) for c in self.columns])
        self._fh.write(buf.getvalue())
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()
