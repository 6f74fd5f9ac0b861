"""Train, or continue training, the inverse maps from a recorded bag, without the robot.

    g2p_train_offline BAG --out MAPS_DIR [--resume CHECKPOINT_DIR] [--params-file config/learner.yaml]
                      [-p NAME:=VALUE ...] [--ignore-bag-params] [--learner-node /learner] [--plain]
    (also: python -m g2p_learner.offline_train ...)

The bag (recorded by the recorder or ``ros2 bag record``; also one whose recorder was killed)
must hold ``/quad/joint_states`` and ``/quad/activation``, and for refinement trials
``/g2p/desired`` and ``/g2p/trial_result``. The learner's phases are found in the activations:
a run of ticks answered in mode BABBLE is a babbling run, a run in mode REFINE with one trial
number a trial; each tick's measured angles are the joint state with the tick's stamp. Each
phase becomes exactly the record the live learner kept (tick times from the stamps, angles in
the joint order of ``g2p_common.names``, the activations it sent, the desired angles of trials) and goes through
the live learner's own code, :class:`g2p_learner.session.LearnerSession` (``recorded_phase``
logs the ticks as its ``tick`` does, then ``finish_babble`` and ``finish_trial`` append to the
data set, fit the scaler on babbling, train or retrain warm-started), in the same order.
Same data, same settings and seed: the same maps, weight for weight, as the live run's
checkpoint.

Settings: the learner's defaults, then ``--params-file`` (a ROS parameter file of the
learner), then the values the learner node declared and changed on ``/parameter_events`` as
recorded in the bag (changes apply from the next phase, as live), then ``-p`` (always
wins). A bag whose learner declared its parameters but not one of
``PARAMETERS_WITH_OLD_DEFAULTS`` is trained with the value such a learner had in effect
(``babble_prior`` 0 and ``babble_decay`` 0 for learners that did not declare them). A
phase the live learner did not complete (no trial result, or the bag ends inside it) is
skipped, as the live learner discards it. With ``--resume`` the maps and data set of a
checkpoint are continued; phases already in it (same kind and first tick) are skipped.

Writes a learner checkpoint to ``--out`` (``maps.pt``, ``dataset.npz``, ``progress.json``:
``ros2 run g2p_learner learner --ros-args -p checkpoint_dir:=OUT -p resume:=true`` continues
from it) and prints a table of the phases (ticks, data set size, loss, training time, trial
RMSE recomputed here beside the live one). A progress line on stderr shows how far reading
and training are. Exit status: 0 done, 1 a bad bag, no phase to learn from or an output that
exists (nothing is overwritten), 2 bad arguments.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import yaml

from g2p_common.names import JOINT_NAMES, N_JOINTS, N_TENDONS
from g2p_learner.bag_reader import Bag, BagError, decode
from g2p_learner.param_names import field_name, flatten, param_name
from g2p_learner.session import BABBLE, IDLE, REFINE, LearnerConfig, LearnerSession, RequestError

TOPIC_JOINTS = "/quad/joint_states"
TOPIC_ACTIVATION = "/quad/activation"
TOPIC_DESIRED = "/g2p/desired"
TOPIC_RESULT = "/g2p/trial_result"
TOPIC_PARAMS = "/parameter_events"
# Learner settings a bag's learner may not have declared, with the value such an older learner had
# in effect: a recording that does not declare one is trained with it, giving the maps its learner
# trained.
PARAMETERS_WITH_OLD_DEFAULTS = {"babble_prior": 0.0, "babble_decay": 0.0}
TOPICS = (TOPIC_JOINTS, TOPIC_ACTIVATION, TOPIC_DESIRED, TOPIC_RESULT, TOPIC_PARAMS)
NS = 1_000_000_000
RAD2DEG = 180.0 / math.pi


class OfflineError(RuntimeError):
    """The bag or the arguments cannot give maps; the message says why and what to do."""


# --------------------------------------------------------------------------- progress
class Progress:
    """One progress line on a terminal (rewritten with ``\\r``), or plain lines elsewhere.

    Args:
        stream: where to write (stderr).
        plain: full lines, at most every ``every_s`` seconds, instead of one rewritten line.
    """

    def __init__(self, stream: TextIO = sys.stderr, plain: bool | None = None, every_s: float = 5.0) -> None:
        self.stream = stream
        self.plain = (not stream.isatty()) if plain is None else plain
        self.every_s = every_s
        self._last = 0.0
        self._width = 0

    def show(self, label: str, done: int, total: int, extra: str = "", force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < (self.every_s if self.plain else 0.1):
            return
        self._last = now
        frac = done / total if total > 0 else 1.0
        bar = "#" * int(24 * frac)
        text = f"[offline] {label} [{bar:<24}] {100 * frac:3.0f}% ({done}/{total}){' ' + extra if extra else ''}"
        if self.plain:
            self.stream.write(text + "\n")
        else:
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
        self.stream.flush()

    def done(self) -> None:
        if not self.plain and self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0


# ----------------------------------------------------------------------------- reading
@dataclass
class RecordedPhase:
    """A babbling run or trial found in the bag: its ticks as the live learner saw them."""

    mode: int
    trial: int
    ticks: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    """(t_s, measured q, desired q, activation) per tick, in time order."""
    stamps: list[int] = field(default_factory=list)
    end_stamp_ns: int | None = None
    """Stamp of the first tick after the phase (the live learner ended the phase there)."""
    duration_s: float = 0.0
    kind: str = ""
    feedback: bool = False
    first_log_ns: int = 0
    complete: bool = False
    missing_joints: int = 0
    missing_desired: int = 0
    live_rmse_mean: float | None = None

    @property
    def label(self) -> str:
        return "babbling" if self.mode == BABBLE else f"trial {self.trial}"


@dataclass
class ParamEvent:
    """Settings of the learner node declared or changed at a log time."""

    log_ns: int
    values: dict[str, Any]


@dataclass
class Recording:
    phases: list[RecordedPhase]
    params: list[ParamEvent]
    warnings: list[str]


def _param_value(value: Any) -> Any:
    """Python value of an rcl_interfaces/ParameterValue (None for NOT_SET)."""
    names = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value", 5: "byte_array_value",
             6: "bool_array_value", 7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
    kind = int(value.type)
    if kind not in names:
        return None
    v = getattr(value, names[kind])
    return tuple(v) if kind >= 5 else v


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * NS + int(stamp.nanosec)


def _order(names: Sequence[str], cache: dict) -> np.ndarray | None:
    key = tuple(names)
    if key not in cache:
        cache[key] = (np.array([key.index(j) for j in JOINT_NAMES])
                      if sorted(key) == sorted(JOINT_NAMES) else None)
    return cache[key]


def read_recording(bag: Bag, learner_node: str = "/learner",
                   progress: Progress | None = None) -> Recording:
    """Find the learner's phases (and its settings) in a bag.

    Raises:
        BagError: if the bag is unreadable.
        OfflineError: if it lacks the joint states or activations.
    """
    check = bag.check()
    counts = {t.name: t.message_count for t in check.metadata.topics}
    for needed in (TOPIC_JOINTS, TOPIC_ACTIVATION):
        if not counts.get(needed):
            raise OfflineError(f"bag {bag.path} has no {needed} messages: record the learner's run with the "
                               f"recorder's default topics")
    total = sum(counts.get(t, 0) for t in TOPICS)
    joints: dict[int, np.ndarray] = {}
    desired: dict[int, np.ndarray] = {}
    acts: list[tuple[int, int, int, np.ndarray, int]] = []
    results: dict[int, Any] = {}
    params: list[ParamEvent] = []
    warnings = list(check.warnings)
    bad = {TOPIC_JOINTS: 0, TOPIC_DESIRED: 0, TOPIC_ACTIVATION: 0}
    orders: dict = {}
    node_names = {learner_node, learner_node.lstrip("/")}
    for n, m in enumerate(bag.messages(TOPICS)):
        if progress is not None and n % 2000 == 0:
            progress.show("reading the bag", n, total)
        msg = decode(m)
        if m.topic == TOPIC_JOINTS:
            order = _order(msg.name, orders)
            pos = np.asarray(msg.position, dtype=np.float64)
            if order is None or pos.size != N_JOINTS or not np.all(np.isfinite(pos)):
                bad[m.topic] += 1  # the live learner refused it too (answered IDLE)
                continue
            joints[_stamp_ns(msg.header.stamp)] = pos[order]
        elif m.topic == TOPIC_ACTIVATION:
            a = np.asarray(msg.activation, dtype=np.float64)
            if a.size != N_TENDONS:
                bad[m.topic] += 1
                continue
            acts.append((_stamp_ns(msg.header.stamp), int(msg.mode), int(msg.trial), a, m.log_time_ns))
        elif m.topic == TOPIC_DESIRED:
            order = _order(msg.joint_names, orders)
            pos = np.asarray(msg.position, dtype=np.float64)
            if order is None or pos.size != N_JOINTS:
                bad[m.topic] += 1
                continue
            desired[_stamp_ns(msg.header.stamp)] = pos[order]
        elif m.topic == TOPIC_RESULT:
            results[int(msg.trial)] = msg
        elif m.topic == TOPIC_PARAMS and msg.node in node_names:
            values = {p.name: _param_value(p.value) for p in (*msg.new_parameters, *msg.changed_parameters)}
            values = {k: v for k, v in values.items() if v is not None}
            if values:
                params.append(ParamEvent(m.log_time_ns, values))
    if progress is not None:
        progress.show("reading the bag", total, total, force=True)
        progress.done()
    for topic, k in bad.items():
        if k:
            warnings.append(f"{k} {topic} message(s) malformed (wrong names or lengths) and left out")
    return Recording(_phases(acts, joints, desired, results, warnings), params, warnings)


def _phases(acts, joints, desired, results, warnings) -> list[RecordedPhase]:
    acts.sort(key=lambda a: a[0])
    phases: list[RecordedPhase] = []
    cur: RecordedPhase | None = None
    last_stamp = -1
    for stamp, mode, trial, act, log_ns in acts:
        key = (mode, trial if mode == REFINE else 0)
        if cur is not None and (mode == IDLE or key != (cur.mode, cur.trial if cur.mode == REFINE else 0)):
            cur.complete = True  # the live phase ended at this tick (answered IDLE, or the next phase)
            cur.end_stamp_ns = stamp
            cur = None
        if mode not in (BABBLE, REFINE):
            continue
        if cur is None:
            cur = RecordedPhase(mode=mode, trial=trial, first_log_ns=log_ns)
            phases.append(cur)
            last_stamp = -1
        if stamp <= last_stamp:
            continue  # a stale tick: the live learner answered it but did not record it
        last_stamp = stamp
        q = joints.get(stamp)
        if q is None:
            cur.missing_joints += 1
            continue
        qd = q
        if mode == REFINE:
            qd = desired.get(stamp)
            if qd is None:
                cur.missing_desired += 1
                qd = np.full(N_JOINTS, np.nan)
        cur.ticks.append((stamp * 1e-9, q, qd, act))
        cur.stamps.append(stamp)
    out = []
    for ph in phases:
        if ph.mode == REFINE:
            res = results.get(ph.trial)
            if res is None:
                warnings.append(f"trial {ph.trial}: no /g2p/trial_result in the bag (the live learner did not "
                                f"finish it, or the bag ends first): left out")
                continue
            ph.kind, ph.feedback, ph.live_rmse_mean = str(res.kind), bool(res.feedback), float(res.rmse_mean)
            ph.complete = True
            # The result's end is the trial's last tick before its closing part (if any).
            end = _stamp_ns(res.end)
            after = next((s for s in ph.stamps if s > end), ph.end_stamp_ns)
            if ph.ticks and after is not None:
                ph.duration_s = _duration(ph, after)
        if not ph.complete:
            warnings.append(f"{ph.label}: the bag ends inside it (the live learner had not finished it): left out")
            continue
        if ph.missing_joints:
            warnings.append(f"{ph.label}: {ph.missing_joints} tick(s) have no joint state in the bag; the data "
                            f"differ from the live learner's there")
        if ph.missing_desired:
            warnings.append(f"{ph.label}: {ph.missing_desired} tick(s) have no /g2p/desired in the bag; the "
                            f"recomputed RMSE is not comparable")
        if not ph.ticks:
            warnings.append(f"{ph.label}: no tick with a joint state: left out")
            continue
        if ph.mode == BABBLE and ph.end_stamp_ns is not None:
            ph.duration_s = _duration(ph, ph.end_stamp_ns)
        out.append(ph)
    return out


def _duration(phase: RecordedPhase, end_stamp_ns: int) -> float:
    """The phase's requested duration, as far as the ticks tell: the elapsed time of the first
    tick at or after it (where the live learner's phase, or its trial part, ended).

    Rounded to the microsecond, so that a duration on the tick grid (e.g. 20 s) comes out exact.
    """
    return round(end_stamp_ns * 1e-9 - phase.ticks[0][0], 6)


# ---------------------------------------------------------------------------- settings
def _coerce(name: str, value: Any, default: Any) -> Any:
    try:
        if isinstance(default, bool):
            if isinstance(value, str):
                if value.lower() not in ("true", "false"):
                    raise ValueError(value)
                return value.lower() == "true"
            return bool(value)
        if isinstance(default, tuple):
            seq = value if isinstance(value, (list, tuple)) else yaml.safe_load(str(value))
            if not isinstance(seq, (list, tuple)):
                raise ValueError(value)
            return tuple(type(default[0])(v) for v in seq) if default else tuple(seq)
        if isinstance(default, float):
            return float(value)
        if isinstance(default, int):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        return str(value)
    except (TypeError, ValueError):
        raise OfflineError(f"learner setting {name}: {value!r} is not a valid {type(default).__name__}") from None


def apply_settings(cfg: LearnerConfig, values: dict[str, Any], strict: bool) -> LearnerConfig:
    """Settings with ``values`` applied (unknown names: an error if strict, else ignored).

    A ``preset`` among them is applied first, as the node does: the other values override it.
    """
    preset = values.get("preset")
    if preset is not None and preset != cfg.preset:
        try:
            cfg = cfg.with_preset(str(preset))
        except ValueError as exc:
            raise OfflineError(f"learner setting preset: {exc}") from None
    names = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    changes = {}
    for k, v in flatten(values).items():
        k = field_name(k)
        if k not in names:
            if strict:
                raise OfflineError(f"unknown learner setting {k!r}; settings are: "
                                   f"{', '.join(sorted(param_name(n) for n in names))}")
            continue
        changes[k] = _coerce(k, v, names[k])
    return dataclasses.replace(cfg, **changes)


def _params_file(path: Path, node: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise OfflineError(f"cannot read the parameter file {path}: {exc}") from None
    if not isinstance(data, dict):
        raise OfflineError(f"{path} is not a ROS parameter file")
    for key in (node.lstrip("/"), node, "/**"):
        section = data.get(key)
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            return dict(section["ros__parameters"])
    raise OfflineError(f"{path} has no '{node.lstrip('/')}: ros__parameters:' section")


def _overrides(pairs: Sequence[str]) -> dict[str, Any]:
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition(":=")
        if not sep or not name:
            raise OfflineError(f"-p {pair!r}: expected NAME:=VALUE, e.g. -p seed:=3")
        try:
            out[name] = yaml.safe_load(value)
        except yaml.YAMLError:
            out[name] = value
    return out


# ---------------------------------------------------------------------------- training
@dataclass
class PhaseResult:
    label: str
    ticks: int
    dataset_size: int
    train_loss: float
    train_seconds: float
    rmse_mean: float | None
    live_rmse_mean: float | None
    skipped: str = ""


def train(recording: Recording, base: LearnerConfig, overrides: dict[str, Any], use_bag_params: bool = True,
          resume: Path | None = None, log: Callable[[str], None] = print,
          progress: Progress | None = None) -> tuple[LearnerSession, list[PhaseResult]]:
    """Run the recorded phases through a learner session, as the live learner did.

    Args:
        recording: phases and settings read from the bag.
        base: settings before the bag's (defaults, or a parameter file).
        overrides: settings that always win (``-p``).
        use_bag_params: apply the learner's settings recorded on /parameter_events.
        resume: a checkpoint folder to continue from.

    Returns:
        The session (its maps and data set) and one result per phase.

    Raises:
        OfflineError: for settings that do not validate, or an unreadable checkpoint.
    """
    events = list(recording.params) if use_bag_params else []
    declared = {field_name(name) for ev in events for name in ev.values}
    older = {name: value for name, value in PARAMETERS_WITH_OLD_DEFAULTS.items() if events and name not in declared}
    if older:
        said = ", ".join(f"{k}={v}" for k, v in sorted(older.items()))
        log(f"[offline] the bag's learner did not have these settings: training with {said}, as it did")
        base = apply_settings(base, older, strict=True)

    def settings(upto_ns: int) -> LearnerConfig:
        cfg = base
        for ev in events:
            if ev.log_ns <= upto_ns:
                cfg = apply_settings(cfg, ev.values, strict=False)
        cfg = apply_settings(cfg, overrides, strict=True)
        cfg = dataclasses.replace(cfg, checkpoint_dir="", resume=False)
        try:
            cfg.validate()
        except ValueError as exc:
            raise OfflineError(f"learner settings do not validate: {exc}") from None
        return cfg

    first_ns = recording.phases[0].first_log_ns if recording.phases else 0
    session = LearnerSession(settings(first_ns), log=log)
    if resume is not None:
        try:
            session.load_checkpoint(resume)
        except (FileNotFoundError, ValueError) as exc:
            raise OfflineError(f"cannot continue from {resume}: {exc}") from None
    known = {(s.kind, round(float(s.t_s[0]), 6)) for s in session.dataset.segments if len(s)}
    results = []
    for k, ph in enumerate(recording.phases):
        if progress is not None:
            progress.show("training", k, len(recording.phases), f"{ph.label}, {len(ph.ticks)} ticks", force=True)
        kind = "babble" if ph.mode == BABBLE else "trial"
        n = len(ph.ticks)
        if (kind, round(ph.ticks[0][0], 6)) in known:
            results.append(PhaseResult(ph.label, n, len(session.dataset), math.nan, 0.0, None,
                                       ph.live_rmse_mean, skipped="already in the checkpoint"))
            continue
        cfg = settings(ph.first_log_ns)
        if cfg != session.config:
            session.set_config(cfg)
        # The live learner's own phase record and training steps.
        phase = session.recorded_phase(ph.mode, ph.ticks, ph.duration_s, ph.kind, ph.feedback)
        try:
            if ph.mode == BABBLE:
                out = session.finish_babble(phase)
                results.append(PhaseResult(ph.label, n, out.dataset_size, out.train_loss, out.train_seconds,
                                           None, None))
            else:
                if session.maps is None or not session.maps.trained:
                    results.append(PhaseResult(ph.label, n, len(session.dataset), math.nan, 0.0, None,
                                               ph.live_rmse_mean, skipped="no maps yet (no babbling before it)"))
                    continue
                out = session.finish_trial(phase)
                results.append(PhaseResult(ph.label, n, out.dataset_size, out.train_loss, out.train_seconds,
                                           out.rmse_mean, ph.live_rmse_mean))
        except RequestError as exc:
            results.append(PhaseResult(ph.label, n, len(session.dataset), math.nan, 0.0, None,
                                       ph.live_rmse_mean, skipped=str(exc)))
    if progress is not None:
        progress.show("training", len(recording.phases), len(recording.phases), "done", force=True)
        progress.done()
    return session, results


def _fmt(v: float | None, scale: float = 1.0, spec: str = ".3f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v * scale, spec)


def _table(results: list[PhaseResult]) -> str:
    lines = ["phase       | ticks | data set |     loss | train (s) | RMSE here (deg) | RMSE live (deg)"]
    for r in results:
        if r.skipped:
            lines.append(f"{r.label:<11} | {r.ticks:5d} | skipped: {r.skipped}")
            continue
        lines.append(f"{r.label:<11} | {r.ticks:5d} | {r.dataset_size:8d} | {_fmt(r.train_loss, 1, '.5f'):>8} | "
                     f"{r.train_seconds:9.2f} | {_fmt(r.rmse_mean, RAD2DEG):>15} | "
                     f"{_fmt(r.live_rmse_mean, RAD2DEG):>15}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------- main
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="g2p_train_offline", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", help="bag folder (metadata.yaml + MCAP) or .mcap file of a learner run")
    p.add_argument("--out", required=True, help="folder for the checkpoint to write (must not exist)")
    p.add_argument("--resume", default="", help="checkpoint folder to continue from")
    p.add_argument("--params-file", default="", help="learner parameter file (e.g. config/learner.yaml)")
    p.add_argument("-p", dest="params", action="append", default=[], metavar="NAME:=VALUE",
                   help="learner setting that overrides all others (repeatable)")
    p.add_argument("--ignore-bag-params", action="store_true",
                   help="do not take the learner's settings from /parameter_events in the bag")
    p.add_argument("--learner-node", default="/learner", help="name of the learner node in the bag")
    p.add_argument("--plain", action="store_true", help="progress as plain lines (default when not a terminal)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    out = Path(args.out)
    progress = Progress(plain=True if args.plain else None)
    try:
        if out.exists():
            raise OfflineError(f"output folder {out} exists already: give a new --out (nothing was overwritten)")
        base = LearnerConfig()
        if args.params_file:
            base = apply_settings(base, _params_file(Path(args.params_file), args.learner_node), strict=False)
        overrides = _overrides(args.params)
        apply_settings(base, overrides, strict=True)  # fail on a bad -p before reading the bag
        recording = read_recording(Bag(args.bag), args.learner_node, progress)
        for w in recording.warnings:
            print(f"[WARN] {w}", file=sys.stderr)
        if not recording.phases:
            raise OfflineError(f"bag {args.bag} holds no complete babbling run or trial of the learner")
        used = "the bag's /parameter_events" if recording.params and not args.ignore_bag_params else "none in the bag"
        print(f"[offline] {len(recording.phases)} phase(s) in {args.bag}; learner settings: defaults"
              f"{' + ' + args.params_file if args.params_file else ''} + {used}"
              f"{' + -p ' + ', '.join(overrides) if overrides else ''}", file=sys.stderr)
        session, results = train(recording, base, overrides, not args.ignore_bag_params,
                                 Path(args.resume) if args.resume else None,
                                 log=lambda s: None, progress=progress)
        if session.maps is None or not session.maps.trained:
            raise OfflineError("no maps were trained: the bag has no usable babbling run (see the table)\n"
                               + _table(results))
        session.save_checkpoint(out)
    except (OfflineError, BagError) as exc:
        progress.done()
        print(f"[ERROR] {exc}", file=sys.stderr)
        return 1
    print(_table(results))
    print(f"maps and data set ({len(session.dataset)} pairs, {session.babbles_done} babbling run(s), "
          f"{session.trials_done} trial(s)) written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
