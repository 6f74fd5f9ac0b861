"""The ablation as a sweep: named axis values (parsed, refused when bad, in the rows and the
report, renamed without running again), config/sweep_ablation.yaml against presets.py, the
ablation table's numbers from hand-built rows, and a tiny ablation through bench/bench_ablation.py
in-process (``--workers 0``, no Ray).
"""
from __future__ import annotations

import math
import re
import subprocess
import sys

import pytest
import yaml
from conftest import REPO

from g2p_learner.presets import COMPONENTS, default_in_preset, with_component
from g2p_learner.sweep_report import Labels, ablation_markdown, ablation_rows
from g2p_learner.sweep_results import read_rows
from g2p_learner.sweep_spec import SpecError, cell_key, cells, load_spec, parse_spec

SMOKE = REPO / "config" / "sweep_smoke.yaml"
ABLATION = REPO / "config" / "sweep_ablation.yaml"
BENCH = REPO / "bench" / "bench_ablation.py"
RUN_TIMEOUT_S = 600.0  # two cells of 5 s babbling on a loaded 2-core machine

# The conditions the ablation is documented to run (bench/bench_ablation.py, docs/sweeps.md).
CONDITIONS = {
    "plant": {},
    "heavy": {"plant": {"mass_scale": 1.3, "friction_scale": 1.5}},
    "delayed": {"plant": {"command_delay_s": 0.013}},
    "orbit": {"task": {"kind": "orbit"}},
    "babble60": {"curriculum": {"babble_s": 60}},
}


def _smoke(**changes) -> dict:
    """The smoke SPEC with some fields changed (without its report, grouped by an axis, if the axes change)."""
    raw = yaml.safe_load(SMOKE.read_text())
    if "axes" in changes:
        raw.pop("report")
    raw.update(changes)
    return raw


def test_named_values_give_names_not_keys():
    named = _smoke(axes={"learner": {"paper": {"preset": "paper"}, "wide": {"preset": "paper", "hidden": 12}},
                         "condition": {"plant": {}, "heavy": {"plant": {"mass_scale": 1.3}},
                                       "short": {"curriculum": {"trial_s": 2}}}})
    spec = parse_spec(named)
    assert spec.names == {"learner": ("paper", "wide"), "condition": ("plant", "heavy", "short")}
    got = cells(spec)
    assert len(got) == 2 * 3 * 2
    by_names = {(c.names["learner"], c.names["condition"], c.settings["seed"]): c for c in got}
    heavy = by_names[("wide", "heavy", 1)]
    assert heavy.settings["learner"] == {"min_steps_babble": 1000, "preset": "paper", "hidden": 12}
    assert heavy.settings["plant"] == {"mass_scale": 1.3}
    assert by_names[("paper", "short", 2)].settings["curriculum"]["trial_s"] == 2.0  # overrides the fixed 4 s
    assert heavy.key == cell_key(heavy.settings)
    assert heavy.label(spec.axis_names()) == "seed=1 learner=wide condition=heavy"
    # Renaming a value keeps its cells; the list form of the same values gives the same keys.
    renamed = _smoke(axes={"learner": {"paper-6": {"preset": "paper"}, "paper-12": {"preset": "paper", "hidden": 12}},
                           "condition": named["axes"]["condition"]})
    assert [c.key for c in cells(parse_spec(renamed))] == [c.key for c in got]
    listed = _smoke(axes={"learner": [{"preset": "paper"}, {"preset": "paper", "hidden": 12}]})
    assert {c.key for c in cells(parse_spec(listed))} == {c.key for c in got if c.names["condition"] == "plant"}
    assert parse_spec(named | {"report": {"by": "learner,condition", "table": "ablation"}}).report_by == (
        "learner", "condition")


