"""The report of a recorded G2P run, computed from its bag alone.

    python -m g2p_learner.report BAG --out DIR [--segment-lengths THIGH_M SHANK_M]

``BAG`` is a rosbag2 folder (``metadata.yaml`` + MCAP files) or a bare ``.mcap`` file, written
by the project's recorder or by ``ros2 bag record``, of a simulated run or one on the robot.
The report needs these topics (docs/interfaces.md):

- ``/g2p/trial_result``: one message per refinement trial (its time window, the learner's own
  per-joint RMSE, data set size, training loss and time);
- ``/g2p/desired`` and ``/quad/joint_states``: desired and measured angles at every control
  tick of a trial, matched by their header stamps;
- optionally ``/quad/activation`` (time spent babbling) and ``/parameter_events`` (run-time
  plant changes made with ``ros2 param set``, which split the trials into plant phases).

For every trial it recomputes the per-joint RMSE over the last half of the trial from the
desired and measured angles, the way the learner does (ticks from the trial's first tick
plus half its duration on), and checks that it agrees with what the learner published.

It writes into ``DIR``:

- ``summary.csv``: one row per trial, RMSE in degrees (recomputed and as published);
  trial 1 runs the maps trained on babbling alone, trial k+1 the maps after k refinements;
- ``summary.txt``: the same as the table printed on stdout;
- ``fig4_rmse_boxplot.png``: box plot of the eight joints' RMSE per trial (the paper's Fig. 4);
- ``fig5_joint_tracking.png``: joint angles against their targets in the last trial (Fig. 5);
- ``fig3_foot_paths.png``: foot paths in each leg's plane after babbling (trial 1), after the
  last refinement, and the target (Fig. 3);
- with plant changes in the bag, ``adaptation.csv`` and ``fig_adaptation_foot_paths.png``:
  RMSE before the change, right after it, after 5 and 10 more refinements, and on the
  original plant again.

Foot paths need the two segment lengths of a leg. By default they are the simulated model's
(``quad_sim_driver.model.QuadDimensions``: thigh 0.10 m, shank 0.11 m); for the robot give
``--segment-lengths``. Forward kinematics, in each leg's plane with x towards the front of the
body and z up, from the hip: the thigh hangs at angle ``hip`` from straight down, swung
towards the body's middle by flexion; knee flexion swings the shank the other way, so the
shank's angle from straight down is ``hip - knee`` (the model's convention, see
``quad_sim_driver/model.py``).

Exit status: 0 on success, 1 on a bad bag or arguments, 3 if the recomputed RMSE disagrees
with the learner's (the report is still written).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import struct
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from g2p_common.names import JOINT_NAMES, LEGS, N_JOINTS, TENDON_NAMES, leg_joint_indices

TOPIC_TRIAL = "/g2p/trial_result"
TOPIC_DESIRED = "/g2p/desired"
TOPIC_JOINTS = "/quad/joint_states"
TOPIC_ACTIVATION = "/quad/activation"
TOPIC_PARAMETER_EVENTS = "/parameter_events"
REPORT_TOPICS = (TOPIC_TRIAL, TOPIC_DESIRED, TOPIC_JOINTS, TOPIC_ACTIVATION, TOPIC_PARAMETER_EVENTS)

PLANT_PARAMETERS = ("mass_scale", "damping_scale", "friction_scale", "motor_strength", "command_delay")
"""The sim driver's run-time plant parameters (docs/interfaces.md)."""
PLANT_DEFAULTS: dict[str, Any] = {
    "mass_scale": 1.0,
    "damping_scale": 1.0,
    "friction_scale": 1.0,
    "motor_strength": (1.0,) * 12,
}
"""The defaults of docs/interfaces.md, taken as the starting plant when the bag missed the declarations."""

MODE_NAMES = {0: "idle", 1: "babble", 2: "refine", 3: "replay"}
BASELINE_TRIALS = 5
"""Trials before a plant change whose median RMSE the adaptation rows compare with."""
ADAPTATION_STEPS = (5, 10)
"""Refinements on the changed plant after which the adaptation table reports the RMSE."""

NS = 1_000_000_000
RAD2DEG = 180.0 / math.pi


class ReportError(RuntimeError):
    """The bag cannot give a report; the message says what is missing and what to do."""


# ---------------------------------------------------------------------------- reading a bag
@dataclass(frozen=True)
class TrialRecord:
    """One /g2p/trial_result message."""

    trial: int
    kind: str
    start_ns: int
    end_ns: int
    rmse_rad: np.ndarray
    rmse_mean_rad: float
    dataset_size: int
    train_loss: float
    train_seconds: float
    feedback: bool
    order: int
    """Position of the message among the bag's trial results (log-time order)."""
    recoveries: int = 0
    """Stuck-leg recoveries in the trial (0 in bags recorded before the field existed)."""
    recovery_s: float = 0.0
    context: int = 0
    """Plant condition of the learner's library the trial went to (0 without it)."""


