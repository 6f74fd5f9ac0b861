"""What the experiment scripts need from Python: settings, the plant change, its reach, goals.

    python -m g2p_learner.experiment shell [--config FILE] [--set KEY=VALUE ...]
    python -m g2p_learner.experiment adaptation [--adaptation FILE] [--set KEY=VALUE ...]
    python -m g2p_learner.experiment learner [--adaptation FILE]
    python -m g2p_learner.experiment plant (change|restore) [--adaptation FILE] [--sim-config FILE]
    python -m g2p_learner.experiment reach [--adaptation FILE] [--trajectory-config FILE] [...]
    python -m g2p_learner.experiment verdict REPORT_DIR [--adaptation FILE]

- ``shell`` prints the experiment settings (``config/experiment.yaml``, overridden by
  ``--set``) as shell assignments (``G2P_BABBLE_S=300.0`` ...) after checking them, for the
  scripts to ``eval``.
- ``adaptation`` prints the adaptation's trial counts the same way; ``learner`` prints its
  learner parameter overrides as ``NAME:=VALUE`` lines.
- ``plant change`` prints the adaptation's plant change (``config/experiment_adaptation.yaml``)
  as ``NAME<TAB>VALUE`` lines for ``ros2 param set /sim_driver NAME VALUE``; ``plant restore``
  prints the same parameters at the values the sim driver started with
  (``config/sim_driver.yaml``).
- ``reach`` checks that the changed plant can still do the task: at points over one cycle
  of the task, each leg's joint torques (MuJoCo inverse dynamics of the changed plant, plus
  Coulomb joint friction against the motion) must be made by tendon tensions between the
  tension controller's pretension and ``max_load_share`` of what each tendon's motor can
  give (its strength times the stall tension at the amplifier's full input, less the spool's
  and cable's friction, and at most the activation-1 tension). It prints the worst case per
  tendon and exits 0 if the task stays within reach, 4 if not.
- ``verdict`` reads a report's ``summary.csv`` and ``adaptation.csv`` and says whether the
  goals were met: back within ``recovery_ratio`` times the pre-change RMSE (the median of the
  last ``baseline_trials`` trials before the change) within ``recovery_within`` refinements
  on the changed plant, and on the original plant afterwards (the median of its trials) no
  worse than before (within ``forget_tolerance``). It prints one line per goal and exits 0
  (met), 5 (missed) or 1.
"""
from __future__ import annotations

import argparse
import csv
import math
import shlex
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from g2p_common.names import LEGS, N_TENDONS, TENDON_NAMES, leg_joint_indices, leg_tendon_indices

REPO_CONFIG = Path(__file__).resolve().parents[2] / "config"
"""The repository's config/ when run from the source tree (symlink install)."""

TASKS = ("trot", "orbit")
CLOCK_MODES = ("lockstep", "realtime")
PLANT_PARAMETERS = ("mass_scale", "damping_scale", "friction_scale", "motor_strength", "command_delay")


class ExperimentError(ValueError):
    """A setting or file the experiment cannot use; the message says what to change."""


@dataclass(frozen=True)
class ExperimentSettings:
    """The experiment of ``scripts/run_experiment.sh``."""

    babble_s: float = 300.0
    trials: int = 15
    trial_s: float = 20.0
    seed: int = 1
    task: str = "trot"
    clock_mode: str = "lockstep"
    timeout_factor: float = 4.0
    markers: bool = True  # run the visualizer and record /quad/markers
    preset: str = "default"  # the learner's preset (g2p_learner.presets): paper or default

    def validate(self) -> None:
        if not (math.isfinite(self.babble_s) and 0 < self.babble_s <= 3600):
            raise ExperimentError(f"babble_s must be in (0, 3600] s of robot time, got {self.babble_s}")
        if not 1 <= self.trials <= 1000:
            raise ExperimentError(f"trials must be 1..1000, got {self.trials}")
        if not (math.isfinite(self.trial_s) and 0 < self.trial_s <= 3600):
            raise ExperimentError(f"trial_s must be in (0, 3600] s of robot time, got {self.trial_s}")
        if not 0 <= self.seed < 2**32:
            raise ExperimentError(f"seed must be in 0..2^32-1, got {self.seed}")
        if self.task not in TASKS:
            raise ExperimentError(f"task must be one of {', '.join(TASKS)}, got {self.task!r}")
        if self.clock_mode not in CLOCK_MODES:
            raise ExperimentError(f"clock_mode must be one of {', '.join(CLOCK_MODES)}, got {self.clock_mode!r}")
        if not (math.isfinite(self.timeout_factor) and self.timeout_factor > 0):
            raise ExperimentError(f"timeout_factor must be > 0, got {self.timeout_factor}")
        from g2p_learner.presets import PRESET_NAMES

        if self.preset not in PRESET_NAMES:
            raise ExperimentError(f"preset must be one of {', '.join(PRESET_NAMES)}, got {self.preset!r}")


