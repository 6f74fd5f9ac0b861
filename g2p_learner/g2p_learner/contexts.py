"""Lifelong learning across plant conditions: a library of inverse maps, one per condition.

Plain G2P appends every trial to one data set and retrains one map per leg. When the body
changes (a weaker motor, heavier legs), the new trials contradict the old ones on the same
path, and the map settles at an average of the two plants, weighted by how much data each
has: it adapts slowly, and when the old body comes back it has partly forgotten it.

With a library (in the spirit of MOSAIC, Haruno, Wolpert and Kawato 2001), the learner keeps
one set of maps per *condition* of the plant and decides after each trial which condition the
trial came from, by how well each condition's maps predict what was recorded: the held-out
loss (per leg, the median squared error of the maps on the trial's pairs, before training on
them). The trial goes to the condition whose maps predict it best; a stored condition that
wins is taken back as it was. If the current condition wins but predicts the trial much worse
than its own recent trials (``ratio`` times their usual loss, on any leg), the plant has
changed into something new: a new condition starts, warm-started from the maps in use.
Training then weighs the current condition's data fully and everything else (the babbling,
other conditions' trials) at ``share`` of that in total, so the maps follow the current body
within a few trials, and another condition's maps are kept as they were, ready when that
body returns. Nothing is deleted: every trial stays in the data set with its label.

:class:`ContextLibrary` holds the labels, the stored maps and the losses; the session asks it
what to do after each trial (:meth:`ContextLibrary.assign`).
"""
from __future__ import annotations

import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from g2p_learner.inverse_map import InverseMaps


@dataclass(frozen=True)
class ContextConfig:
    """Settings of the library.

    Attributes:
        enabled: keep a library; off, every trial goes to one condition (the plain append).
        ratio: a trial that the current condition's maps predict better than any stored
            condition's, but with a held-out loss more than this times their usual loss (median
            of its last ``memory`` trials) on any leg, starts a new condition.
        share: total weight of the data of other conditions (babbling of other conditions
            included), as a share of the current condition's, in training.
        max_contexts: most conditions kept; when full, a trial goes to the best one.
        memory: trials of a condition whose held-out losses make its usual loss.
    """

    enabled: bool = False
    ratio: float = 5.0
    share: float = 0.1
    max_contexts: int = 4
    memory: int = 3

    def validate(self) -> None:
        if not (np.isfinite(self.ratio) and self.ratio > 1.0):
            raise ValueError(f"context ratio must be > 1, got {self.ratio}")
        if not 0.0 < self.share <= 1.0:
            raise ValueError(f"context share must be in (0, 1], got {self.share}")
        if not 1 <= self.max_contexts <= 16:
            raise ValueError(f"max_contexts must be in 1..16, got {self.max_contexts}")
        if not 1 <= self.memory <= 100:
            raise ValueError(f"context memory must be in 1..100, got {self.memory}")


@dataclass
class Assignment:
    """What :meth:`ContextLibrary.assign` decided for one trial."""

    context: int
    new: bool
    switched: bool
    losses: dict[int, np.ndarray] = field(default_factory=dict)  # per condition, per leg held-out loss
    ratio: float = float("nan")  # worst leg's held-out loss over the chosen condition's usual loss

    def describe(self) -> str:
        what = "new plant condition" if self.new else ("back to condition" if self.switched else "condition")
        ratio = "" if not np.isfinite(self.ratio) else f", held-out loss {self.ratio:.1f}x its usual"
        return f"{what} {self.context}{ratio}"