@dataclass(frozen=True)
class PlantEvent:
    """A run-time change of plant parameters seen on /parameter_events."""

    node: str
    values: dict[str, Any]
    declared: bool
    """True for a declaration at node start (the starting values), False for a change."""
    after_trials: int
    """Number of trial results recorded before this event (log-time order)."""


@dataclass
class Run:
    """What the report uses of a bag."""

    path: Path
    trials: list[TrialRecord]
    desired: dict[int, np.ndarray]
    measured: dict[int, np.ndarray]
    plant_events: list[PlantEvent]
    mode_ticks: dict[int, int]
    control_dt_s: float
    counts: dict[str, int]
    warnings: list[str] = field(default_factory=list)
    preset: str = ""  # the learner's preset, as declared on /parameter_events ('' = not recorded)


def bag_files(path: Path) -> list[Path]:
    """The MCAP files of a bag given as a folder or a single file.

    Raises:
        ReportError: if there is no bag at ``path``.
    """
    path = Path(path)
    if path.is_file():
        if path.suffix != ".mcap":
            raise ReportError(f"{path} is not an MCAP file: give the bag folder (with metadata.yaml) or its .mcap file")
        return [path]
    if not path.is_dir():
        raise ReportError(f"no bag at {path}: give the bag folder (with metadata.yaml) or its .mcap file")
    meta = path / "metadata.yaml"
    files: list[Path] = []
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [path / p for p in info.get("relative_file_paths") or []]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise ReportError(f"{meta} is not a rosbag2 metadata file ({exc})") from exc
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise ReportError(f"bag {path}: metadata.yaml lists {', '.join(missing)}, which are missing")
    # Files the metadata does not list yet (a recorder killed before updating it).
    extra = sorted(p for p in path.glob("*.mcap") if p not in files)
    files += extra
    if not files:
        raise ReportError(f"no .mcap file in {path}: is this a rosbag2 bag recorded with the mcap storage?")
    return files


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * NS + int(stamp.nanosec)


def _parameter_value(value: Any) -> Any:
    """Python value of an rcl_interfaces/ParameterValue."""
    kind = int(value.type)
    fields = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
              5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
              8: "double_array_value", 9: "string_array_value"}
    if kind not in fields:
        return None
    v = getattr(value, fields[kind])
    return tuple(v) if kind >= 5 else v


def _iter_messages(files: Sequence[Path], topics: Sequence[str], warnings: list[str]) -> Iterator[tuple[str, Any, int]]:
    """(topic, decoded message, log time) of the wanted topics, file after file.

    A file cut short (a recorder killed outright) yields what it holds up to the cut, with a
    warning, instead of failing.
    """
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory

    errors = (McapError, EOFError, ValueError, OSError, struct.error)
    for f in files:
        n = 0
        with open(f, "rb") as stream:
            try:
                # The indexed reader needs the file's summary section, which a recorder killed
                # outright never wrote; then read the file from the start, record by record.
                # Then messages come in file order, which is the recorder's receive order.
                in_order = True
                try:
                    reader = make_reader(stream, decoder_factories=[DecoderFactory()])
                    reader.get_summary()
                except errors:
                    stream.seek(0)
                    reader = NonSeekingReader(stream, decoder_factories=[DecoderFactory()])
                    in_order = False
                for _schema, channel, message, decoded in reader.iter_decoded_messages(
                        topics=list(topics), log_time_order=in_order):
                    n += 1
                    yield channel.topic, decoded, message.log_time
            except errors as exc:
                if n == 0:
                    raise ReportError(f"cannot read {f}: {exc} (is it an MCAP file of a rosbag2 bag?)") from exc
                warnings.append(f"{f.name} ends early after {n} messages ({type(exc).__name__}: {exc}); "
                                f"the report uses what it holds")


def _joint_order(names: Sequence[str]) -> np.ndarray | None:
    """Index array putting a message's joints in the joint order (g2p_common.names), or None if it is already."""
    names = list(names)
    if not names or names == list(JOINT_NAMES):
        return None
    try:
        return np.array([names.index(j) for j in JOINT_NAMES])
    except ValueError:
        missing = [j for j in JOINT_NAMES if j not in names]
        raise ReportError(f"joint names {names} lack {missing}; expected the joints {list(JOINT_NAMES)}") from None