@dataclass(frozen=True)
class AdaptationSettings:
    """The plant change and goals of ``scripts/run_adaptation.sh``."""

    change: dict[str, Any] = field(default_factory=dict)
    max_load_share: float = 0.9
    changed_trials: int = 10
    restored_trials: int = 5
    baseline_trials: int = 5
    recovery_ratio: float = 1.5
    recovery_within: int = 5
    forget_tolerance: float = 0.1
    learner: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        if not self.change:
            raise ExperimentError("adaptation.change is empty: name at least one plant parameter to change")
        unknown = [k for k in self.change if k not in PLANT_PARAMETERS]
        if unknown:
            raise ExperimentError(f"adaptation.change: {unknown} are not plant parameters; use {PLANT_PARAMETERS}")
        if "motor_strength" in self.change:
            s = self.change["motor_strength"]
            if not (isinstance(s, list | tuple) and len(s) == N_TENDONS):
                raise ExperimentError(f"adaptation.change.motor_strength needs {N_TENDONS} numbers (fl_m0..hr_m2)")
        if not 0 < self.max_load_share <= 1:
            raise ExperimentError(f"max_load_share must be in (0, 1], got {self.max_load_share}")
        if self.changed_trials < 1 or self.restored_trials < 1 or self.baseline_trials < 1:
            raise ExperimentError("changed_trials, restored_trials and baseline_trials must be >= 1")
        if not self.recovery_ratio >= 1:
            raise ExperimentError(f"recovery_ratio must be >= 1, got {self.recovery_ratio}")


def _read_section(path: Path, key: str) -> dict[str, Any]:
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError:
        raise ExperimentError(f"no settings file {path}") from None
    except yaml.YAMLError as exc:
        raise ExperimentError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get(key), dict):
        raise ExperimentError(f"{path} needs a top-level '{key}:' mapping")
    return doc[key]


def _coerce(cls: type, values: dict[str, Any], where: str):
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ExperimentError(f"{where}: unknown setting(s) {unknown}; known: {sorted(known)}")
    default = cls()
    out = {}
    for name, value in values.items():
        want = type(getattr(default, name))
        try:
            if want is bool:
                out[name] = value if isinstance(value, bool) else str(value).lower() in ("1", "true", "yes", "on")
            elif want in (int, float, str):
                out[name] = want(value)
            else:
                out[name] = value
        except (TypeError, ValueError):
            raise ExperimentError(f"{where}: {name} must be a {want.__name__}, got {value!r}") from None
    return replace(default, **out)


def load_experiment(path: Path, overrides: Sequence[str] = ()) -> ExperimentSettings:
    """Settings from ``path`` (section ``experiment``) with ``KEY=VALUE`` overrides.

    Raises:
        ExperimentError: on a missing file, unknown keys or values out of range.
    """
    values = dict(_read_section(path, "experiment"))
    for item in overrides:
        if "=" not in item:
            raise ExperimentError(f"override {item!r} must look like KEY=VALUE")
        k, v = item.split("=", 1)
        values[k.strip()] = v.strip()
    settings = _coerce(ExperimentSettings, values, str(path))
    settings.validate()
    return settings


def load_adaptation(path: Path) -> AdaptationSettings:
    """The adaptation settings (section ``adaptation``).

    Raises:
        ExperimentError: on a missing file, unknown keys or values out of range.
    """
    settings = _coerce(AdaptationSettings, _read_section(path, "adaptation"), str(path))
    settings.validate()
    return settings


