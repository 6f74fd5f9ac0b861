"""A sweep's SPEC: the axes it crosses, checked before anything runs, and the cells they give.

A SPEC is a YAML mapping (see docs/sweeps.md for every field)::

    seeds: [1, 2]                         # or {start: 1, stop: 11}
    curriculum: {babble_s: 10, trials: 1, trial_s: 4}
    plant: {}                             # fixed plant settings (PlantConfig names)
    task: {kind: trot}                    # fixed task settings (make_task arguments)
    learner: {}                           # fixed learner settings (NAME: VALUE, as pipeline --set)
    axes:                                 # each entry: the values to cross
      plant.mass_scale: [1.0, 1.3]        # GROUP.NAME: a list of values
      learner:                            # GROUP: settings set together, a list or NAME: settings
        paper: {preset: paper}
        default: {preset: default}
      condition:                          # NAME: values over several groups, NAME: {GROUP: settings}
        plant: {}
        heavy: {plant: {mass_scale: 1.3}}
        orbit: {task: {kind: orbit}}
    sampling: grid                        # or {random: 20, seed: 0}
    report: {by: plant.mass_scale, threshold: {trial: 1, rmse_deg: 45}}

Each cell is one seed with one value of every axis. Its settings (explicit values only, the
curriculum filled in) are hashed to the cell's key, so a second run of a SPEC, or a changed
SPEC, finds the cells it already has. The names of named values are labels (the cell's
``names``): they are not hashed, so renaming a value keeps its cells. Names and types are
checked here, against the learner's, the plant's and the task's own settings; a value those
refuse when the cell builds them (a plant setting out of its range, a task beyond the joint
limits) fails that cell only.
"""
from __future__ import annotations

import dataclasses
import hashlib
import inspect
import itertools
import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from g2p_learner.sweep_results import HEAD, TAIL

GROUPS = ("curriculum", "plant", "task", "learner")
TOP_KEYS = ("seeds", *GROUPS, "axes", "sampling", "report", "name")
CURRICULUM_DEFAULTS: dict[str, Any] = {"babble_s": 300.0, "trials": 15, "trial_s": 20.0, "idle_before_s": 0.0}
# Plant fields a SPEC may not set: the seed comes from `seeds`, the sample period from the learner's rate.
PLANT_RESERVED = ("seed", "sample_period_s")
DISTRIBUTIONS = ("uniform", "log_uniform", "int_uniform")
MAX_CELLS = 1_000_000
REPORT_TABLES = ("summary", "ablation")
# A named axis over several groups, or a value's name: letters, digits, _ + - (no dots, no spaces).
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_+\-]*")


class SpecError(ValueError):
    """A SPEC that cannot run; the message names the bad field."""


@dataclasses.dataclass(frozen=True)
class Cell:
    """One curriculum of a sweep: a seed and the settings of every group."""

    key: str
    settings: dict[str, Any]  # {"seed", "curriculum", "plant", "task", "learner"}
    names: dict[str, str] = dataclasses.field(default_factory=dict)  # named axis -> the value's name

    def label(self, names: Sequence[str]) -> str:
        """``seed=1 plant.mass_scale=1.3 learner=paper``: the seed and the given axis values."""
        parts = [f"seed={self.settings['seed']}"]
        parts += [f"{n}={self.names[n] if n in self.names else _short(axis_value(self.settings, n))}"
                  for n in names if n != "seed"]
        return " ".join(parts)


@dataclasses.dataclass(frozen=True)
class Spec:
    """A checked SPEC."""

    seeds: tuple[int, ...]
    fixed: dict[str, dict[str, Any]]
    axes: dict[str, list[Any]]  # a list of values, or a distribution ({uniform: [low, high]})
    sampling: str
    samples: int
    sample_seed: int
    report_by: tuple[str, ...]
    threshold_trial: int
    threshold_deg: float
    name: str = ""
    names: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)  # named axis -> value names
    report_table: str = "summary"

    def axis_names(self) -> list[str]:
        """The axes that vary, seed first."""
        return ["seed", *self.axes]