def read_run(path: Path) -> Run:
    """Read what the report needs from a bag.

    Args:
        path: bag folder or .mcap file.

    Returns:
        The run's trials, desired and measured angles by stamp, plant events and counts.

    Raises:
        ReportError: if the bag is missing, unreadable, or holds no trial result.
    """
    path = Path(path)
    files = bag_files(path)
    warnings: list[str] = []
    trials: list[TrialRecord] = []
    desired: dict[int, np.ndarray] = {}
    measured: dict[int, np.ndarray] = {}
    events: list[PlantEvent] = []
    preset = ""
    mode_ticks: dict[int, int] = {}
    counts = dict.fromkeys(REPORT_TOPICS, 0)
    activation_stamps: list[int] = []
    bad: dict[str, int] = {}
    for topic, msg, _log_ns in _iter_messages(files, REPORT_TOPICS, warnings):
        counts[topic] += 1
        if topic == TOPIC_JOINTS:
            pos = np.asarray(msg.position, dtype=np.float64)
            order = _joint_order(msg.name)
            if order is not None:
                pos = pos[order]
            if pos.size != N_JOINTS:
                bad[topic] = bad.get(topic, 0) + 1
                continue
            measured[_stamp_ns(msg.header.stamp)] = pos
        elif topic == TOPIC_DESIRED:
            pos = np.asarray(msg.position, dtype=np.float64)
            order = _joint_order(msg.joint_names)
            if order is not None:
                pos = pos[order]
            if pos.size != N_JOINTS:
                bad[topic] = bad.get(topic, 0) + 1
                continue
            desired[_stamp_ns(msg.header.stamp)] = pos
        elif topic == TOPIC_ACTIVATION:
            mode = int(msg.mode)
            mode_ticks[mode] = mode_ticks.get(mode, 0) + 1
            if len(activation_stamps) < 1000:
                activation_stamps.append(_stamp_ns(msg.header.stamp))
        elif topic == TOPIC_TRIAL:
            rmse = np.asarray(msg.rmse, dtype=np.float64)
            if rmse.size != N_JOINTS:
                bad[topic] = bad.get(topic, 0) + 1
                continue
            trials.append(TrialRecord(
                trial=int(msg.trial), kind=str(msg.kind), start_ns=_stamp_ns(msg.start), end_ns=_stamp_ns(msg.end),
                rmse_rad=rmse, rmse_mean_rad=float(msg.rmse_mean), dataset_size=int(msg.dataset_size),
                train_loss=float(msg.train_loss), train_seconds=float(msg.train_seconds),
                feedback=bool(getattr(msg, "feedback", False)), order=len(trials),
                recoveries=int(getattr(msg, "recoveries", 0)), recovery_s=float(getattr(msg, "recovery_seconds", 0.0)),
                context=int(getattr(msg, "context", 0))))
        elif topic == TOPIC_PARAMETER_EVENTS:
            for group, declared in ((msg.new_parameters, True), (msg.changed_parameters, False)):
                if str(msg.node).rsplit("/", 1)[-1] == "learner":
                    preset = next((str(_parameter_value(p.value)) for p in group if p.name == "preset"), preset)
                values = {p.name: _parameter_value(p.value) for p in group if p.name in PLANT_PARAMETERS}
                if values:
                    events.append(PlantEvent(str(msg.node), values, declared, len(trials)))
    for topic, n in bad.items():
        warnings.append(f"{n} message(s) on {topic} had the wrong number of values and were skipped")
    if not trials:
        raise ReportError(f"bag {path} has no {TOPIC_TRIAL} messages ({counts[TOPIC_JOINTS]} joint states): "
                          f"record the learner's refinement trials (the recorder's default topics include it)")
    if not desired or not measured:
        raise ReportError(f"bag {path} lacks {TOPIC_DESIRED if not desired else TOPIC_JOINTS}: "
                          f"the report needs desired and measured angles of each trial")
    dt_s = _control_period_s(sorted(measured) if len(measured) > 2 else activation_stamps)
    return Run(path, trials, desired, measured, events, mode_ticks, dt_s, counts, warnings, preset)


def _control_period_s(stamps_ns: Sequence[int]) -> float:
    """Median spacing of tick stamps (s); nan with fewer than two ticks."""
    if len(stamps_ns) < 2:
        return float("nan")
    d = np.diff(np.asarray(stamps_ns[:5000], dtype=np.int64))
    d = d[d > 0]
    return float(np.median(d)) / NS if d.size else float("nan")


# ---------------------------------------------------------------------------- evaluating trials
@dataclass(frozen=True)
class TrialEval:
    """A trial with its angles and the RMSE recomputed from the bag."""

    record: TrialRecord
    t_s: np.ndarray
    """(n,) time since the trial's first tick (s) of each matched tick."""
    q_desired: np.ndarray
    q_measured: np.ndarray
    last_half: np.ndarray
    """(n,) bool: the ticks the RMSE is computed over."""
    rmse_rad: np.ndarray
    n_unmatched: int
    """Desired ticks in the trial without a measured tick of the same stamp."""
    expected_last_half: int = 0
    """Ticks the last half should hold at the control rate (0 if the rate is unknown)."""
    phase: int = 0

    @property
    def rmse_deg(self) -> np.ndarray:
        return self.rmse_rad * RAD2DEG

    @property
    def reported_deg(self) -> np.ndarray:
        return self.record.rmse_rad * RAD2DEG

    @property
    def max_diff_deg(self) -> float:
        return float(np.max(np.abs(self.rmse_deg - self.reported_deg)))