class ContextLibrary:
    """Labels of the data set's segments, the maps of the conditions not in use, their losses."""

    def __init__(self) -> None:
        self.current = 0
        self.labels: list[int] = []  # condition of each data set segment, in order
        self.stored: dict[int, dict] = {}  # maps state of every condition but the current one
        self.losses: dict[int, list[list[float]]] = {0: []}  # per condition: per-leg held-out losses

    @property
    def count(self) -> int:
        return len(self.losses)

    def label(self) -> None:
        """Label a segment appended outside :meth:`assign` (babbling) with the current condition."""
        self.labels.append(self.current)

    def usual(self, context: int, memory: int) -> np.ndarray | None:
        recent = self.losses.get(context, [])[-memory:]
        return np.median(np.array(recent), axis=0) if recent else None

    def assign(self, maps: InverseMaps, X: np.ndarray, Y: np.ndarray, mask: np.ndarray,
               config: ContextConfig) -> tuple[InverseMaps, Assignment]:
        """Decide the condition of a trial just appended (pairs X (4, n, 6), Y (4, n, 3)).

        Returns:
            (the maps to train and run from now on, the decision). The maps are ``maps``
            itself unless the trial belongs to a stored condition.
        """
        if not config.enabled:
            self.labels.append(self.current)
            return maps, Assignment(self.current, False, False)
        w = mask.copy()
        w[~mask.any(axis=1)] = True
        losses = {self.current: _per_leg_loss(maps, X, Y, w)}
        for k, state in self.stored.items():
            losses[k] = _per_leg_loss(InverseMaps.from_state(state), X, Y, w)
        best = min(losses, key=lambda k: float(losses[k].sum()))
        usual = self.usual(best, config.memory)
        ratio = float(np.max(losses[best] / np.maximum(usual, 1e-12))) if usual is not None else float("nan")
        # A stored condition that predicts the trial better than the current one is taken back
        # as it is; only a trial that the current condition predicts best, and still badly, is new.
        new = best == self.current and usual is not None and ratio > config.ratio and self.count < config.max_contexts
        if new:
            target = max(self.losses) + 1
            self.stored[self.current] = maps.state()
            self.losses[target] = []
            self.current = target
            out = InverseMaps.from_state(maps.state())
        elif best != self.current:
            self.stored[self.current] = maps.state()
            out = InverseMaps.from_state(self.stored.pop(best))
            self.current = best
        else:
            out = maps
        if not new:
            # A new condition's first loss is that of the maps it was copied from; its usual
            # loss starts with its second trial.
            self.losses[self.current].append([float(v) for v in losses[self.current]])
        self.labels.append(self.current)
        return out, Assignment(self.current, new, not new and out is not maps, losses, ratio)

    def segment_factors(self, sizes: np.ndarray, base: np.ndarray, share: float) -> np.ndarray:
        """Per-leg sample factors (4, n) that give the other conditions ``share`` of the weight.

        Args:
            sizes: training pairs of each segment, in order.
            base: (4, n) sample weights before the library (scheme, babble weight, mask).
        """
        if len(self.labels) != len(sizes):
            raise ValueError(f"{len(self.labels)} condition labels for {len(sizes)} segments")
        mine = np.repeat(np.array(self.labels) == self.current, sizes.astype(np.int64))[None, :]
        own = (base * mine).sum(axis=1, keepdims=True)
        other = (base * ~mine).sum(axis=1, keepdims=True)
        scale = np.where((own > 0) & (other > 0), np.minimum(1.0, share * own / np.maximum(other, 1e-12)), 1.0)
        return np.where(mine, 1.0, scale)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        torch.save({"current": self.current, "labels": list(self.labels), "stored": self.stored,
                    "losses": {int(k): v for k, v in self.losses.items()}}, tmp)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | os.PathLike, n_segments: int) -> ContextLibrary:
        """Read a library written by :meth:`save`; without the file, one condition for all segments.

        Raises:
            ValueError: if the file is unreadable or does not match the data set.
        """
        lib = cls()
        path = Path(path)
        if not path.is_file():
            lib.labels = [0] * n_segments
            return lib
        try:
            state = torch.load(path, weights_only=True)
            lib.current = int(state["current"])
            lib.labels = [int(v) for v in state["labels"]]
            lib.stored = {int(k): v for k, v in state["stored"].items()}
            lib.losses = {int(k): [list(map(float, x)) for x in v] for k, v in state["losses"].items()}
        except (KeyError, TypeError, ValueError, RuntimeError, EOFError, pickle.UnpicklingError) as exc:
            raise ValueError(f"{path} does not hold a condition library ({exc})") from exc
        if len(lib.labels) != n_segments:
            raise ValueError(f"{path} labels {len(lib.labels)} segments, the data set has {n_segments}")
        return lib


def _per_leg_loss(maps: InverseMaps, X: np.ndarray, Y: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per leg, the median over the samples in ``mask`` of the squared error (mean over outputs).

    The median, not the mean: a trial in which a leg got stuck and babbled free for a few
    seconds has samples far off the task's path, where any maps predict worse; the median
    follows how well the maps predict the bulk of the trial.
    """
    err = ((maps.predict_batch(X, clip=False) - Y) ** 2).mean(axis=2)  # (4, n)
    return np.array([np.median(e[m]) for e, m in zip(err, mask, strict=True)])


__all__ = ["Assignment", "ContextConfig", "ContextLibrary"]