# ----------------------------------------------------------------- settings of each group
def _text(value: Any) -> str:
    """A SPEC value as the text of a ``NAME=VALUE`` learner setting."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return ",".join(_text(v) for v in value)
    return str(value)


def learner_config(seed: int, settings: Mapping[str, Any]):
    """The learner's settings from NAME: VALUE pairs, through the learner's own ``--set`` parser.

    Args:
        seed: the cell's seed (the learner's ``seed``).
        settings: learner setting names (as ``python -m g2p_learner.pipeline --set NAME=VALUE``
            takes them) to values; a ``preset`` entry, where the learner has presets, is
            applied first and the other entries override it.

    Returns:
        The learner's configuration (``g2p_learner.session.LearnerConfig``).

    Raises:
        SpecError: on an unknown name or a value of the wrong type.
    """
    from g2p_learner import pipeline
    from g2p_learner.session import LearnerConfig

    items = dict(settings)
    preset = items.pop("preset", None)
    if preset is None:
        base = LearnerConfig(seed=seed)
    else:
        for_preset = getattr(LearnerConfig, "for_preset", None)
        if for_preset is None:
            raise SpecError("learner.preset: this learner has no presets")
        try:
            base = for_preset(str(preset), seed=seed)
        except (KeyError, ValueError) as exc:
            raise SpecError(f"learner.preset: {exc}") from None
    pairs = [f"{name}={_text(value)}" for name, value in items.items()]
    try:
        return pipeline._apply(base, pairs)
    except SystemExit as exc:  # the --set parser's way of refusing a name
        raise SpecError(f"learner: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise SpecError(f"learner: {exc}") from None


def _plant_fields() -> dict[str, Any]:
    from quad_sim_driver.plant import PlantConfig

    base = PlantConfig()
    return {f.name: getattr(base, f.name) for f in dataclasses.fields(PlantConfig) if f.name not in PLANT_RESERVED}


def plant_config(seed: int, settings: Mapping[str, Any]):
    """The plant's settings (``quad_sim_driver.plant.PlantConfig``) from NAME: VALUE pairs.

    A single number for a per-motor field (``motor_strength``) applies to every motor.
    Ranges are checked when the plant is built, not here.

    Raises:
        SpecError: on an unknown or reserved name or a value of the wrong type.
    """
    from quad_sim_driver.plant import PlantConfig

    fields = _plant_fields()
    changes = {}
    for name, value in settings.items():
        if name not in fields:
            hint = " (set by `seeds`)" if name == "seed" else ""
            raise SpecError(f"plant.{name}: unknown plant setting{hint}; known: {', '.join(fields)}")
        changes[name] = _as_type(fields[name], value, f"plant.{name}")
    return dataclasses.replace(PlantConfig(seed=seed), **changes)


def _task_params() -> dict[str, Any]:
    from trajectory_gen.tasks import make_task

    sig = inspect.signature(make_task)
    return {n: p.default for n, p in sig.parameters.items() if n not in ("kind", "limits")}


def task_kwargs(settings: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """``(kind, make_task keyword arguments)`` from the task settings; kind defaults to trot.

    Raises:
        SpecError: on an unknown kind or name or a value of the wrong type.
    """
    from trajectory_gen.tasks import TASK_KINDS

    items = dict(settings)
    kind = items.pop("kind", "trot")
    if kind not in TASK_KINDS:
        raise SpecError(f"task.kind: {kind!r} is not a task; choose one of {', '.join(TASK_KINDS)}")
    params = _task_params()
    kwargs = {}
    for name, value in items.items():
        if name not in params:
            raise SpecError(f"task.{name}: unknown task setting; known: kind, {', '.join(params)}")
        kwargs[name] = _as_type(params[name], value, f"task.{name}")
    return kind, kwargs


def _as_type(template: Any, value: Any, where: str) -> Any:
    """``value`` as the type of ``template`` (bool, int, float, str or a sequence of floats)."""
    if isinstance(template, bool):
        if not isinstance(value, bool):
            raise SpecError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(template, list | tuple):
        vals = list(value) if isinstance(value, list | tuple) else [value]
        if not all(_is_number(v) for v in vals):
            raise SpecError(f"{where}: expected a number or a list of numbers, got {value!r}")
        vals = [float(v) for v in vals]
        return tuple(vals * len(template)) if len(vals) == 1 and len(template) > 1 else tuple(vals)
    if isinstance(template, int):
        if not (_is_number(value) and float(value).is_integer()):
            raise SpecError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if isinstance(template, float):
        if not _is_number(value):
            raise SpecError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if isinstance(template, str):
        if not isinstance(value, str):
            raise SpecError(f"{where}: expected text, got {value!r}")
        return value
    return value


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))


def curriculum(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The curriculum with its defaults filled in, checked.

    Raises:
        SpecError: on an unknown name or a value out of its range.
    """
    out = dict(CURRICULUM_DEFAULTS)
    for name, value in settings.items():
        if name not in CURRICULUM_DEFAULTS:
            raise SpecError(f"curriculum.{name}: unknown; known: {', '.join(CURRICULUM_DEFAULTS)}")
        out[name] = _as_type(CURRICULUM_DEFAULTS[name], value, f"curriculum.{name}")
    if not 0.0 < out["babble_s"] <= 36_000.0:
        raise SpecError(f"curriculum.babble_s: must be in (0, 36000] s, got {out['babble_s']}")
    if not 1 <= out["trials"] <= 1000:
        raise SpecError(f"curriculum.trials: must be in 1..1000, got {out['trials']}")
    if not 0.0 < out["trial_s"] <= 3600.0:
        raise SpecError(f"curriculum.trial_s: must be in (0, 3600] s, got {out['trial_s']}")
    if not 0.0 <= out["idle_before_s"] <= 3600.0:
        raise SpecError(f"curriculum.idle_before_s: must be in 0..3600 s, got {out['idle_before_s']}")
    return out