def evaluate_trial(run: Run, rec: TrialRecord) -> TrialEval:
    """Match a trial's desired and measured angles by stamp and recompute its RMSE.

    The last half is taken as the learner takes it: ticks at or after the first tick plus
    half the trial's duration, the duration being the span from the first to the last tick
    plus one control period.

    Raises:
        ReportError: if no tick of the trial's last half has both angles in the bag.
    """
    stamps = np.array(sorted(s for s in run.desired if rec.start_ns <= s <= rec.end_ns), dtype=np.int64)
    matched = np.array([s in run.measured for s in stamps], dtype=bool)
    stamps_m = stamps[matched]
    if stamps_m.size == 0:
        raise ReportError(f"trial {rec.trial}: no tick between {rec.start_ns / NS:.3f} s and {rec.end_ns / NS:.3f} s "
                          f"has both {TOPIC_DESIRED} and {TOPIC_JOINTS} in the bag")
    qd = np.stack([run.desired[s] for s in stamps_m])
    qm = np.stack([run.measured[s] for s in stamps_m])
    dt_ns = run.control_dt_s * NS if np.isfinite(run.control_dt_s) else 0.0
    threshold_ns = rec.start_ns + 0.5 * (rec.end_ns - rec.start_ns + dt_ns)
    last = stamps_m >= threshold_ns - 1  # 1 ns slack for stamps rounded to the nanosecond
    if not np.any(last):
        raise ReportError(f"trial {rec.trial}: no matched tick in the last half of the trial")
    err = qd[last] - qm[last]
    rmse = np.sqrt(np.mean(err * err, axis=0))
    t_s = (stamps_m - rec.start_ns) / NS
    expected = round((rec.end_ns - threshold_ns) / dt_ns) + 1 if dt_ns > 0 else 0
    return TrialEval(rec, t_s, qd, qm, last, rmse, int(np.count_nonzero(~matched)), expected)


@dataclass(frozen=True)
class PlantPhase:
    """A stretch of trials run on one plant."""

    index: int
    values: dict[str, Any]
    changes: dict[str, Any]
    """What was set at the start of this phase (empty for phase 0)."""
    original: bool | None
    """Whether the plant equals the starting one (None: unknown, a changed value never seen)."""

    @property
    def label(self) -> str:
        if self.index == 0:
            return "original"
        if self.original:
            return "original again"
        return "changed" if self.index == 1 else f"changed ({self.index})"

    def describe(self) -> str:
        if not self.changes:
            return "plant as started"
        parts = []
        for k, v in self.changes.items():
            if k == "motor_strength" and isinstance(v, tuple) and len(v) == len(TENDON_NAMES):
                weak = [f"{TENDON_NAMES[i]} {x:g}" for i, x in enumerate(v) if abs(x - 1.0) > 1e-9]
                parts.append("motor strength " + (", ".join(weak) if weak else "all 1"))
            else:
                parts.append(f"{k} {_fmt_value(v)}")
        return ", ".join(parts)


def _fmt_value(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, tuple) or isinstance(b, tuple):
        return a is not None and b is not None and len(a) == len(b) and bool(np.allclose(a, b, rtol=0, atol=1e-9))
    return a is not None and b is not None and abs(float(a) - float(b)) <= 1e-9


def plant_phases(run: Run) -> tuple[list[PlantPhase], list[int]]:
    """Split the trials into plant phases at the run-time plant changes.

    Changes made between two trials (every change of a plant parameter seen on
    /parameter_events after the k-th trial result and before the next trial) start a new
    phase. The starting values are the declarations if the bag holds them, else the
    documented defaults (docs/interfaces.md).

    Returns:
        (phases, phase index of each trial in run.trials).
    """
    start = dict(PLANT_DEFAULTS)
    for ev in run.plant_events:
        if ev.declared and ev.after_trials == 0:
            start.update(ev.values)
    changes_after: dict[int, dict[str, Any]] = {}
    for ev in run.plant_events:
        if not ev.declared:
            changes_after.setdefault(ev.after_trials, {}).update(ev.values)
    phases = [PlantPhase(0, dict(start), {}, True)]
    trial_phase: list[int] = []
    current = dict(start)
    for i, _rec in enumerate(run.trials):
        if i > 0 and i in changes_after:
            change = changes_after[i]
            current = {**current, **change}
            keys = set(current) | set(start)
            original = all(_same(current.get(k), start.get(k)) for k in keys)
            unknown = any(k not in start for k in current)
            phases.append(PlantPhase(len(phases), dict(current), change, None if unknown else original))
        trial_phase.append(len(phases) - 1)
    return phases, trial_phase


