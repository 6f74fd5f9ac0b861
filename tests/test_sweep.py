"""Sweeps on Ray: the smoke SPEC's rows and report, a rerun that skips done cells, resuming
after a kill with a changed SPEC whose new cells partly fail, a worker killed (retried once,
then its cell failed), the same numbers without Ray, and SPECs refused before anything runs.

Every sweep here is a real ``python -m g2p_learner.sweep`` process with a real local Ray
(started and stopped by the command) running real in-process curricula (MuJoCo + learner).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import REPO, wait_for

from g2p_learner.sweep_results import ResultsFile, read_rows
from g2p_learner.sweep_spec import SpecError, cells, load_spec, parse_spec

SMOKE = REPO / "config" / "sweep_smoke.yaml"
SWEEP = [sys.executable, "-m", "g2p_learner.sweep"]
SWEEP_TIMEOUT_S = 1200.0  # generous: a loaded 2-core machine runs a cell several times slower

pytestmark = pytest.mark.slow


def _run(args: list[str], timeout_s: float = SWEEP_TIMEOUT_S) -> subprocess.CompletedProcess:
    """Run a sweep command in its own process group; whatever it leaves behind is killed."""
    proc = subprocess.Popen([*SWEEP, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True, cwd=REPO)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _spec_file(tmp_path: Path, name: str, changes: dict) -> Path:
    raw = yaml.safe_load(SMOKE.read_text())
    raw.update(changes)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """The smoke SPEC run once on local Ray with 2 workers, shared by the tests that read it."""
    out = tmp_path_factory.mktemp("sweep") / "smoke"
    result = _run([SMOKE, "--out", out, "--workers", "2", "--quiet"])
    assert result.returncode == 0, result.stdout + result.stderr
    return out, result


def test_smoke_rows(smoke):
    out, result = smoke
    rows = read_rows(out / "results.csv")
    expected = {c.key: c for c in cells(load_spec(SMOKE))}
    assert len(expected) == 4
    assert sorted(r["key"] for r in rows) == sorted(expected)
    for r in rows:
        assert r["status"] == "ok", r["error"]
        settings = expected[r["key"]].settings
        assert r["settings"] == settings
        assert int(r["seed"]) == settings["seed"]
        assert float(r["plant.mass_scale"]) == settings["plant"]["mass_scale"]
        assert float(r["curriculum.babble_s"]) == 10.0 and int(r["curriculum.trials"]) == 1
        assert len(r["rmse_deg"]) == 1 and len(r["joint_rmse_deg"]) == 1 and len(r["joint_rmse_deg"][0]) == 8
        assert r["rmse_deg"][0] == pytest.approx(sum(r["joint_rmse_deg"][0]) / 8, abs=1e-5)
        assert 0.0 < r["rmse_deg"][0] < 90.0
        assert all(leg in ("fl", "fr", "hl", "hr") for leg in r["stuck_legs"][0])
        assert float(r["wall_s"]) > 0.0 and float(r["babble_train_s"]) > 0.0 and r["commit"]
        assert (out / "logs" / f"{r['key']}.log").read_text().strip()
    # Two seeds give two different curricula.
    by_seed = {r["settings"]["seed"]: r["rmse_deg"][0] for r in rows if r["settings"]["plant"]["mass_scale"] == 1.0}
    assert by_seed[1] != by_seed[2]
    assert "ran 4 cells (0 failed) of 4" in result.stderr and "Ray start" in result.stderr


def test_smoke_report(smoke):
    out, result = smoke
    for name in ("summary.csv", "summary.md", "rmse_boxplot.png", "learning_curve.png"):
        assert (out / "report" / name).stat().st_size > 0, name
    table = (out / "report" / "summary.md").read_text()
    assert "| plant.mass_scale |" in table and "trial 1 <= 45 deg" in table
    assert "\n| 1 | 2 | 0 |" in table and "\n| 1.3 | 2 | 0 |" in table
    assert table.strip() in result.stdout
    by_seed = _run(["--report", out, "--by", "seed", "--threshold-deg", "0.001"], timeout_s=600)
    assert by_seed.returncode == 0, by_seed.stderr
    assert "\n| 1 | 2 | 0 |" in by_seed.stdout and "| 0% |" in by_seed.stdout
    bad = _run(["--report", out, "--by", "plant.damping_scale"], timeout_s=600)
    assert bad.returncode == 1 and "not an axis" in bad.stderr


def test_rerun_skips_done_cells(smoke):
    out, _ = smoke
    before = (out / "results.csv").read_bytes()
    again = _run([SMOKE, "--out", out, "--workers", "2", "--quiet", "--no-report"])
    assert again.returncode == 0, again.stderr
    assert "4 already in" in again.stderr and "0 to run" in again.stderr
    assert "Ray start" not in again.stderr  # nothing to run: no Ray started
    assert (out / "results.csv").read_bytes() == before


def test_workers0_same_numbers_as_ray(smoke, tmp_path):
    out, _ = smoke
    one = _spec_file(tmp_path, "one.yaml", {"seeds": [2], "axes": {"plant.mass_scale": [1.3]}})
    local = _run([one, "--out", tmp_path / "local", "--workers", "0", "--quiet", "--no-report"])
    assert local.returncode == 0, local.stderr
    (row,) = read_rows(tmp_path / "local" / "results.csv")
    ray_rows = {r["key"]: r for r in read_rows(out / "results.csv")}
    assert row["key"] in ray_rows, "the same settings give the same cell key"
    twin = ray_rows[row["key"]]
    for column in ("rmse_deg", "joint_rmse_deg", "stuck_legs", "babble_loss", "sim_s"):
        assert row[column] == twin[column], column
    assert row["pid"] != twin["pid"]


def test_resume_after_kill_with_failing_new_cells(procs, tmp_path):
    out = tmp_path / "out"
    first = procs.start([*SWEEP, str(SMOKE), "--out", str(out), "--workers", "1", "--quiet", "--no-report"],
                        name="sweep-killed", cwd=REPO)
    wait_for(lambda: len(read_rows(out / "results.csv")) >= 1 or first.poll() is not None, SWEEP_TIMEOUT_S,
             "the first row")
    os.kill(first.pid, signal.SIGKILL)
    first.wait(10)
    (done,) = read_rows(out / "results.csv")
    assert done["status"] == "ok"
    line_before = (out / "results.csv").read_text().splitlines()[1]

    # The same SPEC plus a plant the simulation refuses (mass_scale beyond its range): 2 new cells fail.
    changed = _spec_file(tmp_path, "changed.yaml", {"axes": {"plant.mass_scale": [1.0, 1.3, 20.0]}})
    second = procs.start([*SWEEP, str(changed), "--out", str(out), "--workers", "2", "--quiet", "--no-report"],
                         name="sweep-resumed", cwd=REPO)
    assert second.wait(SWEEP_TIMEOUT_S) == 0, procs.output(second)
    log = procs.output(second)
    assert "6 cells, 1 already in" in log and "5 to run" in log
    rows = read_rows(out / "results.csv")
    assert len(rows) == 6 and len({r["key"] for r in rows}) == 6, "no cell ran twice"
    assert (out / "results.csv").read_text().splitlines()[1] == line_before
    failed = [r for r in rows if r["status"] == "failed"]
    assert sorted(r["settings"]["seed"] for r in failed) == [1, 2]
    for r in failed:
        assert r["settings"]["plant"]["mass_scale"] == 20.0
        assert "mass_scale" in r["error"], r["error"]
        assert not r["rmse_deg"]
    assert all(r["status"] == "ok" and r["rmse_deg"] for r in rows if r not in failed)
    assert "ran 5 cells (2 failed) of 6" in log


def _cell_workers(session_pid: int) -> set[int]:
    """Ray worker processes of a sweep (same session) that are running a cell."""
    out = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.getsid(int(entry)) != session_pid:
                    continue
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(b"ray::run_cell"):
                out.add(int(entry))
    return out


def test_dead_worker_retried_once_then_cell_failed(procs, tmp_path):
    spec = _spec_file(tmp_path, "two.yaml", {"seeds": [1, 2], "axes": {"plant.mass_scale": [1.0]}})
    out = tmp_path / "out"
    sweep = procs.start([*SWEEP, str(spec), "--out", str(out), "--workers", "1", "--quiet", "--no-report"],
                        name="sweep-workers-killed", cwd=REPO)
    killed: set[int] = set()

    def kill_next_worker() -> None:
        (pid,) = wait_for(lambda: _cell_workers(sweep.pid) - killed or sweep.poll() is not None,
                          SWEEP_TIMEOUT_S, "a worker running a cell")
        killed.add(pid)
        os.kill(pid, signal.SIGKILL)

    kill_next_worker()  # seed 1's first try: Ray retries it on another worker, which finishes it
    wait_for(lambda: read_rows(out / "results.csv") or sweep.poll() is not None, SWEEP_TIMEOUT_S, "seed 1's row")
    kill_next_worker()  # seed 2, first try
    kill_next_worker()  # and its retry: the cell is recorded as failed
    assert sweep.wait(SWEEP_TIMEOUT_S) == 0, procs.output(sweep)
    rows = {r["settings"]["seed"]: r for r in read_rows(out / "results.csv")}
    assert rows[1]["status"] == "ok" and rows[1]["rmse_deg"]
    assert rows[2]["status"] == "failed" and "after one retry" in rows[2]["error"], rows[2]["error"]
    assert "ran 2 cells (1 failed) of 2" in procs.output(sweep)


@pytest.mark.parametrize(("changes", "field"), [
    ({"seedz": [1]}, "seedz"),
    ({"seeds": []}, "seeds"),
    ({"seeds": {"start": 1}}, "seeds"),
    ({"plant": {"mass_scle": 1.2}}, "plant.mass_scle"),
    ({"plant": {"seed": 3}}, "plant.seed"),
    ({"plant": {"mass_scale": "heavy"}}, "plant.mass_scale"),
    ({"task": {"kind": "gallop"}}, "task.kind"),
    ({"task": {"period": 2.0}}, "task.period"),
    ({"learner": {"hiddn": 64}}, "hiddn"),
    ({"learner": {"hidden": "many"}}, "learner"),
    ({"learner": {"preset": "fastest"}}, "learner.preset"),
    ({"curriculum": {"trials": 0, "babble_s": 10}}, "curriculum.trials"),
    ({"curriculum": {"babble": 10}}, "curriculum.babble"),
    ({"axes": {"plant.mass_scale": 1.2}}, "axes.plant.mass_scale"),
    ({"axes": {"plant.friction": [1.0, 2.0]}}, "axes.plant.friction"),
    ({"axes": {"body.mass_scale": [1.0]}}, "axes.body.mass_scale"),
    ({"axes": {"plant.mass_scale": {"uniform": [0.5, 2.0]}}}, "axes.plant.mass_scale"),
    ({"sampling": "sobol"}, "sampling"),
    ({"report": {"by": "learner.hidden"}}, "report.by"),
])
def test_bad_spec_refused_naming_the_field(changes, field):
    raw = yaml.safe_load(SMOKE.read_text())
    raw.update(changes)
    with pytest.raises(SpecError) as err:
        parse_spec(raw)
    assert field in str(err.value)


def test_bad_spec_refused_before_anything_runs(tmp_path):
    bad = _spec_file(tmp_path, "bad.yaml", {"axes": {"plant.mass_scale": [1.0], "learner.ensembel": [3, 5]}})
    result = _run([bad, "--out", tmp_path / "out", "--workers", "2"], timeout_s=600)
    assert result.returncode == 1
    assert "axes.learner.ensembel" in result.stderr
    assert not (tmp_path / "out").exists()
    assert "Ray" not in result.stderr


def test_random_sampling_is_repeatable_and_crossed_with_seeds():
    raw = yaml.safe_load(SMOKE.read_text())
    raw.update(sampling={"random": 3, "seed": 7}, seeds={"start": 1, "stop": 4},
               axes={"plant.mass_scale": {"uniform": [0.8, 1.5]}, "learner.ensemble": [3, 5]})
    a, b = cells(parse_spec(raw)), cells(parse_spec(raw))
    assert [c.key for c in a] == [c.key for c in b] and len(a) == 9
    masses = {c.settings["plant"]["mass_scale"] for c in a}
    assert len(masses) == 3 and all(0.8 <= m <= 1.5 for m in masses)
    for m in masses:
        assert sorted(c.settings["seed"] for c in a if c.settings["plant"]["mass_scale"] == m) == [1, 2, 3]
    raw["sampling"]["seed"] = 8
    assert {c.key for c in cells(parse_spec(raw))} != {c.key for c in a}


def test_results_file_drops_a_torn_row_and_widens_its_header(tmp_path):
    settings = {"seed": 1, "curriculum": {"babble_s": 10.0}, "plant": {"mass_scale": 1.0}, "task": {}, "learner": {}}
    f = ResultsFile(tmp_path, ["curriculum.babble_s", "plant.mass_scale"])
    f.append({"key": "a", "status": "ok", "rmse_deg": [1.0], "settings": settings})
    f.close()
    with (tmp_path / "results.csv").open("a") as fh:
        fh.write("b,ok,,1,10.0,1.0,2.0,[2.0")  # a kill in the middle of a row
    assert [r["key"] for r in read_rows(tmp_path / "results.csv")] == ["a"]
    f = ResultsFile(tmp_path, ["curriculum.babble_s", "learner.ensemble"])
    f.append({"key": "c", "status": "failed", "error": "ValueError: x",
              "settings": {**settings, "learner": {"ensemble": 3}}})
    f.close()
    rows = read_rows(tmp_path / "results.csv")
    assert [r["key"] for r in rows] == ["a", "c"]
    assert rows[0]["plant.mass_scale"] == "1.0" and rows[1]["learner.ensemble"] == "3"