def shell_assignments(settings: ExperimentSettings) -> str:
    """``G2P_<NAME>=value`` lines, shell-quoted."""
    return "\n".join(f"G2P_{f.name.upper()}={shlex.quote(str(getattr(settings, f.name)))}"
                     for f in fields(settings)) + "\n"


def ros_value(value: Any) -> str:
    """A parameter value as ``ros2 param set`` takes it (YAML)."""
    if isinstance(value, list | tuple):
        return "[" + ", ".join(ros_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value))
    return str(value)


def sim_start_values(sim_config: Path, names: Sequence[str]) -> dict[str, Any]:
    """Values of sim_driver parameters in its parameter file (the plant the run started with).

    Raises:
        ExperimentError: if the file lacks one of ``names``.
    """
    try:
        doc = yaml.safe_load(Path(sim_config).read_text())
        params = doc["sim_driver"]["ros__parameters"]
    except FileNotFoundError:
        raise ExperimentError(f"no sim driver parameter file {sim_config}") from None
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise ExperimentError(f"{sim_config} has no sim_driver.ros__parameters ({exc})") from exc
    missing = [n for n in names if n not in params]
    if missing:
        raise ExperimentError(f"{sim_config} does not give {missing}: cannot tell what to restore them to")
    return {n: params[n] for n in names}


# ----------------------------------------------------------------------------- reach
@dataclass(frozen=True)
class ReachResult:
    """How close the task comes to the limits of the changed plant's motors."""

    ok: bool
    worst_share: float
    """Smallest feasible cap share at the worst point of the cycle (<= max_load_share: in reach)."""
    worst_leg: str
    worst_time_s: float
    capacity_n: np.ndarray
    """(12,) what each tendon's motor can give (N)."""
    peak_tension_n: np.ndarray
    """(12,) the largest tension each tendon needs over the cycle at the least-norm solution."""


def feasible_tensions(A: np.ndarray, tau: np.ndarray, f_min: float, f_max: np.ndarray) -> np.ndarray | None:
    """Least-norm tensions f with A f = tau and f_min <= f <= f_max, or None if there are none.

    Args:
        A: (2, 3) torque per newton of each tendon on the leg's two joints (moment arms, transposed).
        tau: (2,) joint torques (N m).
        f_min: smallest tension (N).
        f_max: (3,) largest tension of each tendon (N).
    """
    f_p = np.linalg.lstsq(A, tau, rcond=None)[0]
    if np.linalg.norm(A @ f_p - tau) > 1e-6 * max(1.0, float(np.linalg.norm(tau))):
        return None  # the routing cannot make this torque at this pose
    n = np.linalg.svd(A)[2][-1]
    lo, hi = -np.inf, np.inf
    for fi, ni, cap in zip(f_p, n, f_max, strict=True):
        if abs(ni) < 1e-12:
            if not f_min - 1e-9 <= fi <= cap + 1e-9:
                return None
            continue
        a, b = (f_min - fi) / ni, (cap - fi) / ni
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    if lo > hi:
        return None
    s = float(np.clip(-float(f_p @ n) / float(n @ n), lo, hi))
    return f_p + s * n


def _min_share(A: np.ndarray, tau: np.ndarray, f_min: float, capacity: np.ndarray) -> float:
    """Smallest share k of each tendon's capacity with which the torques are feasible (inf if none <= 1)."""
    if feasible_tensions(A, tau, f_min, capacity) is None:
        return math.inf
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if np.all(mid * capacity >= f_min) and feasible_tensions(A, tau, f_min, mid * capacity) is not None:
            hi = mid
        else:
            lo = mid
    return hi