# ---------------------------------------------------------------------------- the report
@dataclass
class Report:
    """Everything the report computed, for the caller (scripts, tests)."""

    run: Run
    trials: list[TrialEval]
    phases: list[PlantPhase]
    adaptation: list[dict[str, Any]]
    agree: bool
    tolerance_deg: float
    files: dict[str, Path]


def _refinements_label(k: int) -> str:
    if k == 0:
        return "babbling"
    return f"{k} refinement" + ("s" if k != 1 else "")


def summary_rows(trials: Sequence[TrialEval], phases: Sequence[PlantPhase]) -> list[dict[str, Any]]:
    """One row per trial for summary.csv (angles in degrees)."""
    rows = []
    for ev in trials:
        r = ev.record
        row: dict[str, Any] = {
            "trial": r.trial,
            "after": _refinements_label(r.trial - 1),
            "plant": phases[ev.phase].label if phases else "original",
            "kind": r.kind,
            "feedback": int(r.feedback),
            "start_s": f"{r.start_ns / NS:.3f}",
            "end_s": f"{r.end_ns / NS:.3f}",
            "ticks_last_half": int(np.count_nonzero(ev.last_half)),
            "ticks_expected": ev.expected_last_half,
        }
        for j, name in enumerate(JOINT_NAMES):
            row[f"rmse_deg_{name}"] = f"{ev.rmse_deg[j]:.4f}"
        row["rmse_deg_mean"] = f"{float(np.mean(ev.rmse_deg)):.4f}"
        for j, name in enumerate(JOINT_NAMES):
            row[f"learner_rmse_deg_{name}"] = f"{ev.reported_deg[j]:.4f}"
        row["learner_rmse_deg_mean"] = f"{r.rmse_mean_rad * RAD2DEG:.4f}"
        row["max_diff_deg"] = f"{ev.max_diff_deg:.4f}"
        row["dataset_size"] = r.dataset_size
        row["train_loss"] = f"{r.train_loss:.6g}"
        row["train_s"] = f"{r.train_seconds:.3f}"
        row["recoveries"] = r.recoveries
        row["recovery_s"] = f"{r.recovery_s:.2f}"
        row["context"] = r.context
        rows.append(row)
    return rows


def format_table(trials: Sequence[TrialEval], phases: Sequence[PlantPhase], run: Run) -> str:
    """The summary as a plain-text table."""
    short = [n.replace("_hip", " hip").replace("_knee", " kn") for n in JOINT_NAMES]
    with_plant = len(phases) > 1
    lines = []
    if run.preset:
        lines.append(f"Learner preset: {run.preset} (g2p_learner.presets).")
    babble_ticks = run.mode_ticks.get(1, 0)
    if babble_ticks and np.isfinite(run.control_dt_s):
        lines.append(f"Babbling: {babble_ticks * run.control_dt_s:.1f} s of robot time; "
                     f"{len(trials)} refinement trial(s).")
    lines.append("Per-joint RMSE (deg) over the last half of each trial, recomputed from the bag.")
    lines.append("Trial 1 runs the maps trained on babbling alone; trial k+1 the maps after k refinements.")
    head = f"{'trial':>5}  {'after':<16}" + (f"{'plant':<15}" if with_plant else "")
    head += "".join(f"{s:>8}" for s in short) + f"{'mean':>8}{'learner':>9}{'stuck':>7}"
    with_contexts = any(ev.record.context for ev in trials)
    if with_contexts:
        head += f"{'maps':>6}"
    lines.append(head)
    lines.append("-" * len(head))
    for ev in trials:
        r = ev.record
        line = f"{r.trial:>5}  {_refinements_label(r.trial - 1):<16}"
        if with_plant:
            line += f"{phases[ev.phase].label:<15}"
        line += "".join(f"{v:8.2f}" for v in ev.rmse_deg)
        line += f"{float(np.mean(ev.rmse_deg)):8.2f}{r.rmse_mean_rad * RAD2DEG:9.2f}{r.recoveries:7d}"
        if with_contexts:
            line += f"{r.context:6d}"
        lines.append(line)
    if any(ev.record.recoveries for ev in trials):
        lines.append("stuck: stuck-leg recoveries in the trial (a leg far from its path babbled free, then "
                     "blended back in).")
    if with_contexts:
        lines.append("maps: the plant condition of the learner's library that the trial's data went to "
                     "(its maps run the next trial).")
    if with_plant:
        lines.append("")
        for ph in phases:
            first = next((ev.record.trial for ev in trials if ev.phase == ph.index), None)
            lines.append(f"plant {ph.index} ({ph.label}) from trial {first}: {ph.describe()}")
    return "\n".join(lines)


