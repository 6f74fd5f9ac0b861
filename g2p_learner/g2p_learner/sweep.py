"""Sweeps of in-process G2P curricula over seeds, plants, tasks and learner settings, on Ray.

    ros2 run g2p_learner sweep SPEC.yaml --out DIR [--address ADDR] [--workers N]
    ros2 run g2p_learner sweep --report DIR [--by AXIS[,AXIS]] [--table summary|ablation]
    python -m g2p_learner.sweep ...

SPEC (YAML, see :mod:`g2p_learner.sweep_spec` and docs/sweeps.md) names the axes; every cell
(a seed and one value of every axis) is one babble + refine curriculum without ROS, run as a
Ray task on one core. By default a local Ray with N worker cores (all cores if N is not
given) is started and stopped by the command; ``--address`` joins a running cluster
(``ray start --head`` / ``ray start --address``); ``--workers 0`` runs the cells one after
another in this process, without Ray.

Each cell's row is appended to ``DIR/results.csv`` as it ends (its learner log to
``DIR/logs/KEY.log``); running the command again skips the cells already there, and a changed
SPEC runs only its new cells. A cell that raises is recorded as failed with its error; a
worker process that dies is retried once, then its cell is recorded as failed. At the end
(or with ``--report``) the summary table and figures are written to ``DIR/report/``.

Exit status: 0 when every cell ran (failed cells included), 1 on a bad SPEC or arguments,
130 when stopped by Ctrl-C or SIGTERM (the rows written stay; run the command again to go on).
"""
from __future__ import annotations

import argparse
import collections
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

# One core per cell: the numeric libraries' thread pools are sized when they load, so this
# comes before numpy and torch are imported; Ray workers get the same (see start_ray), and a
# cell gives the same numbers in this process and on a worker.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
for _name in THREAD_VARS:
    os.environ.setdefault(_name, "1")

from g2p_learner.sweep_cell import run_cell  # noqa: E402
from g2p_learner.sweep_results import ResultsFile, latest_by_key, read_rows, setting_columns  # noqa: E402
from g2p_learner.sweep_spec import Cell, Spec, SpecError, cells, load_spec  # noqa: E402

SPEC_COPY = "spec.yaml"
OBJECT_STORE_BYTES = 128 * 1024 * 1024  # cells pass small dicts; the store's default is 30% of RAM


class StoppedError(Exception):
    """SIGTERM, handled like Ctrl-C."""


def commit_of(path: Path) -> str:
    """``git describe``-like id of the code that runs the cells: short hash, ``+dirty`` if changed."""
    where = path if path.is_dir() else path.parent
    try:
        head = subprocess.run(["git", "-C", str(where), "rev-parse", "--short=12", "HEAD"],
                              capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def _failed_row(cell: Cell, error: str) -> dict[str, Any]:
    return {"key": cell.key, "status": "failed", "error": error, "log": error}


class Progress:
    """A progress bar of the cells: done (failed among them), running, left, and the ETA."""

    def __init__(self, total: int, quiet: bool = False) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="cell", file=sys.stderr, dynamic_ncols=True, disable=quiet,
                        mininterval=0.5 if sys.stderr.isatty() else 10.0, smoothing=0.0)
        self.total, self.done, self.failed, self.running = total, 0, 0, 0
        self.interactive = sys.stderr.isatty()
        self._show()

    def _show(self) -> None:
        left = self.total - self.done - self.running
        self.bar.set_postfix_str(f"running {self.running}, left {left}, failed {self.failed}", refresh=False)
        self.tick()

    def tick(self) -> None:
        """Redraw (elapsed time, ETA) on a terminal; in a log file only each finished cell adds a line."""
        if self.interactive:
            self.bar.refresh()

    def set_running(self, n: int) -> None:
        if n != self.running:
            self.running = n
            self._show()

    def cell_done(self, failed: bool, line: str) -> None:
        self.done += 1
        self.running = max(0, self.running - 1)
        self.failed += failed
        self.bar.write(line, file=sys.stderr)
        self.bar.update(1)
        self._show()

    def close(self) -> None:
        self.bar.close()