def check_cell_settings(settings: Mapping[str, Any]) -> None:
    """Check the names and types of one cell's settings (raises SpecError naming the field)."""
    seed = settings["seed"]
    curriculum(settings["curriculum"])
    plant_config(seed, settings["plant"])
    task_kwargs(settings["task"])
    learner_config(seed, settings["learner"])


# ----------------------------------------------------------------------- the SPEC itself
def _seeds(raw: Any) -> tuple[int, ...]:
    if isinstance(raw, Mapping):
        unknown = set(raw) - {"start", "stop", "step"}
        if unknown or "stop" not in raw:
            raise SpecError(f"seeds: a range is {{start, stop[, step]}} (stop excluded), got {dict(raw)}")
        try:
            seeds = list(range(int(raw.get("start", 0)), int(raw["stop"]), int(raw.get("step", 1))))
        except (TypeError, ValueError) as exc:
            raise SpecError(f"seeds: {exc}") from None
    elif isinstance(raw, list):
        seeds = raw
    elif isinstance(raw, int) and not isinstance(raw, bool):
        seeds = [raw]
    else:
        raise SpecError(f"seeds: expected a list of integers or {{start, stop}}, got {raw!r}")
    if not seeds:
        raise SpecError("seeds: no seed")
    for s in seeds:
        if not isinstance(s, int) or isinstance(s, bool) or not 0 <= s < 2**31:
            raise SpecError(f"seeds: {s!r} is not an integer in 0..2^31-1")
    if len(set(seeds)) != len(seeds):
        raise SpecError("seeds: a seed is listed twice")
    return tuple(seeds)


def _group(raw: Mapping, name: str) -> dict[str, Any]:
    return _settings_mapping(name, raw.get(name, {}) or {})


AXIS_FORMS = ("an axis is GROUP.NAME (a list of values), GROUP (a list of mappings of settings, or "
              "VALUE_NAME: settings) or a named axis over groups (VALUE_NAME: {GROUP: settings}); "
              f"GROUP one of {', '.join(GROUPS)}")
# Names a named axis over groups may not take: the seed, the groups and the results' own columns.
RESERVED_AXIS_NAMES = frozenset(("seed", *GROUPS, *HEAD, *TAIL, *TOP_KEYS))


def _value_name(axis: str, name: Any) -> str:
    if not isinstance(name, str):
        raise SpecError(f"axes.{axis}: value names are text, got {name!r}; quote the name (YAML reads "
                        f"yes, no, on, off and numbers as values)")
    if not NAME_PATTERN.fullmatch(name):
        raise SpecError(f"axes.{axis}: value name {name!r}: use letters, digits, _ + - (no dots or spaces)")
    return name


