"""Trial-to-trial memory of a cyclic task: a feedforward on the maps' acceleration input, by phase.

A refinement trial repeats the same cycle several times, and the trials repeat the same task.
Whatever the maps get wrong on that path the position-error feedback makes up for, late and
only in part, every cycle again. The task memory keeps, per joint and per phase of the cycle,
what the feedback had to add to the maps' acceleration input, and adds it to the next trials'
input ahead of time: iterative learning control (Arimoto, Kawamura and Miyazaki 1984) with
the feedback command as its teacher, as in feedback-error learning (Kawato 1987), and a
Q-filter for robustness (Bristow, Tharayil and Alleyne 2006):

    ff_{k+1}(phase) = Q[(1 - leak) ff_k(phase) + gain * fb_k(phase + lead)]

``fb_k`` is the feedback term of trial k averaged over its cycles (ticks of legs that were
recovering, blending back in, or far off their path left out), ``lead`` the ticks between a
command and the error it causes, ``Q`` a circular Gaussian over the phase applied to the whole
feedforward (what the loop cannot follow fades instead of building up), ``leak`` a slow
forgetting that leaves to the maps what they learn: the maps still learn from every trial as
before (the pairs record the activations that were sent and the motion that followed), and a
correction they have taken in would otherwise be counted twice.

The memory belongs to one task (its reference over one cycle is the key: another task, or
the same task with other parameters, starts from zero) and, with the condition library, to
one plant condition.
"""
from __future__ import annotations

import copy
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from g2p_common.names import N_JOINTS
from g2p_learner.tick import LEG_OF_JOINT, Tick, TickComponent, smoothstep


@dataclass(frozen=True)
class MemoryConfig:
    """Settings of the task memory.

    Attributes:
        gain: share of the last trial's feedback term added to the feedforward (0 = off).
        lead_ticks: the feedback of tick i is credited to the feedforward of tick i - lead.
        smooth_s: standard deviation of the Gaussian over the phase (s).
        limit: bound on the feedforward (rad/s^2).
        leak: share of the feedforward forgotten at each update (0 = none).
    """

    gain: float = 0.0
    lead_ticks: int = 2
    smooth_s: float = 0.05
    limit: float = 200.0
    leak: float = 0.0

    def validate(self) -> None:
        if not (np.isfinite(self.gain) and 0.0 <= self.gain <= 1.0):
            raise ValueError(f"task memory gain must be in [0, 1], got {self.gain}")
        if not 0 <= self.lead_ticks <= 50:
            raise ValueError(f"task memory lead must be 0..50 ticks, got {self.lead_ticks}")
        if not (np.isfinite(self.smooth_s) and 0.0 <= self.smooth_s <= 1.0):
            raise ValueError(f"task memory smoothing must be in [0, 1] s, got {self.smooth_s}")
        if not (np.isfinite(self.limit) and self.limit > 0):
            raise ValueError(f"task memory limit must be > 0, got {self.limit}")
        if not (np.isfinite(self.leak) and 0.0 <= self.leak < 1.0):
            raise ValueError(f"task memory leak must be in [0, 1), got {self.leak}")