def _describe(cell: Cell, row: dict[str, Any], names: Sequence[str]) -> str:
    label = cell.label(names)
    if row["status"] != "ok":
        return f"cell {cell.key} {label}: FAILED: {row['error'].splitlines()[0] if row['error'] else ''}"
    rm = row["rmse_deg"]
    return (f"cell {cell.key} {label}: trial 1 {rm[0]:.2f} deg, trial {len(rm)} {rm[-1]:.2f} deg, "
            f"{row.get('wall_s', 0):.1f} s")


def run_local(todo: Sequence[Cell], on_row: Callable[[Cell, dict], None], progress: Progress) -> None:
    """Run the cells one after another in this process."""
    for cell in todo:
        progress.set_running(1)
        row = run_cell(cell.key, cell.settings)
        progress.set_running(0)
        on_row(cell, row)


def start_ray(workers: int | None, address: str | None) -> float:
    """Start a local Ray with ``workers`` cores (or join ``address``); returns the seconds it took."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    t0 = time.perf_counter()
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING,
             "runtime_env": {"env_vars": {n: os.environ[n] for n in THREAD_VARS}}}
    if address:
        ray.init(address=address, **quiet)
    else:
        ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False,
                 object_store_memory=OBJECT_STORE_BYTES, **quiet)
    return time.perf_counter() - t0


def run_ray(todo: Sequence[Cell], on_row: Callable[[Cell, dict], None], progress: Progress,
            slots: int | None) -> None:
    """Run the cells as Ray tasks on the running Ray, at most ``slots`` at a time (all CPUs if None).

    Only as many tasks as there are slots are handed to Ray, so "running" is what runs.
    """
    import ray
    from ray.exceptions import RayError

    task = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=False)(run_cell)
    slots = slots or max(1, int(ray.cluster_resources().get("CPU", 1)))
    queue = collections.deque(todo)
    inflight: dict[Any, Cell] = {}
    while queue or inflight:
        while queue and len(inflight) < slots:
            c = queue.popleft()
            inflight[task.remote(c.key, c.settings)] = c
        progress.set_running(len(inflight))
        done, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
        for ref in done:
            cell = inflight.pop(ref)
            try:
                row = ray.get(ref)
            except RayError as exc:  # the worker died on both tries (or the cluster lost the task)
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                row = _failed_row(cell, f"{type(exc).__name__} (worker lost, after one retry): {first}")
            on_row(cell, row)
        progress.tick()


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("spec", nargs="?", help="the SPEC file (YAML)")
    p.add_argument("--out", help="results folder (created; a second run with the same folder goes on)")
    p.add_argument("--address", default=None,
                   help="join this Ray cluster (e.g. HEAD_IP:6379, or auto) instead of starting a local Ray")
    p.add_argument("--workers", type=int, default=None,
                   help="cells at a time (local Ray: its cores; default all cores, or the cluster's CPUs); "
                        "0 runs the cells in this process without Ray")
    p.add_argument("--retry-failed", action="store_true", help="run again the cells recorded as failed")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--report", metavar="DIR", help="only write the report of the results in DIR")
    p.add_argument("--by", help="axis the report groups by, or AXIS,AXIS (default: the SPEC's report.by)")
    p.add_argument("--table", choices=("summary", "ablation"),
                   help="the report's table (default: the SPEC's report.table)")
    p.add_argument("--threshold-trial", type=int, help="trial the report's threshold looks at")
    p.add_argument("--threshold-deg", type=float, help="RMSE (deg) a cell must meet at that trial")
    p.add_argument("--quiet", action="store_true", help="no progress bar (the per-cell lines stay)")
    args = p.parse_args(argv)
    if args.report is None:
        if not args.spec or not args.out:
            p.error("give SPEC.yaml and --out DIR (or --report DIR)")
        if args.workers is not None and args.workers < 0:
            p.error(f"--workers must be >= 0, got {args.workers}")
        if args.workers == 0 and args.address:
            p.error("--workers 0 runs without Ray; drop --address")
    return args


def _report(folder: str, args: argparse.Namespace) -> int:
    from g2p_learner.sweep_report import ReportError, write_report

    try:
        table = write_report(folder, by=args.by, threshold_trial=args.threshold_trial,
                             threshold_deg=args.threshold_deg, table=args.table)
    except ReportError as exc:
        print(f"sweep --report: {exc}", file=sys.stderr)
        return 1
    print(table)
    return 0


def run_sweep(spec: Spec, spec_text: str, out: Path, workers: int | None, address: str | None,
              retry_failed: bool = False, quiet: bool = False) -> dict[str, Any]:
    """Run the cells of ``spec`` not yet in ``out``; returns counts and timings.

    Raises:
        KeyboardInterrupt, StoppedError: when interrupted (rows written so far stay).
    """
    out.mkdir(parents=True, exist_ok=True)
    (out / SPEC_COPY).write_text(spec_text)
    all_cells = cells(spec)
    have = latest_by_key(read_rows(out / "results.csv"))
    keep = {"ok"} if retry_failed else {"ok", "failed"}
    todo = [c for c in all_cells if have.get(c.key, {}).get("status") not in keep]
    names = spec.axis_names()
    print(f"sweep: {len(all_cells)} cells, {len(all_cells) - len(todo)} already in {out}, {len(todo)} to run",
          file=sys.stderr)
    columns = list(spec.names)  # the named axes' columns
    for c in all_cells:
        columns += [n for n in setting_columns(c.settings) if n not in columns]
    results = ResultsFile(out, columns)
    commit = commit_of(Path(__file__).resolve())
    (out / "logs").mkdir(exist_ok=True)
    counts = {"cells": len(all_cells), "ran": 0, "failed": 0, "startup_s": 0.0}

    def on_row(cell: Cell, row: dict[str, Any]) -> None:
        rm = row.get("rmse_deg") or []
        full = {**cell.names, **row, "seed": cell.settings["seed"], "settings": cell.settings, "commit": commit,
                "first_rmse_deg": rm[0] if rm else None, "last_rmse_deg": rm[-1] if rm else None}
        results.append(full)
        (out / "logs" / f"{cell.key}.log").write_text((row.get("log") or "") + "\n")
        counts["ran"] += 1
        counts["failed"] += row["status"] != "ok"
        progress.cell_done(row["status"] != "ok", _describe(cell, row, names))

    t0 = time.perf_counter()
    progress = Progress(len(todo), quiet)
    try:
        if todo and workers == 0:
            run_local(todo, on_row, progress)
        elif todo:
            import ray

            counts["startup_s"] = start_ray(workers, address)
            try:
                run_ray(todo, on_row, progress, workers)
            finally:
                ray.shutdown()
    finally:
        progress.close()
        results.close()
    counts["wall_s"] = time.perf_counter() - t0
    return counts


def main(argv: Sequence[str] | None = None) -> int:
    """Run a sweep (or write the report of one); see the module's docstring."""
    args = _parse(argv)
    if args.report is not None:
        return _report(args.report, args)
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        print(f"sweep: bad SPEC {args.spec}: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out)

    def on_term(signum, frame):
        raise StoppedError()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        counts = run_sweep(spec, Path(args.spec).read_text(), out, args.workers, args.address,
                           args.retry_failed, args.quiet)
    except (KeyboardInterrupt, StoppedError):
        print(f"sweep: stopped; the rows written are in {out / 'results.csv'}; run the same command to go on",
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    ray_note = f", Ray start {counts['startup_s']:.1f} s" if counts["startup_s"] else ""
    print(f"sweep: ran {counts['ran']} cells ({counts['failed']} failed) of {counts['cells']} "
          f"in {counts['wall_s']:.1f} s{ray_note}", file=sys.stderr)
    if not args.no_report:
        return _report(str(out), args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