def _settings_mapping(where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise SpecError(f"{where}: expected a mapping of settings, got {value!r}")
    for k in value:
        if not isinstance(k, str):
            raise SpecError(f"{where}: setting names are text, got {k!r}")
    return dict(value)


def _over_groups(where: str, value: Any) -> dict[str, dict[str, Any]]:
    """A value of a named axis over groups: ``{GROUP: settings}``, each group at most once."""
    if not isinstance(value, Mapping):
        raise SpecError(f"{where}: expected a mapping of GROUP: settings, got {value!r}")
    out = {}
    for group, settings in value.items():
        if group not in GROUPS:
            raise SpecError(f"{where}.{group}: not a group; a value sets some of {', '.join(GROUPS)}")
        out[group] = _settings_mapping(f"{where}.{group}", settings)
    return out


def _distribution(name: str, values: Mapping, random: bool) -> Mapping:
    (dist, lo_hi), = values.items()
    if not random:
        raise SpecError(f"axes.{name}: a distribution ({dist}) needs random sampling")
    if (not isinstance(lo_hi, list) or len(lo_hi) != 2 or not all(_is_number(v) for v in lo_hi)
            or lo_hi[0] > lo_hi[1]):
        raise SpecError(f"axes.{name}: a distribution takes [low, high], got {lo_hi!r}")
    if dist == "log_uniform" and lo_hi[0] <= 0:
        raise SpecError(f"axes.{name}: log_uniform needs low > 0")
    return values


def _axis(name: str, values: Any, random: bool) -> tuple[Any, tuple[str, ...] | None]:
    """One axis checked: its values (or distribution), and the values' names if it has them."""
    group, dot, setting = name.partition(".")
    if dot:
        if group not in GROUPS or not setting:
            raise SpecError(f"axes.{name}: {AXIS_FORMS}")
        if isinstance(values, Mapping) and len(values) == 1 and next(iter(values)) in DISTRIBUTIONS:
            return _distribution(name, values, random), None
        if not isinstance(values, list) or not values:
            raise SpecError(f"axes.{name}: expected a non-empty list of values, got {values!r}")
        out, names = list(values), None
    elif name in GROUPS:
        if isinstance(values, Mapping) and values:
            names = tuple(_value_name(name, n) for n in values)
            out = [_settings_mapping(f"axes.{name}.{n}", v) for n, v in values.items()]
        elif isinstance(values, list) and values:
            names = None
            out = [_settings_mapping(f"axes.{name}: each value of a whole-group axis", v) for v in values]
        else:
            raise SpecError(f"axes.{name}: expected a non-empty list of mappings of settings, or "
                            f"VALUE_NAME: settings, got {values!r}")
    else:
        if not NAME_PATTERN.fullmatch(name) or name in RESERVED_AXIS_NAMES:
            raise SpecError(f"axes.{name}: not a group, and not a name a named axis may take "
                            f"(letters, digits, _ + -; not {', '.join(sorted(RESERVED_AXIS_NAMES))}); "
                            f"{AXIS_FORMS}")
        if not isinstance(values, Mapping) or not values:
            raise SpecError(f"axes.{name}: not a group, so a named axis over groups: expected "
                            f"VALUE_NAME: {{GROUP: settings}}, got {values!r}; {AXIS_FORMS}")
        names = tuple(_value_name(name, n) for n in values)
        out = [_over_groups(f"axes.{name}.{n}", v) for n, v in values.items()]
    seen: dict[str, int] = {}
    for i, v in enumerate(out):
        c = _canonical(v)
        if c in seen:
            if names:
                raise SpecError(f"axes.{name}: {names[seen[c]]!r} and {names[i]!r} have the same settings")
            raise SpecError(f"axes.{name}: a value is listed twice")
        seen[c] = i
    return out, names


def _touches(name: str, values: Any) -> set[str]:
    """``GROUP.NAME`` of every setting an axis may set."""
    group, dot, _ = name.partition(".")
    if dot:
        return {name}
    if group in GROUPS:
        return {f"{group}.{k}" for v in values for k in v}
    return {f"{g}.{k}" for v in values for g, settings in v.items() for k in settings}


def _axes(raw: Any, random: bool) -> tuple[dict[str, Any], dict[str, tuple[str, ...]]]:
    if raw is None:
        return {}, {}
    if not isinstance(raw, Mapping):
        raise SpecError(f"axes: expected a mapping of axes to their values ({AXIS_FORMS}), got {raw!r}")
    axes, names, owner = {}, {}, {}
    for name, values in raw.items():
        if not isinstance(name, str):
            raise SpecError(f"axes: an axis name is text, got {name!r}")
        axes[name], value_names = _axis(name, values, random)
        if value_names is not None:
            names[name] = value_names
        for setting in sorted(_touches(name, axes[name])):
            if setting in owner:
                raise SpecError(f"axes.{name}: sets {setting}, which axis {owner[setting]} also sets; keep one")
            owner[setting] = name
    return axes, names


def _sampling(raw: Any) -> tuple[str, int, int]:
    if raw is None or raw == "grid":
        return "grid", 0, 0
    if isinstance(raw, Mapping) and set(raw) <= {"random", "seed"} and "random" in raw:
        n, seed = raw["random"], raw.get("seed", 0)
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SpecError(f"sampling.random: expected a count >= 1, got {n!r}")
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise SpecError(f"sampling.seed: expected an integer >= 0, got {seed!r}")
        return "random", n, seed
    raise SpecError(f"sampling: expected grid or {{random: COUNT, seed: S}}, got {raw!r}")


def _report_by(raw: Any, axes: Mapping[str, Any]) -> tuple[str, ...]:
    """``by``: one axis, ``AXIS,AXIS`` or a list of axes."""
    if raw is None:
        return (next(iter(axes), "seed"),)
    parts = raw.split(",") if isinstance(raw, str) else raw
    if not isinstance(parts, list) or not parts or not all(isinstance(a, str) for a in parts):
        raise SpecError(f"report.by: expected an axis, AXIS,AXIS or a list of axes, got {raw!r}")
    by = tuple(a.strip() for a in parts)
    for a in by:
        if a != "seed" and a not in axes:
            raise SpecError(f"report.by: {a!r} is not an axis of this SPEC; axes: {', '.join(['seed', *axes])}")
    if len(set(by)) != len(by):
        raise SpecError(f"report.by: an axis is listed twice in {raw!r}")
    return by


def _report(raw: Any, axes: Mapping[str, Any], trials: int) -> tuple[tuple[str, ...], int, float, str]:
    raw = raw or {}
    if not isinstance(raw, Mapping) or set(raw) - {"by", "threshold", "table"}:
        raise SpecError(f"report: expected {{by: AXIS, threshold: {{trial: K, rmse_deg: X}}, "
                        f"table: {'|'.join(REPORT_TABLES)}}}, got {raw!r}")
    by = _report_by(raw.get("by"), axes)
    th = raw.get("threshold", {}) or {}
    if not isinstance(th, Mapping) or set(th) - {"trial", "rmse_deg"}:
        raise SpecError(f"report.threshold: expected {{trial: K, rmse_deg: X}}, got {th!r}")
    trial = th.get("trial", trials)
    deg = th.get("rmse_deg", 1.5)
    if not isinstance(trial, int) or isinstance(trial, bool) or trial < 1:
        raise SpecError(f"report.threshold.trial: expected a trial number >= 1, got {trial!r}")
    if not _is_number(deg) or deg <= 0:
        raise SpecError(f"report.threshold.rmse_deg: expected a positive number, got {deg!r}")
    table = raw.get("table", "summary")
    if table not in REPORT_TABLES:
        raise SpecError(f"report.table: {table!r} is not a table; choose one of {', '.join(REPORT_TABLES)}")
    return by, trial, float(deg), table


def parse_spec(raw: Any) -> Spec:
    """Check a SPEC (the parsed YAML) and every cell's names and types.

    Raises:
        SpecError: naming the first bad field.
    """
    if not isinstance(raw, Mapping):
        raise SpecError(f"the SPEC must be a mapping with at least `seeds`, got {type(raw).__name__}")
    unknown = [k for k in raw if k not in TOP_KEYS]
    if unknown:
        raise SpecError(f"{unknown[0]}: unknown field; a SPEC has {', '.join(TOP_KEYS)}")
    if "seeds" not in raw:
        raise SpecError("seeds: missing (a list of integers or {start, stop})")
    seeds = _seeds(raw["seeds"])
    fixed = {g: _group(raw, g) for g in GROUPS}
    sampling, samples, sample_seed = _sampling(raw.get("sampling"))
    axes, names = _axes(raw.get("axes"), sampling == "random")
    for name in axes:
        group, _, setting = name.partition(".")
        if setting and setting in fixed[group]:
            raise SpecError(f"axes.{name}: also set as a fixed value in `{group}`; keep one")
    name = raw.get("name", "")
    if not isinstance(name, str):
        raise SpecError(f"name: expected text, got {name!r}")
    trials = curriculum(fixed["curriculum"])["trials"]
    spec = Spec(seeds, fixed, axes, sampling, samples, sample_seed, ("seed",), trials, 1.5, name, names)
    points = list(_points(spec))
    if len(points) * len(seeds) > MAX_CELLS:
        raise SpecError(f"axes: {len(points) * len(seeds)} cells, more than {MAX_CELLS}")
    # Names and types: once per distinct value of each axis (each value alone beside the fixed
    # settings names the axis that is wrong), then every point (mixed whole-group values).
    for axis, values in spec.axes.items():
        if isinstance(values, Mapping):
            continue
        for i, v in enumerate(values):
            try:
                check_cell_settings(_settings(spec, spec.seeds[0], {axis: v}))
            except SpecError as exc:
                where = f"axes.{axis}.{names[axis][i]}" if axis in names else f"axes.{axis}: value {v!r}"
                raise SpecError(f"{where}: {exc}") from None
    seen = set()
    for point, _ in points:
        s = _settings(spec, spec.seeds[0], point)
        c = _canonical(s)
        if c not in seen:
            seen.add(c)
            check_cell_settings(s)
    by, trial, deg, table = _report(raw.get("report"), axes, trials)
    return dataclasses.replace(spec, report_by=by, threshold_trial=trial, threshold_deg=deg, report_table=table)


def load_spec(path: str | Path) -> Spec:
    """Read and check a SPEC file.

    Raises:
        SpecError: if the file is missing, is not YAML, or has a bad field.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise SpecError(f"cannot read the SPEC {p}: {exc.strerror}") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SpecError(f"the SPEC {p} is not valid YAML: {exc}") from None
    return parse_spec(raw)


# --------------------------------------------------------------------------------- cells
def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def cell_key(settings: Mapping[str, Any]) -> str:
    """The hash of a cell's settings (16 hex digits); the same settings give the same key."""
    return hashlib.sha256(_canonical(settings).encode()).hexdigest()[:16]


def _settings(spec: Spec, seed: int, point: Mapping[str, Any]) -> dict[str, Any]:
    groups = {g: dict(spec.fixed[g]) for g in GROUPS}
    for axis, value in point.items():
        group, _, setting = axis.partition(".")
        if setting:
            groups[group][setting] = value
        elif group in GROUPS:
            groups[group].update(value)
        else:  # a named axis over several groups
            for g, settings in value.items():
                groups[g].update(settings)
    groups["curriculum"] = curriculum(groups["curriculum"])
    return {"seed": seed, **groups}


def _draw(rng: np.random.Generator, values: Any) -> Any:
    """A value drawn from a distribution, or the index of a value drawn from a list."""
    if isinstance(values, Mapping):
        (dist, (lo, hi)), = values.items()
        if dist == "uniform":
            return float(rng.uniform(lo, hi))
        if dist == "log_uniform":
            return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        return int(rng.integers(int(lo), int(hi) + 1))
    return int(rng.integers(len(values)))


def _points(spec: Spec):
    """``(values, names)`` of each cell but the seed: the axis values of the grid or of the random
    draws, and the names of the named ones."""
    axes = list(spec.axes)

    def point(picks: Mapping[str, int | Any]) -> tuple[dict[str, Any], dict[str, str]]:
        values = {n: i if isinstance(spec.axes[n], Mapping) else spec.axes[n][i] for n, i in picks.items()}
        return values, {n: spec.names[n][picks[n]] for n in axes if n in spec.names}

    if spec.sampling == "grid":
        for combo in itertools.product(*(range(len(spec.axes[n])) for n in axes)):
            yield point(dict(zip(axes, combo, strict=True)))
        return
    rng = np.random.default_rng(spec.sample_seed)
    for _ in range(spec.samples):
        yield point({n: _draw(rng, spec.axes[n]) for n in axes})


def cells(spec: Spec) -> list[Cell]:
    """Every cell of the SPEC, each point crossed with every seed (seeds innermost), no duplicates."""
    out, seen = [], set()
    for point, names in _points(spec):
        for seed in spec.seeds:
            s = _settings(spec, seed, point)
            key = cell_key(s)
            if key not in seen:
                seen.add(key)
                out.append(Cell(key, s, names))
    return out


def axis_value(settings: Mapping[str, Any], axis: str) -> Any:
    """The value of ``axis`` (``seed``, ``GROUP.NAME`` or ``GROUP``) in a cell's settings; None if unset
    (or a named axis over groups, whose values have no place of their own in the settings)."""
    if axis == "seed":
        return settings["seed"]
    group, _, name = axis.partition(".")
    if group not in GROUPS:
        return None
    if not name:
        return settings.get(group, {})
    return settings.get(group, {}).get(name)


def _short(value: Any) -> str:
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{_short(v)}" for k, v in value.items()) + "}" if value else "{}"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list | tuple):
        return "[" + ",".join(_short(v) for v in value) + "]"
    return str(value)


def value_text(value: Any) -> str:
    """An axis value as it appears in tables and legends."""
    return "default" if value is None else _short(value)