@pytest.mark.parametrize(("axes", "field"), [
    ({"learner": {"paper": "preset"}}, "axes.learner.paper"),
    ({"learner": {7: {"preset": "paper"}}}, "axes.learner: value names are text"),
    ({"learner": {"two words": {"preset": "paper"}}}, "axes.learner: value name 'two words'"),
    ({"learner": {"a": {"preset": "paper"}, "b": {"preset": "paper"}}}, "'a' and 'b' have the same settings"),
    ({"learner": {"wide": {"hiddn": 12}}}, "axes.learner.wide"),
    ({"learner": {}}, "axes.learner"),
    ({"plant": {"heavy": {"mass_scale": "lots"}}}, "plant.mass_scale"),
    ({"condition": {"heavy": {"plnat": {"mass_scale": 1.3}}}}, "axes.condition.heavy.plnat"),
    ({"condition": {"heavy": {"plant": {"mass_scle": 1.3}}}}, "plant.mass_scle"),
    ({"condition": {"heavy": {"plant": [1.3]}}}, "axes.condition.heavy.plant"),
    ({"condition": {"orbit": {"task": {"kind": "gallop"}}}}, "axes.condition.orbit: task.kind"),
    ({"condition": {"short": {"curriculum": {"babble_s": -1}}}}, "curriculum.babble_s"),
    ({"condition": [{"plant": {}}]}, "axes.condition"),
    ({"status": {"a": {}}}, "axes.status"),
    ({"seed": {"a": {}}}, "axes.seed"),
    ({"plant.mass_scale": [1.0], "condition": {"heavy": {"plant": {"mass_scale": 1.3}}}},
     "axes.condition: sets plant.mass_scale, which axis plant.mass_scale also sets"),
])
def test_bad_named_values_refused_naming_the_field(axes, field):
    with pytest.raises(SpecError) as err:
        parse_spec(_smoke(axes=axes))
    assert field in str(err.value)


@pytest.mark.parametrize(("report", "field"), [
    ({"table": "pivot"}, "report.table"),
    ({"by": "plant.mass_scale,condition"}, "report.by: 'condition'"),
    ({"by": ["plant.mass_scale", "plant.mass_scale"]}, "report.by"),
    ({"by": 3}, "report.by"),
])
def test_bad_report_refused(report, field):
    with pytest.raises(SpecError) as err:
        parse_spec(_smoke(report=report))
    assert field in str(err.value)


def test_ablation_spec_matches_presets():
    raw = yaml.safe_load(ABLATION.read_text())
    rows = {"paper": {"preset": "paper"}, "default": {"preset": "default"}}
    rows |= {f"default-{c.name}": {"preset": "default", **with_component(c.name, False)}
             for c in COMPONENTS if default_in_preset(c.name)}
    rows |= {f"paper+{c.name}": {"preset": "paper", **with_component(c.name, True)} for c in COMPONENTS}
    learner = raw["axes"]["learner"]
    assert list(learner) == list(rows), "config/sweep_ablation.yaml: the learner axis must hold every row, in order"
    for name, settings in rows.items():
        assert learner[name] == settings, f"config/sweep_ablation.yaml: row {name} must be {settings}"
    assert raw["axes"]["condition"] == CONDITIONS
    assert raw["seeds"] == {"start": 1, "stop": 6}
    assert raw["curriculum"] == {"babble_s": 300, "trials": 15, "trial_s": 20}
    spec = load_spec(ABLATION)
    assert spec.report_by == ("learner", "condition") and spec.report_table == "ablation"
    count = len(cells(spec))
    assert count == len(rows) * len(CONDITIONS) * 5
    assert f"= {count} cells" in ABLATION.read_text(), "the file's comment gives the cell count"


def _row(key: str, learner: str, rmse: list[float], joints_last: list[float], status: str = "ok") -> dict:
    settings = {"seed": 1, "curriculum": {"babble_s": 60.0, "trials": len(rmse), "trial_s": 20.0,
                                          "idle_before_s": 0.0}, "plant": {}, "task": {}, "learner": {}}
    return {"key": key, "status": status, "learner": learner, "settings": settings,
            "rmse_deg": rmse if status == "ok" else None,
            "joint_rmse_deg": [joints_last] * len(rmse) if status == "ok" else None}