class Feedforward:
    """The feedforward of one task: ``bins`` values per joint over one period."""

    def __init__(self, key: np.ndarray, period_s: float, dt_s: float) -> None:
        self.period_s = float(period_s)
        self.bins = max(8, round(self.period_s / float(dt_s)))
        self.key = np.asarray(key, dtype=np.float64)
        self.values = np.zeros((self.bins, N_JOINTS))
        self.updates = 0

    @staticmethod
    def task_key(sample, period_s: float, n: int = 64) -> np.ndarray:
        """The task's angles at ``n`` phases of its cycle (what tells one task from another)."""
        grid = np.linspace(0.0, float(period_s), n, endpoint=False)
        return np.asarray(sample(grid)[0], dtype=np.float64)

    def matches(self, key: np.ndarray, period_s: float) -> bool:
        return (abs(period_s - self.period_s) < 1e-9 and key.shape == self.key.shape
                and bool(np.allclose(key, self.key, atol=1e-9)))

    def _index(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = (np.asarray(t_s, dtype=np.float64) % self.period_s) / self.period_s * self.bins
        i0 = np.floor(x).astype(np.int64) % self.bins
        return i0, (i0 + 1) % self.bins, x - np.floor(x)

    def at(self, t_s: float) -> np.ndarray:
        """The feedforward (8,) at time ``t_s`` of a trial (linear between bins)."""
        x = (t_s % self.period_s) / self.period_s * self.bins  # as _index, on one scalar (every tick)
        i0 = math.floor(x) % self.bins
        f = x - math.floor(x)
        return (1.0 - f) * self.values[i0] + f * self.values[(i0 + 1) % self.bins]

    def update(self, t_s: np.ndarray, feedback: np.ndarray, valid: np.ndarray, config: MemoryConfig,
               dt_s: float) -> int:
        """ff <- Q((1 - leak) ff + gain x mean feedback per phase), Q the smoothing; returns the ticks used.

        Args:
            t_s: (n,) tick times of the trial (s from its start).
            feedback: (n, 8) the feedback term added to the acceleration input at each tick.
            valid: (n, 8) ticks that count (the leg following the task, not recovering).
        """
        t_s = np.asarray(t_s, dtype=np.float64)
        fb = np.asarray(feedback, dtype=np.float64)
        ok = np.asarray(valid, dtype=bool) & np.isfinite(fb)
        if t_s.ndim != 1 or fb.shape != (len(t_s), N_JOINTS) or ok.shape != fb.shape:
            raise ValueError(f"task memory: {len(t_s)} times, feedback {fb.shape}, valid {ok.shape}")
        if not ok.any():
            return 0
        i0, i1, f = self._index(t_s - config.lead_ticks * dt_s)
        w = ok.astype(np.float64)
        x = np.where(ok, fb, 0.0)
        total = np.zeros((self.bins, N_JOINTS))
        count = np.zeros((self.bins, N_JOINTS))
        np.add.at(total, i0, (1.0 - f)[:, None] * x)
        np.add.at(total, i1, f[:, None] * x)
        np.add.at(count, i0, (1.0 - f)[:, None] * w)
        np.add.at(count, i1, f[:, None] * w)
        mean = np.where(count > 1e-6, total / np.maximum(count, 1e-6), 0.0)
        # The smoothing (the "Q-filter") acts on the whole feedforward, not only on what is added:
        # what the loop cannot follow (high in the cycle's harmonics, where the command's delay
        # turns the feedback's answer around) then fades instead of building up trial by trial.
        self.values = np.clip(self._smooth((1.0 - config.leak) * self.values + config.gain * mean, config.smooth_s),
                              -config.limit, config.limit)
        self.updates += 1
        return int(ok.any(axis=1).sum())

    def _smooth(self, x: np.ndarray, smooth_s: float) -> np.ndarray:
        sigma = smooth_s / (self.period_s / self.bins)
        return _circular_smooth(x, sigma) if sigma > 0 else x

    @classmethod
    def from_state(cls, state: dict, dt_s: float) -> Feedforward:
        ff = cls(np.asarray(state["key"]), float(state["period_s"]), dt_s)
        values = np.asarray(state["values"], dtype=np.float64)
        if values.shape != (ff.bins, N_JOINTS):
            raise ValueError(f"task memory: {values.shape} values for {ff.bins} bins")
        ff.values = values
        ff.updates = int(state["updates"])
        return ff


class TaskMemory:
    """A learner's task memory between trials: one :class:`Feedforward` per plant condition (the
    condition library's index; 0 without it).

    :meth:`for_trial` gives a trial its feedforward, :meth:`learn` updates it from the trial's
    trace (:class:`TaskMemoryInput`), :meth:`for_condition` picks another condition's when the
    library switches mid-trial.
    """

    def __init__(self) -> None:
        self.by_condition: dict[int, Feedforward] = {}

    def for_trial(self, gain: float, after: int, trials_done: int, sample, period_s: float | None, condition: int,
                  dt_s: float) -> Feedforward | None:
        """This task's memory in ``condition`` (a new, empty one for a task not seen before); None while it is
        off (``gain`` 0), for a task without a period, or in the first ``after`` trials."""
        if gain <= 0 or not period_s or trials_done < after:
            return None
        key = Feedforward.task_key(sample, period_s)
        ff = self.by_condition.get(condition)
        if ff is None or not ff.matches(key, period_s):
            ff = Feedforward(key, period_s, dt_s)
            self.by_condition[condition] = ff
        return ff

    def for_condition(self, condition: int, running: Feedforward, dt_s: float) -> Feedforward:
        """The memory of ``condition`` for the task ``running`` follows (a new one if it has none)."""
        mine = self.by_condition.get(condition)
        return mine if mine is not None and mine.matches(running.key, running.period_s) \
            else Feedforward(running.key, running.period_s, dt_s)

    def learn(self, ctl, ran_in: int, now: int, config: MemoryConfig, dt_s: float) -> tuple[Feedforward, int] | None:
        """Update the memory from a trial's trace, for the condition the trial went to.

        ``ctl`` is the trial's controller, ``ran_in`` the condition that ran the trial, ``now``
        the condition the library holds after it. If the library kept the trial there, its memory
        learns; if it started a new condition, the new one starts from that memory, learned on;
        if the next trial tries a stored condition, that one keeps its own and nothing is
        learned. Ticks of a leg that needed a recovery teach nothing.

        Returns:
            (the memory that learned, the ticks it learned from), or None.
        """
        if not ctl.trace_t:
            return None
        if now != ran_in and now in self.by_condition:
            return None
        ff = ctl.feedforward if now == ran_in else copy.deepcopy(ctl.feedforward)
        ok = np.array(ctl.trace_ok)
        ok &= (ctl.leg_recoveries == 0)[LEG_OF_JOINT][None, :]  # a leg that got stuck teaches nothing
        used = ff.update(np.array(ctl.trace_t), np.array(ctl.trace_fb), ok, config, dt_s)
        self.by_condition[now] = ff
        return ff, used


class TaskMemoryInput(TickComponent):
    """The task memory on a trial's ticks: its feedforward into the maps' acceleration input, and
    the trace of the feedback demand it learns from after the trial (:meth:`Feedforward.update`).

    The feedforward fades in with each joint's start blend (and again after a recovery of its
    leg). A tick is traced as usable while its leg is not recovering, has blended in, and is
    within ``stuck_error`` of its reference.
    """

    name = "task_memory"

    def __init__(self, feedforward: Feedforward, stuck_error: float) -> None:
        self.feedforward = feedforward
        self.stuck_error = float(stuck_error)
        self.trace_t: list[float] = []
        self.trace_fb: list[np.ndarray] = []
        self.trace_ok: list[np.ndarray] = []

    def inputs(self, ctl, tick: Tick) -> None:
        t_s = tick.t_s
        s = ctl.blend_progress(t_s)
        tick.a_in += smoothstep(s) * self.feedforward.at(t_s)
        if t_s < ctl.duration_s:
            free = ~ctl.legs_recovering()[LEG_OF_JOINT] & (np.abs(tick.e) < self.stuck_error)
            self.trace_t.append(t_s)
            self.trace_fb.append(tick.a_fb)
            self.trace_ok.append((s >= 1.0) & free)


def save_memory(path, memory: dict[int, Feedforward]) -> None:
    """Write the task memory of each condition to one .npz file (atomically)."""
    path = Path(path)
    arrays = {}
    for context, ff in memory.items():
        arrays[f"c{int(context)}_key"] = ff.key
        arrays[f"c{int(context)}_values"] = ff.values
        arrays[f"c{int(context)}_meta"] = np.array([ff.period_s, ff.updates], dtype=np.float64)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_memory(path, dt_s: float) -> dict[int, Feedforward]:
    """Read what :func:`save_memory` wrote.

    Raises:
        ValueError: if the file is not a task memory.
    """
    memory = {}
    try:
        with np.load(Path(path)) as z:
            contexts = sorted({int(name[1:].split("_")[0]) for name in z.files})
            for c in contexts:
                period_s, updates = z[f"c{c}_meta"]
                memory[c] = Feedforward.from_state({"key": z[f"c{c}_key"], "values": z[f"c{c}_values"],
                                                    "period_s": period_s, "updates": updates}, dt_s)
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"task memory {path} is unreadable ({exc})") from exc
    return memory


def _circular_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 with wrap-around (the phase is circular)."""
    n = x.shape[0]
    half = min(n // 2, int(np.ceil(4 * sigma)))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    out = np.zeros_like(x)
    for j, w in zip(range(-half, half + 1), k, strict=True):
        out += w * np.roll(x, j, axis=0)
    return out