def check_reach(change: dict[str, Any], max_load_share: float, task_params: dict[str, Any],
                pretension_n: float, max_tension_n: float, n_points: int = 180, seed: int = 0) -> ReachResult:
    """Whether the task stays within reach of the changed plant (see the module docstring).

    Args:
        change: plant parameters to change (sim_driver parameter names, e.g. ``motor_strength``).
        max_load_share: largest share of a motor's capacity the task may need.
        task_params: the trajectory generator's parameters (task, period, amplitude, ...).
        pretension_n: the tension controller's smallest tension (N).
        max_tension_n: the tension at activation 1 (N).
        n_points: points checked over one cycle.
        seed: plant seed (only the initial jitter depends on it).

    Returns:
        The worst share of capacity needed over the cycle, and per-tendon details.
    """
    from quad_sim_driver.plant import DIMENSIONS, NEWTON_PER_VOLT, VOLTAGE_RANGE_V, PlantConfig, QuadPlant
    from quad_sim_driver.plant import replace as plant_replace
    from trajectory_gen.tasks import make_task

    names = {"command_delay": "command_delay_s"}
    plant_change = {names.get(k, k): v for k, v in change.items()}
    cfg = plant_replace(PlantConfig(seed=seed), **plant_change)
    plant = QuadPlant(cfg)
    task = make_task(task_params.get("task", "trot"), float(task_params.get("period", 3.6)),
                     task_params.get("amplitude", (0.5, 0.5)), task_params.get("offset", (0.0, 0.8)),
                     float(task_params.get("phase_lag", math.pi / 2)),
                     task_params.get("features", (1.0,) * 10))
    strength = np.asarray(cfg.motor_strength, dtype=np.float64)
    # Spool friction (motor brushes and bearings) and cable friction take their share of the force.
    losses_n = (DIMENSIONS.motor_friction_nm / DIMENSIONS.spool_radius_m
                + DIMENSIONS.cable_friction_n * cfg.friction_scale)
    stall_n = strength * NEWTON_PER_VOLT * VOLTAGE_RANGE_V[1]
    capacity = np.minimum(np.maximum(stall_n - losses_n, 0.0), max_tension_n)
    joint_friction_nm = DIMENSIONS.joint_friction_nm * cfg.friction_scale
    period = float(task_params.get("period", 3.6))
    worst, worst_leg, worst_t = 0.0, LEGS[0], 0.0
    peak = np.zeros(N_TENDONS)
    for t in np.linspace(0.0, period, n_points, endpoint=False):
        q, qd, qdd = task.sample(float(t))
        tau = plant.inverse_dynamics(q, qd, qdd) + joint_friction_nm * np.sign(qd)
        R = plant.moment_arms(q)
        for leg in LEGS:
            j = list(leg_joint_indices(leg))
            m = list(leg_tendon_indices(leg))
            A = R[np.ix_(m, j)].T
            share = _min_share(A, tau[j], pretension_n, capacity[m])
            f = feasible_tensions(A, tau[j], pretension_n, capacity[m])
            if f is not None:
                peak[m] = np.maximum(peak[m], f)
            if share > worst:
                worst, worst_leg, worst_t = share, leg, float(t)
    plant.close()
    return ReachResult(bool(worst <= max_load_share), float(worst), worst_leg, worst_t, capacity, peak)


# ----------------------------------------------------------------------------- verdict
def _trials_by_plant(summary: Path) -> dict[str, list[tuple[int, float]]]:
    try:
        with open(summary) as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        raise ExperimentError(f"{summary} is missing: make the report first") from None
    out: dict[str, list[tuple[int, float]]] = {}
    for r in rows:
        out.setdefault(r.get("plant", ""), []).append((int(r["trial"]), float(r["rmse_deg_mean"])))
    return out


def _span(trials: Sequence[tuple[int, float]]) -> str:
    first, last = trials[0][0], trials[-1][0]
    values = [v for _, v in trials]
    where = f"trial {first}" if first == last else f"trials {first}-{last}"
    return where if len(values) == 1 else f"{where}, range {min(values):.2f}-{max(values):.2f}"