def test_ablation_table_numbers():
    ok = [0.5] * 8
    rows = [
        _row("a", "paper", [20.0] + [2.0] * 9 + [1.4, 1.3, 1.2, 1.1, 1.0], [12.0, 1, 1, 11.0, 0.5, 0.5, 0.5, 0.5]),
        _row("b", "paper", [30.0] + [3.0] * 14, ok),
        _row("c", "paper", [], ok, status="failed"),
        _row("d", "wide", [10.0, 0.9] + [0.5] * 13, ok),
    ]
    table = ablation_rows(rows, ("learner",), Labels(None))
    paper, wide = table
    assert paper["learner"] == "paper" and paper["cells"] == 3 and paper["failed"] == 1
    assert paper["trial1"] == (25.0, 20.0, 30.0)
    assert paper["trial5"] == (2.5, 2.0, 3.0) and paper["trial15"] == (2.0, 1.0, 3.0)
    assert paper["late"] == pytest.approx((2.1, 1.2, 3.0))  # medians of trials 11-15: 1.2 and 3.0
    assert paper["stuck_legs"] == 2  # fl (12 deg) and fr (11 deg) of cell a
    assert paper["goal_reached"] == 0 and math.isinf(paper["goal_s"])  # a never gets below 1 deg, c failed
    assert wide["goal_s"] == 60.0 + 2 * 20.0 and wide["goal_reached"] == 1 and wide["stuck_legs"] == 0
    md = ablation_markdown(table, ("learner",), 15)
    assert "| learner | cells | failed | trial 1 | trial 5 | trial 15 | median 11-15 |" in md
    assert "| paper | 3 | 1 | 25.00 [20.00-30.00] |" in md and "| 2 | - (0/3) |" in md
    assert "| 0 | 100 |" in md


@pytest.mark.slow
def test_tiny_ablation_through_the_bench(tmp_path):
    out = tmp_path / "abl"
    cmd = [sys.executable, str(BENCH), "--out", str(out), "--rows", "paper,paper+wide_maps", "--conditions", "plant",
           "--seeds", "1", "--babble", "5", "--trials", "1", "--trial-s", "2", "--workers", "0", "--quiet"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=REPO, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    rows = read_rows(out / "results.csv")
    assert sorted(r["learner"] for r in rows) == ["paper", "paper+wide_maps"]
    assert {r["condition"] for r in rows} == {"plant"} and all(r["status"] == "ok" for r in rows)
    wide = next(r for r in rows if r["learner"] == "paper+wide_maps")
    assert wide["settings"]["learner"] == {"preset": "paper", "hidden": 32, "hidden_activation": "tanh"}
    assert wide["settings"]["curriculum"]["babble_s"] == 5.0 and len(wide["rmse_deg"]) == 1
    assert "condition plant" in run.stdout
    table_rows = re.findall(r"^\| (\S+) \| 1 \| 0 \| (\d+\.\d\d) \[", run.stdout, flags=re.M)
    assert table_rows == [(r["learner"], f"{r['rmse_deg'][0]:.2f}") for r in sorted(rows, key=lambda r: r["learner"])]
    assert (out / "report" / "ablation.md").read_text().strip() in run.stdout
    assert (out / "report" / "ablation.png").stat().st_size > 0
    assert len((out / "report" / "ablation.csv").read_text().splitlines()) == 3

    # A row renamed in the SPEC: nothing runs again, and the report shows the new name.
    spec = yaml.safe_load((out / "spec.yaml").read_text())
    spec["axes"]["learner"] = {"paper-6-linear" if k == "paper" else k: v for k, v in spec["axes"]["learner"].items()}
    renamed = tmp_path / "renamed.yaml"
    renamed.write_text(yaml.safe_dump(spec, sort_keys=False))
    again = subprocess.run([sys.executable, "-m", "g2p_learner.sweep", str(renamed), "--out", str(out),
                            "--workers", "0", "--quiet"], capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                           cwd=REPO, check=False)
    assert again.returncode == 0, again.stderr
    assert "2 already in" in again.stderr and "0 to run" in again.stderr
    assert "| paper-6-linear | 1 | 0 |" in again.stdout and "| paper | 1 |" not in again.stdout
    summary = subprocess.run([sys.executable, "-m", "g2p_learner.sweep", "--report", str(out), "--by",
                              "condition,learner", "--table", "summary"], capture_output=True, text=True,
                             timeout=RUN_TIMEOUT_S, cwd=REPO, check=False)
    assert summary.returncode == 0, summary.stderr
    assert "| condition | learner | cells | failed |" in summary.stdout
    assert "| plant | paper-6-linear | 1 | 0 |" in summary.stdout