def adaptation_rows(trials: Sequence[TrialEval], phases: Sequence[PlantPhase]) -> list[dict[str, Any]]:
    """RMSE around the first plant change: before, right after, after 5 and 10 refinements, restored.

    ``ratio_to_before`` is against the median of the last ``BASELINE_TRIALS`` trials before
    the change (its own row), as the adaptation verdict (``g2p_learner.experiment``) judges.

    Returns:
        rows with ``what``, ``trial``, ``rmse_deg_mean`` and ``ratio_to_before`` ([] without a change).
    """
    if len(phases) < 2:
        return []
    by_phase: dict[int, list[TrialEval]] = {}
    for ev in trials:
        by_phase.setdefault(ev.phase, []).append(ev)
    before = by_phase.get(0, [])
    changed = by_phase.get(1, [])
    if not before or not changed:
        return []
    # Against the median of the last BASELINE_TRIALS trials, as the adaptation verdict judges
    # (one trial against one trial is within the spread from trial to trial).
    base = before[-BASELINE_TRIALS:]
    ref = float(np.median([np.mean(ev.rmse_deg) for ev in base]))
    rows = []

    def add(what: str, ev: TrialEval) -> None:
        m = float(np.mean(ev.rmse_deg))
        rows.append({"what": what, "trial": ev.record.trial, "plant": phases[ev.phase].label,
                     "rmse_deg_mean": round(m, 4), "ratio_to_before": round(m / ref, 3) if ref > 0 else float("nan")})

    add("before the change", before[-1])
    rows.append({"what": f"before the change, median of trials {base[0].record.trial}-{base[-1].record.trial}",
                 "trial": before[-1].record.trial, "plant": phases[0].label, "rmse_deg_mean": round(ref, 4),
                 "ratio_to_before": 1.0})
    add("right after the change", changed[0])
    for k in ADAPTATION_STEPS:
        if len(changed) > k:
            add(f"after {k} refinements on the changed plant", changed[k])
    for ph in phases[2:]:
        later = by_phase.get(ph.index, [])
        if later:
            name = "original plant again" if ph.original else f"plant {ph.index}"
            add(f"{name}, first trial", later[0])
            if len(later) > 1:
                add(f"{name}, last trial", later[-1])
    return rows


