"""Sweeps on Ray: the same cells with 2 workers against 1, Ray's start-up and memory, cost per cell.

Runs ``python -m g2p_learner.sweep`` twice in one go on one SPEC of ``--cells`` cells (seeds
1..N on the default plant; smoke-sized curricula unless told otherwise), once with
``--workers 1`` and once with ``--workers 2``, each into a fresh folder, and prints:

- the wall time of each run's cells (from the command's own line) and the speed-up, 1 worker's
  time over 2 workers' (the goal on 2 cores: at least 1.8x);
- Ray's start-up time (``ray.init`` of a local Ray) in each run;
- the resident memory (VmRSS) of each Ray worker process running a cell, at its largest, and
  of Ray's own processes (GCS, raylet, agents, monitors) together, sampled every 0.5 s;
- the cost of one cell (mean of the cells' own wall time with 1 worker) and, from it, what
  ``--estimate-cells`` cells take on ``--estimate-cores`` cores, on paper.

    python bench/bench_sweep.py                       # 8 cells of 10 s babbling + 1 trial of 4 s
    python bench/bench_sweep.py --cells 8 --babble-s 60 --trials 5 --trial-s 20

The numbers are only as quiet as the machine: run it with nothing else running.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
# Ray's own processes; idle workers (``ray::IDLE``, which keep what a cell imported) are left out.
RAY_OWN = ("gcs_server", "raylet", "dashboard", "log_monitor", "monitor.py", "ray::DashboardAgent",
           "ray::RuntimeEnvAgent")


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cells", type=int, default=8)
    p.add_argument("--babble-s", type=float, default=10.0)
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--trial-s", type=float, default=4.0)
    p.add_argument("--estimate-cells", type=int, default=1000)
    p.add_argument("--estimate-cores", type=int, default=64)
    return p.parse_args()


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _descendants(root: int) -> list[int]:
    """Processes under ``root``, and those in its session (Ray workers start their own groups)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        pid = int(entry)
        try:
            if pid != root and os.getsid(pid) == os.getsid(root):
                out.append(pid)
        except OSError:
            continue
    return out


class MemorySampler(threading.Thread):
    """Samples the RSS of the cell workers and of Ray's own processes of one sweep run."""

    def __init__(self, root: int, period_s: float = 0.5) -> None:
        super().__init__(daemon=True)
        self.root, self.period_s = root, period_s
        self.worker_mb: dict[int, float] = {}
        self.ray_mb = 0.0
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            ray_total = 0.0
            for pid in _descendants(self.root):
                cmd = _cmdline(pid)
                if cmd.startswith("ray::run_cell"):
                    self.worker_mb[pid] = max(self.worker_mb.get(pid, 0.0), _rss_mb(pid))
                elif any(k in cmd for k in RAY_OWN):
                    ray_total += _rss_mb(pid)
            self.ray_mb = max(self.ray_mb, ray_total)
            self.stop.wait(self.period_s)


def run(spec: Path, out: Path, workers: int) -> dict:
    cmd = [sys.executable, "-m", "g2p_learner.sweep", str(spec), "--out", str(out), "--workers", str(workers),
           "--quiet", "--no-report"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            cwd=REPO)
    sampler = MemorySampler(proc.pid)
    sampler.start()
    _, err = proc.communicate()
    sampler.stop.set()
    sampler.join()
    total_s = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"sweep with --workers {workers} failed ({proc.returncode}):\n{err}")
    m = re.search(r"ran (\d+) cells \((\d+) failed\) of \d+ in ([\d.]+) s, Ray start ([\d.]+) s", err)
    if not m or m.group(2) != "0":
        sys.exit(f"unexpected output of the sweep with --workers {workers}:\n{err}")
    from g2p_learner.sweep_results import read_rows

    rows = read_rows(out / "results.csv")
    return {"cells_s": float(m.group(3)), "ray_start_s": float(m.group(4)), "total_s": total_s,
            "cell_wall_s": [float(r["wall_s"]) for r in rows], "rows": rows,
            "worker_mb": sorted(sampler.worker_mb.values()), "ray_mb": sampler.ray_mb}


def main() -> int:
    args = _parse()
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        spec = Path(tmp) / "spec.yaml"
        spec.write_text(yaml.safe_dump({
            "name": "bench", "seeds": {"start": 1, "stop": args.cells + 1},
            "curriculum": {"babble_s": args.babble_s, "trials": args.trials, "trial_s": args.trial_s},
            "task": {"kind": "trot"}}))
        print(f"{args.cells} cells of {args.babble_s:g} s babbling + {args.trials} trial(s) of {args.trial_s:g} s, "
              f"{os.cpu_count()} cores, load average before: {os.getloadavg()[0]:.2f}")
        one = run(spec, Path(tmp) / "w1", 1)
        two = run(spec, Path(tmp) / "w2", 2)
    same = all(a["rmse_deg"] == b["rmse_deg"] for a, b in
               zip(sorted(one["rows"], key=lambda r: r["key"]), sorted(two["rows"], key=lambda r: r["key"]),
                   strict=True))
    for name, r in (("1 worker ", one), ("2 workers", two)):
        print(f"{name}: cells {r['cells_s']:.1f} s (whole command {r['total_s']:.1f} s), Ray start "
              f"{r['ray_start_s']:.1f} s, cell wall mean {statistics.mean(r['cell_wall_s']):.1f} s, "
              f"worker RSS max {max(r['worker_mb'], default=0):.0f} MB ({len(r['worker_mb'])} workers), "
              f"Ray's own processes {r['ray_mb']:.0f} MB")
    ratio = one["cells_s"] / two["cells_s"]
    print(f"speed-up 2 workers / 1 worker: {ratio:.2f}x (goal >= 1.8x); same RMSE in both runs: {same}")
    cost = statistics.mean(one["cell_wall_s"])
    n, cores = args.estimate_cells, args.estimate_cores
    waves = -(-n // cores)
    print(f"on paper: {n} such cells on {cores} cores: {waves} waves x {cost:.1f} s = {waves * cost / 60:.1f} min "
          f"(+ Ray start {one['ray_start_s']:.0f} s), {n * cost / 3600:.2f} core-hours")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