def adaptation_verdict(report_dir: Path, settings: AdaptationSettings) -> tuple[bool, list[str]]:
    """Goals of the adaptation run from a report's summary.csv and adaptation.csv.

    The pre-change RMSE is the median of the last ``baseline_trials`` trials before the change,
    and the original plant afterwards is judged by the median of its trials: a single trial
    against a single trial is within the trial-to-trial spread. The single trials are printed
    beside them.

    Returns:
        (all goals met, lines to print).

    Raises:
        ExperimentError: if the report has no adaptation table or no summary.
    """
    report_dir = Path(report_dir)
    path = report_dir / "adaptation.csv"
    try:
        with open(path) as fh:
            rows = {r["what"]: r for r in csv.DictReader(fh)}
    except FileNotFoundError:
        raise ExperimentError(f"{path} is missing: the bag shows no plant change (were /parameter_events "
                              f"recorded?)") from None
    by_plant = _trials_by_plant(report_dir / "summary.csv")
    pre = by_plant.get("original", [])[-settings.baseline_trials:]
    changed = by_plant.get("changed", [])
    post = by_plant.get("original again", [])
    if not pre or not changed:
        raise ExperimentError(f"{report_dir / 'summary.csv'} has no trials before or after the change")
    before = statistics.median(v for _, v in pre)
    lines = [f"before the change: {before:.2f} deg, median of {len(pre)} trial(s) ({_span(pre)}; "
             f"the last one {pre[-1][1]:.2f})"]
    for what, r in rows.items():
        if what == "right after the change" or what.startswith("after "):
            value = float(r["rmse_deg_mean"])
            lines.append(f"{what}: {value:.2f} deg (trial {r['trial']}, {value / before:.2f} x before)")
    goal = settings.recovery_ratio * before
    # The trials on the changed plant are right after (0 refinements), then 1, 2, ... refinements.
    recovered = next((k for k, (_, v) in enumerate(changed) if v <= goal), None)
    ok_recover = recovered is not None and recovered <= settings.recovery_within
    if recovered is not None:
        when = f"after {recovered} refinement(s)"
    elif len(changed) <= settings.recovery_within:
        when = f"not within the {len(changed) - 1} refinement(s) run on the changed plant"
    else:
        when = "never"
    lines.append(f"GOAL {'MET' if ok_recover else 'MISSED'}: back within {settings.recovery_ratio:g} x the "
                 f"pre-change RMSE ({goal:.2f} deg) {when}; goal: within {settings.recovery_within}")
    ok_forget = False
    if post:
        value = statistics.median(v for _, v in post)
        limit = before * (1 + settings.forget_tolerance)
        ok_forget = value <= limit
        lines.append(f"GOAL {'MET' if ok_forget else 'MISSED'}: on the original plant again {value:.2f} deg, "
                     f"median of {len(post)} trial(s) ({_span(post)}; the first one {post[0][1]:.2f}), "
                     f"{value / before:.2f} x before; goal: <= {limit:.2f} deg "
                     f"(before + {100 * settings.forget_tolerance:g} %)")
    else:
        lines.append("GOAL MISSED: no trial on the original plant after the change was recorded")
    return ok_recover and ok_forget, lines