def make_report(bag: Path, out: Path, segment_lengths_m: tuple[float, float] | None = None,
                tolerance_deg: float = 0.05, rel_tolerance: float = 0.02) -> Report:
    """Read a bag and write the summary and figures into ``out``.

    Args:
        bag: bag folder or .mcap file.
        out: output folder (created).
        segment_lengths_m: (thigh, shank) for the foot paths; default the simulated model's.
        tolerance_deg: allowed absolute difference between recomputed and published RMSE.
        rel_tolerance: allowed relative difference (added to the absolute one).

    Returns:
        The report; ``agree`` says whether every trial's RMSE matched the learner's.

    Raises:
        ReportError: on a bag the report cannot use.
    """
    run = read_run(bag)
    phases, trial_phase = plant_phases(run)
    evals = []
    for rec, ph in zip(run.trials, trial_phase, strict=True):
        ev = evaluate_trial(run, rec)
        evals.append(dataclasses.replace(ev, phase=ph))
    agree = all(bool(np.all(np.abs(ev.rmse_deg - ev.reported_deg) <= tolerance_deg + rel_tolerance * ev.reported_deg))
                for ev in evals)
    lengths = segment_lengths_m or default_segment_lengths()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}

    rows = summary_rows(evals, phases)
    files["summary_csv"] = out / "summary.csv"
    with open(files["summary_csv"], "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    table = format_table(evals, phases, run)
    files["summary_txt"] = out / "summary.txt"
    files["summary_txt"].write_text(table + "\n")

    adaptation = adaptation_rows(evals, phases)
    if adaptation:
        files["adaptation_csv"] = out / "adaptation.csv"
        with open(files["adaptation_csv"], "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(adaptation[0]))
            writer.writeheader()
            writer.writerows(adaptation)

    files["fig4"] = rmse_boxplot(evals, phases, out / "fig4_rmse_boxplot.png")
    files["fig5"] = joint_tracking(evals[-1], out / "fig5_joint_tracking.png")
    files["fig3"] = foot_paths(
        [(f"after babbling (trial {evals[0].record.trial})", evals[0]),
         (f"after the last refinement (trial {evals[-1].record.trial})", evals[-1])],
        lengths, out / "fig3_foot_paths.png")
    if adaptation:
        by_trial = {ev.record.trial: ev for ev in evals}
        chosen = [(r["what"] + f" (trial {r['trial']})", by_trial[r["trial"]]) for r in adaptation
                  if r["what"] in ("before the change", "right after the change")
                  or r["what"].startswith(f"after {ADAPTATION_STEPS[-1]} ")]
        files["fig_adaptation"] = foot_paths(chosen, lengths, out / "fig_adaptation_foot_paths.png")
    return Report(run, evals, phases, adaptation, agree, tolerance_deg, files)


def default_segment_lengths() -> tuple[float, float]:
    """(thigh, shank) lengths (m) of the simulated model.

    Raises:
        ReportError: if the simulation package is not installed (give --segment-lengths).
    """
    try:
        from quad_sim_driver.model import QuadDimensions
    except ImportError as exc:
        raise ReportError("quad_sim_driver is not installed here, so the segment lengths are unknown: "
                          "give --segment-lengths THIGH_M SHANK_M") from exc
    dim = QuadDimensions()
    return float(dim.thigh_length_m), float(dim.shank_length_m)


def foot_positions(q_hip: np.ndarray, q_knee: np.ndarray, thigh_m: float, shank_m: float,
                   leg: str) -> tuple[np.ndarray, np.ndarray]:
    """Foot position relative to the hip in the leg's plane (see the module docstring).

    Args:
        q_hip, q_knee: joint angles (rad), same shape.
        thigh_m, shank_m: segment lengths (m).
        leg: leg name, for the direction of the body's middle (fore legs: behind the hip).

    Returns:
        (x, z) in metres: x towards the front of the body, z up.
    """
    inward_x = -1.0 if leg.startswith("f") else 1.0  # the body's middle, seen from the hip
    q_hip = np.asarray(q_hip, dtype=np.float64)
    shank = q_hip - np.asarray(q_knee, dtype=np.float64)
    x = inward_x * (thigh_m * np.sin(q_hip) + shank_m * np.sin(shank))
    z = -(thigh_m * np.cos(q_hip) + shank_m * np.cos(shank))
    return x, z


# ---------------------------------------------------------------------------- figures
_PHASE_COLOURS = ("#ffffff", "#fde3c8", "#d9ecd0", "#dde4f3", "#f3dde9")
_TRACE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e")


def _pyplot():
    """matplotlib's pyplot on the Agg backend (no display needed), with the report's style."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
        "xtick.labelsize": 7, "ytick.labelsize": 7, "axes.spines.top": False, "axes.spines.right": False,
        "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.5, "savefig.dpi": 200,
    })
    return plt


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def rmse_boxplot(trials: Sequence[TrialEval], phases: Sequence[PlantPhase], path: Path) -> Path:
    """Box plot of the eight joints' RMSE (deg) per trial, plant phases shaded (the paper's Fig. 4)."""
    plt = _pyplot()
    n = len(trials)
    fig, ax = plt.subplots(figsize=(max(4.5, 0.32 * n + 2.0), 3.0))
    positions = [ev.record.trial for ev in trials]
    data = [ev.rmse_deg for ev in trials]
    spans = []
    for ph in phases[1:] if len(phases) > 1 else []:
        members = [ev.record.trial for ev in trials if ev.phase == ph.index]
        if members:
            spans.append(ax.axvspan(min(members) - 0.5, max(members) + 0.5, lw=0, zorder=0,
                                    color=_PHASE_COLOURS[ph.index % len(_PHASE_COLOURS)],
                                    label=f"plant {ph.label}: {ph.describe()}"))
    if spans:  # below the axis label, so that it never hides a box
        ax.legend(handles=spans, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=1, frameon=False)
    ax.boxplot(data, positions=positions, widths=0.6, patch_artist=True, showfliers=False,
               boxprops={"facecolor": "#c6dbef", "edgecolor": "#08519c", "linewidth": 0.8},
               medianprops={"color": "#08519c", "linewidth": 1.2},
               whiskerprops={"color": "#08519c", "linewidth": 0.8}, capprops={"color": "#08519c", "linewidth": 0.8})
    rng = np.random.default_rng(0)  # jitter of the joints' dots, fixed so figures are reproducible
    for x, values in zip(positions, data, strict=True):
        ax.scatter(x + rng.uniform(-0.15, 0.15, len(values)), values, s=4, color="0.25", zorder=3, lw=0)
    finite = np.concatenate(data)
    finite = finite[np.isfinite(finite) & (finite > 0)]
    if finite.size and finite.max() / max(finite.min(), 1e-9) > 20:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0)
    ax.set_xticks(positions)
    ax.set_xticklabels([str(p) for p in positions])
    ax.set_xlim(min(positions) - 0.7, max(positions) + 0.7)
    ax.set_xlabel("trial (1: maps from babbling alone; k+1: after k refinements)")
    ax.set_ylabel("RMSE per joint (deg)")
    ax.set_title("Joint-angle RMSE over the last half of each trial (8 joints per box)")
    return _save(fig, path)


def joint_tracking(ev: TrialEval, path: Path) -> Path:
    """Measured joint angles against their targets during one trial (the paper's Fig. 5)."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(LEGS), 2, figsize=(7.0, 6.2), sharex=True)
    t = ev.t_s
    t_half = t[ev.last_half][0] if np.any(ev.last_half) else t[-1]
    for li, leg in enumerate(LEGS):
        for ji, j in enumerate(leg_joint_indices(leg)):
            ax = axes[li, ji]
            ax.axvspan(t_half, t[-1], color="0.93", zorder=0, lw=0)
            ax.plot(t, ev.q_desired[:, j] * RAD2DEG, color="k", lw=1.0, ls="--", label="target")
            ax.plot(t, ev.q_measured[:, j] * RAD2DEG, color=_TRACE_COLOURS[0], lw=0.9, label="measured")
            ax.set_title(f"{JOINT_NAMES[j].replace('_', ' ')}   RMSE {ev.rmse_deg[j]:.2f} deg", loc="left")
            if ji == 0:
                ax.set_ylabel("angle (deg)")
    for ax in axes[-1]:
        ax.set_xlabel("time in the trial (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, frameon=False, bbox_to_anchor=(0.5, -0.005))
    fig.suptitle(f"Trial {ev.record.trial} ({_refinements_label(ev.record.trial - 1)}): joint angles and targets; "
                 f"mean RMSE {float(np.mean(ev.rmse_deg)):.2f} deg over the shaded last half", fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return _save(fig, path)


def foot_paths(items: Sequence[tuple[str, TrialEval]], segment_lengths_m: tuple[float, float], path: Path) -> Path:
    """Foot paths in each leg's plane over the last half of the given trials, with the target (Fig. 3)."""
    plt = _pyplot()
    thigh, shank = segment_lengths_m
    fig, axes = plt.subplots(2, 2, figsize=(6.4, 5.6))
    target_ev = items[-1][1]
    for li, leg in enumerate(LEGS):
        ax = axes[li // 2, li % 2]
        h, k = leg_joint_indices(leg)
        sel = target_ev.last_half
        x, z = foot_positions(target_ev.q_desired[sel, h], target_ev.q_desired[sel, k], thigh, shank, leg)
        ax.plot(100 * x, 100 * z, color="0.65", lw=3.0, label="target", zorder=2, solid_capstyle="round")
        for ci, (label, ev) in enumerate(items):
            sel = ev.last_half
            x, z = foot_positions(ev.q_measured[sel, h], ev.q_measured[sel, k], thigh, shank, leg)
            ax.plot(100 * x, 100 * z, color=_TRACE_COLOURS[ci % len(_TRACE_COLOURS)], lw=0.9, label=label,
                    zorder=3 + ci * 0.1)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"leg {leg}")
        ax.set_xlabel("x, towards the front (cm)")
        ax.set_ylabel("z, up from the hip (cm)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(3, len(labels)), frameon=False,
               bbox_to_anchor=(0.5, -0.01))
    fig.suptitle(f"Foot paths over the last half of each trial (thigh {100 * thigh:.1f} cm, "
                 f"shank {100 * shank:.1f} cm)", fontsize=8)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="report", description="Summary and figures of a recorded G2P run, from its bag alone.")
    parser.add_argument("bag", type=Path, help="bag folder (metadata.yaml + .mcap) or a .mcap file")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: BAG/../report)")
    parser.add_argument("--segment-lengths", type=float, nargs=2, metavar=("THIGH_M", "SHANK_M"), default=None,
                        help="leg segment lengths for the foot paths (default: the simulated model's)")
    parser.add_argument("--tolerance-deg", type=float, default=0.05,
                        help="allowed difference between recomputed and published RMSE (deg, plus 2%%)")
    parser.add_argument("--quiet", action="store_true", help="do not print the table")
    args = parser.parse_args(argv)
    if args.segment_lengths is not None and not all(0 < v < 10 for v in args.segment_lengths):
        parser.error("--segment-lengths must be two lengths in metres, each in (0, 10)")
    out = args.out or (args.bag.resolve().parent / "report")
    try:
        rep = make_report(args.bag, out, tuple(args.segment_lengths) if args.segment_lengths else None,
                          args.tolerance_deg)
    except ReportError as exc:
        print(f"[report] ERROR: {exc}", file=sys.stderr)
        return 1
    for w in rep.run.warnings:
        print(f"[report] warning: {w}", file=sys.stderr)
    if not args.quiet:
        print(rep.files["summary_txt"].read_text(), end="")
        if rep.adaptation:
            print("\nAdaptation (mean RMSE over the 8 joints, deg):")
            for r in rep.adaptation:
                print(f"  {r['what']:<48} trial {r['trial']:>3}: {r['rmse_deg_mean']:7.2f}"
                      f"  ({r['ratio_to_before']:.2f} x before)")
    print(f"[report] wrote {', '.join(sorted(p.name for p in rep.files.values()))} to {out}", file=sys.stderr)
    if not rep.agree:
        worst = max(rep.trials, key=lambda e: e.max_diff_deg)
        held = int(np.count_nonzero(worst.last_half))
        print(f"[report] ERROR: the RMSE recomputed from the bag disagrees with the learner's (worst: trial "
              f"{worst.record.trial}, {worst.max_diff_deg:.3f} deg > {rep.tolerance_deg} deg + 2%; the bag holds "
              f"{held} of the {worst.expected_last_half} ticks of its last half): the bag lost messages while "
              f"recording (see the recorder's log); the summary uses what the bag holds", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