# ----------------------------------------------------------------------------- command line
def _default(name: str) -> Path:
    return REPO_CONFIG / name


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="experiment", description="Helpers of the experiment scripts.")
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("shell", help="print the experiment settings as shell assignments")
    p.add_argument("--config", type=Path, default=_default("experiment.yaml"))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p = sub.add_parser("adaptation", help="print the adaptation's trial counts as shell assignments")
    p.add_argument("--adaptation", type=Path, default=_default("experiment_adaptation.yaml"))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p = sub.add_parser("plant", help="print the plant change or its restoration as NAME<TAB>VALUE lines")
    p.add_argument("which", choices=("change", "restore"))
    p.add_argument("--adaptation", type=Path, default=_default("experiment_adaptation.yaml"))
    p.add_argument("--sim-config", type=Path, default=_default("sim_driver.yaml"))
    p = sub.add_parser("learner", help="print the adaptation's learner parameters as NAME:=VALUE lines")
    p.add_argument("--adaptation", type=Path, default=_default("experiment_adaptation.yaml"))
    p = sub.add_parser("reach", help="check that the changed plant can still do the task")
    p.add_argument("--adaptation", type=Path, default=_default("experiment_adaptation.yaml"))
    p.add_argument("--trajectory-config", type=Path, default=_default("trajectory_generator.yaml"))
    p.add_argument("--tension-config", type=Path, default=_default("tension_controller.yaml"))
    p.add_argument("--task", default=None, help="override the task kind (trot or orbit)")
    p = sub.add_parser("verdict", help="say whether the adaptation goals were met")
    p.add_argument("report_dir", type=Path)
    p.add_argument("--adaptation", type=Path, default=_default("experiment_adaptation.yaml"))
    args = parser.parse_args(argv)
    try:
        if args.cmd == "shell":
            sys.stdout.write(shell_assignments(load_experiment(args.config, args.set)))
            return 0
        if args.cmd == "adaptation":
            ad = load_adaptation(args.adaptation)
            changes = {}
            for item in args.set:
                k, _, v = item.partition("=")
                if k not in ("changed_trials", "restored_trials"):
                    raise ExperimentError(f"--set {item!r}: only changed_trials and restored_trials can be set here")
                try:
                    changes[k] = int(v)
                except ValueError:
                    raise ExperimentError(f"--set {item!r}: {k} must be a whole number") from None
            ad = replace(ad, **changes)
            ad.validate()
            print(f"G2P_CHANGED_TRIALS={ad.changed_trials}\nG2P_RESTORED_TRIALS={ad.restored_trials}")
            return 0
        if args.cmd == "plant":
            ad = load_adaptation(args.adaptation)
            values = ad.change if args.which == "change" else sim_start_values(args.sim_config, list(ad.change))
            for k, v in values.items():
                print(f"{k}\t{ros_value(v)}")
            return 0
        if args.cmd == "learner":
            ad = load_adaptation(args.adaptation)
            for k, v in ad.learner.items():
                print(f"{k}:={ros_value(v)}")
            return 0
        if args.cmd == "reach":
            return _reach_cli(args)
        if args.cmd == "verdict":
            ok, lines = adaptation_verdict(args.report_dir, load_adaptation(args.adaptation))
            print("\n".join(lines))
            return 0 if ok else 5
    except ExperimentError as exc:
        print(f"[experiment] ERROR: {exc}", file=sys.stderr)
        return 1
    return 2


def _ros_params(path: Path, node: str) -> dict[str, Any]:
    try:
        return dict(yaml.safe_load(Path(path).read_text())[node]["ros__parameters"])
    except FileNotFoundError:
        raise ExperimentError(f"no parameter file {path}") from None
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise ExperimentError(f"{path} has no {node}.ros__parameters ({exc})") from exc


def _reach_cli(args: argparse.Namespace) -> int:
    ad = load_adaptation(args.adaptation)
    task = _ros_params(args.trajectory_config, "trajectory_generator")
    if args.task:
        task["task"] = args.task
    tension = _ros_params(args.tension_config, "tension_controller")
    res = check_reach(ad.change, ad.max_load_share, task, float(tension.get("pretension_n", 0.3)),
                      float(tension.get("max_tension_n", 10.0)))
    changed = ", ".join(f"{k}={ros_value(v)}" for k, v in ad.change.items())
    print(f"plant change: {changed}")
    strength = ad.change.get("motor_strength", [1.0] * N_TENDONS)
    weak = [i for i in range(N_TENDONS) if float(strength[i]) < 1.0]
    for i in weak or range(N_TENDONS):
        print(f"  {TENDON_NAMES[i]}: can give {res.capacity_n[i]:.2f} N, the task needs up to "
              f"{res.peak_tension_n[i]:.2f} N (least-norm tensions)")
    if math.isinf(res.worst_share):
        print(f"OUT OF REACH: at t={res.worst_time_s:.2f} s of the cycle leg {res.worst_leg} cannot make its joint "
              f"torques with the weakened motors; choose a milder change")
        return 4
    verdict = "WITHIN REACH" if res.ok else "OUT OF REACH"
    print(f"{verdict}: the task needs at most {100 * res.worst_share:.0f} % of a tendon's capacity (leg "
          f"{res.worst_leg}, t={res.worst_time_s:.2f} s of the cycle); allowed {100 * ad.max_load_share:.0f} %")
    return 0 if res.ok else 4


if __name__ == "__main__":
    sys.exit(main())
