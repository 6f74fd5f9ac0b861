"""Lifelong learning across plant conditions: a library of inverse maps, one per condition.

Plain G2P appends every trial to one data set and retrains one map per leg. When the body
changes (a weaker motor, heavier legs), the new trials contradict the old ones on the same
path, and the map settles at an average of the two plants, weighted by how much data each
has: it adapts slowly, and when the old body comes back it has partly forgotten it.

With a library (in the spirit of MOSAIC, Haruno, Wolpert and Kawato 2001), the learner keeps
one set of maps per *condition* of the plant. After each trial it asks whether the maps that
ran the trial still predict what was recorded as well as they predicted their own recent
trials: the held-out loss (per leg, the median squared error of the maps on the trial's pairs,
before training on them), against their usual loss. More than ``ratio`` times the usual on any
leg means the plant changed; so does more than half of that when the trial also ran far worse
than the condition's usual trials (``rmse_change`` times their RMSE). Then, if other conditions
are stored, the one that predicts the trial best runs the next trial on trial: if it runs it
about as well as its own trials (``rmse_ratio``), that body is back and its maps go on from
where they were; if not, or with nothing stored, the change is new and a new condition starts.
Training then weighs the current condition's data fully and everything else (the babbling,
other conditions' trials) at ``share`` of that in total, so the maps follow the current body
within a few trials, and another condition's maps are kept as they were, ready when that
body returns. Nothing is deleted: every trial stays in the data set with its label.

:class:`ContextLibrary` holds the labels, the stored maps and the losses; the session asks it
what to do after each trial (:meth:`ContextLibrary.assign`).
"""
from __future__ import annotations

import copy
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from g2p_learner.inverse_map import InverseMaps

TRANSITION = -1
"""Label of the trial that showed a change, when a stored condition was then taken back."""


@dataclass(frozen=True)
class ContextConfig:
    """Settings of the library.

    Attributes:
        enabled: keep a library; off, every trial goes to one condition (the plain append).
        ratio: a trial whose held-out loss under the maps that ran it is more than this times
            their usual loss (median of their condition's last ``memory`` trials) on any leg
            says the plant changed.
        share: total weight of the data of other conditions (babbling of other conditions
            included), as a share of the current condition's, in training.
        max_contexts: most conditions kept; when full, a change that fits no stored condition
            goes on with the condition that ran before it.
        memory: trials of a condition whose held-out losses make its usual loss (and RMSEs its
            usual RMSE).
        rmse_ratio: a stored condition tried after a change is taken back if it ran the trial
            with at most this times its usual RMSE (or predicted it within ``ratio``).
        keep_babble: babbling keeps its own weight (``babble_weight``) in every condition
            instead of belonging to the condition it was recorded in (and counting among the
            other conditions' data for the others). Off by default: on a body with more
            friction the old body's babbling, at its full weight, outweighed the new body's
            first trials and pulled one leg's maps into a divergence with the task memory.
        rmse_change: a trial whose RMSE is more than this times its condition's usual RMSE says
            the plant changed at half the held-out ``ratio`` (0: the held-out loss alone). Maps
            that have adapted to one body and meet another can predict its trial only a few times
            worse than their own while they run it many times worse; a leg stuck at a stop makes
            a bad trial too, but is left out of the held-out loss.
    """

    enabled: bool = False
    ratio: float = 5.0
    share: float = 0.3
    max_contexts: int = 4
    memory: int = 3
    rmse_ratio: float = 1.5
    keep_babble: bool = False
    rmse_change: float = 3.0

    def validate(self) -> None:
        if not (np.isfinite(self.ratio) and self.ratio > 1.0):
            raise ValueError(f"context ratio must be > 1, got {self.ratio}")
        if not 0.0 < self.share <= 1.0:
            raise ValueError(f"context share must be in (0, 1], got {self.share}")
        if not 1 <= self.max_contexts <= 16:
            raise ValueError(f"max_contexts must be in 1..16, got {self.max_contexts}")
        if not 1 <= self.memory <= 100:
            raise ValueError(f"context memory must be in 1..100, got {self.memory}")
        if not (np.isfinite(self.rmse_ratio) and self.rmse_ratio >= 1.0):
            raise ValueError(f"context rmse_ratio must be >= 1, got {self.rmse_ratio}")
        if not (np.isfinite(self.rmse_change) and (self.rmse_change == 0.0 or self.rmse_change >= 1.0)):
            raise ValueError(f"context rmse_change must be 0 (off) or >= 1, got {self.rmse_change}")


@dataclass
class Assignment:
    """What :meth:`ContextLibrary.assign` decided for one trial."""

    context: int
    new: bool = False  # the trial started a new condition
    probe: bool = False  # the plant changed; the next trial tries this stored condition
    recognised: bool = False  # a tried stored condition ran the trial as well as its own: it is back
    ratio: float = float("nan")  # worst leg's held-out loss over the usual loss of the maps that ran it
    worse: float = float("nan")  # the trial's RMSE over its condition's usual RMSE, when that decided a change

    def describe(self) -> str:
        ratio = _evidence(self.ratio, self.worse)
        if self.new:
            return f"plant changed{ratio}: new condition {self.context}"
        if self.probe:
            return f"plant changed{ratio}: next trial tries stored condition {self.context}"
        if self.recognised:
            return f"condition {self.context} recognised{ratio}"
        return f"condition {self.context}{ratio}"


@dataclass
class EarlySwitch:
    """A mid-trial switch to a stored condition, proposed by :meth:`ContextLibrary.propose_early`."""

    context: int  # the stored condition to run the rest of the trial
    ratio: float  # worst leg's held-out loss of the part so far over its maps' usual loss
    maps: InverseMaps  # that condition's maps, ready to run
    backup: dict  # its stored state, to put back if the try fails
    snapshot: dict  # the state of the maps in use, to store
    worse: float = float("nan")  # the part's RMSE over the usual RMSE, when that made the change

    def describe(self) -> str:
        return f"plant changed{_evidence(self.ratio, self.worse)}"


class ContextLibrary:
    """Labels of the data set's segments, the maps of the conditions not in use, their losses."""

    def __init__(self) -> None:
        self.current = 0
        self.labels: list[int] = []  # condition of each data set segment, in order
        self.stored: dict[int, dict] = {}  # maps state of every condition but the current one
        self.losses: dict[int, list[list[float]]] = {0: []}  # per condition: per-leg held-out losses
        self.rmses: dict[int, list[float]] = {0: []}  # per condition: RMSE of the trials its maps ran
        # While a stored condition is tried after a change: the condition that ran before, the
        # tried one's maps as they were, and the segments that went to it on trial.
        self.probe: dict | None = None

    @property
    def count(self) -> int:
        return len(self.losses)

    def label(self) -> None:
        """Label a segment appended outside :meth:`assign` (babbling) with the current condition."""
        self.labels.append(self.current)

    def usual(self, context: int, memory: int) -> np.ndarray | None:
        """Per-leg median held-out loss of the condition's last ``memory`` trials (None before any)."""
        return _recent_median(self.losses.get(context, []), memory)

    def assign(self, maps: InverseMaps, X: np.ndarray, Y: np.ndarray, mask: np.ndarray,
               config: ContextConfig, rmse: float = float("nan"),
               stuck_legs: np.ndarray | None = None) -> tuple[InverseMaps, Assignment]:
        """Decide the condition of a trial just appended (pairs X (4, n, 6), Y (4, n, 3)), run by ``maps``.

        The trial's held-out loss under the maps that ran it, against their usual loss, says
        whether the plant changed. After a change, a stored condition (the one that predicts
        the trial best) runs the next trial: if it runs it about as well as it ran its own
        trials (RMSE within ``rmse_ratio`` of its usual, or held-out loss within ``ratio``),
        that body is back and its maps go on from where they were. If not, or with nothing
        stored, the change is new: a new condition starts, warm-started from whichever maps
        ran their trial after the change better, and the tried condition is put back as it was.
        Only the maps that ran a trial judge it by held-out loss: the activations a trial
        recorded depend on the maps that chose them (three tendons, two joints: the
        co-contraction is theirs), so other maps predict it worse on any plant.

        Args:
            rmse: the trial's mean RMSE (rad), for the judgement of a tried condition.
            stuck_legs: (4,) legs that got stuck in the trial (and babbled free): they are left
                out of the change test unless all legs were, since a stuck leg's record is off
                the task's path whatever the plant (the trial's data are kept all the same).

        Returns:
            (the maps to train and run from now on, the decision). The maps are ``maps``
            itself unless the condition changes.
        """
        seg = len(self.labels)
        self.labels.append(self.current)
        if not config.enabled:
            return maps, Assignment(self.current)
        mask = _some_mask(mask)
        loss, ratio, changed, worse = self._judge(maps, X, Y, mask, config, stuck_legs, rmse)
        probe, self.probe = self.probe, None
        if probe is not None and changed:
            usual_rmse = self.usual_rmse(self.current, config.memory)
            changed = not (usual_rmse is not None and rmse <= config.rmse_ratio * usual_rmse)
        if not changed:
            if probe is not None:
                # Taken back: its usual loss starts again from the next trial. The maps that ran
                # this one are the stored ones, as they were before the change; retrained, they
                # also carry the other condition's trials (at the share) and predict a little
                # worse. Against the old usual the next ordinary trial looked like a change (6.8 x
                # over the graph, against 5.1 x for the return itself), and so it did against this
                # trial's loss too (5.4 and 6.4 x, in-process, with the babbling weighed as the
                # other body's): the next trial is not judged, its loss starts the usual.
                self.losses[self.current] = []
                self._record(None, rmse)
            else:
                self._record(loss, rmse)
            return maps, Assignment(self.current, recognised=probe is not None, ratio=ratio)
        if probe is not None:
            # The tried condition does not fit: put it back as it was; the trials since the change
            # start a new condition (or, with the library full, go to the one that ran before it).
            tried, self.stored[self.current] = maps, probe["backup"]
            before = InverseMaps.from_state(copy.deepcopy(self.stored[probe["from"]]))
            start = tried if rmse < probe["rmse"] else before
            if self.count < config.max_contexts:
                target = max(self.losses) + 1
                self.losses[target], self.rmses[target] = [], []
            else:
                target, start = probe["from"], InverseMaps.from_state(self.stored.pop(probe["from"]))
            for i in (*probe["pending"], seg):
                self.labels[i] = target
            self.current = target
            return start, Assignment(target, new=target != probe["from"], ratio=ratio)
        if self.stored:
            proposal = self._propose(maps, X, Y, mask, ratio)
            out, best = self._start_try(proposal, [seg], rmse), proposal.context
            # The trial that showed the change was run by maps of another body: a tried condition
            # that is taken back keeps it among the other conditions' data (at the share), since a
            # trial gone wrong (legs stuck, babbling free) would otherwise weigh as much as a
            # trial of its own.
            self.labels[seg] = TRANSITION
            return out, Assignment(best, probe=True, ratio=ratio, worse=worse)
        if self.count >= config.max_contexts:
            return maps, Assignment(self.current, ratio=ratio, worse=worse)
        target = max(self.losses) + 1
        self.losses[target], self.rmses[target] = [], []
        self.stored[self.current] = _snapshot(maps)
        self.current = self.labels[seg] = target
        return InverseMaps.from_state(_snapshot(maps)), Assignment(target, new=True, ratio=ratio, worse=worse)

    def propose_early(self, maps: InverseMaps, X: np.ndarray, Y: np.ndarray, mask: np.ndarray,
                      config: ContextConfig, stuck_legs: np.ndarray | None = None,
                      rmse: float = float("nan")) -> EarlySwitch | None:
        """Mid-trial: whether the trial's first part (pairs X, Y), run by ``maps``, shows a change.

        The same test as after a trial (held-out loss against the usual loss of the maps that
        ran it, and ``rmse``, the part's RMSE over the last half of it, against the usual RMSE).
        On a change with conditions stored, the proposal is that the one that predicts the part
        best runs the rest of the trial, which is then its try (:meth:`assign` judges
        it when the trial is appended). The library is not changed here (this may run beside
        the control loop); :meth:`take_early` makes the switch. Without a change, with nothing
        stored or while a condition is being tried: None (a new body is only started after a
        whole trial).
        """
        if not config.enabled or not self.stored or self.probe is not None:
            return None
        mask = _some_mask(mask)
        _, ratio, changed, worse = self._judge(maps, X, Y, mask, config, stuck_legs, rmse)
        if not changed:
            return None
        return self._propose(maps, X, Y, mask, ratio, worse)

    def take_early(self, proposal: EarlySwitch) -> InverseMaps:
        """Make a proposal of :meth:`propose_early` the library's state; returns the maps to run with.

        The session then appends the trial's part before the switch and calls :meth:`pending_part`.
        """
        return self._start_try(proposal, [], float("nan"))

    def pending_part(self, rmse: float) -> None:
        """Label the segment just appended (a trial's part before a switch of :meth:`take_early`) as
        the change's transition, with its RMSE (rad), as :meth:`assign` labels a whole trial."""
        if self.probe is None or self.probe["pending"]:
            raise ValueError("no condition switched to mid-trial")
        self.probe["pending"].append(len(self.labels))
        self.probe["rmse"] = float(rmse)
        self.labels.append(TRANSITION)

    def _judge(self, maps: InverseMaps, X: np.ndarray, Y: np.ndarray, mask: np.ndarray, config: ContextConfig,
               stuck_legs: np.ndarray | None, rmse: float = float("nan")) -> tuple[np.ndarray, float, bool, float]:
        """(per-leg held-out loss, worst judged leg's ratio to the usual, whether the trial says a change,
        the trial's RMSE over the condition's usual if that RMSE made the change, else NaN)."""
        loss = _per_leg_loss(maps, X, Y, mask)
        usual = self.usual(self.current, config.memory)
        judged = np.ones(len(loss), dtype=bool)
        if stuck_legs is not None and not np.all(stuck_legs):
            judged = ~np.asarray(stuck_legs, dtype=bool)
        if usual is None:
            return loss, float("nan"), False, float("nan")
        ratio = float(np.max((loss / np.maximum(usual, 1e-12))[judged]))
        if ratio > config.ratio:
            return loss, ratio, True, float("nan")
        usual_rmse = self.usual_rmse(self.current, config.memory)
        if config.rmse_change > 0 and ratio > config.ratio / 2 and usual_rmse is not None and np.isfinite(rmse):
            worse = rmse / max(usual_rmse, 1e-12)
            if worse > config.rmse_change:
                return loss, ratio, True, worse
        return loss, ratio, False, float("nan")

    def _propose(self, maps: InverseMaps, X: np.ndarray, Y: np.ndarray, mask: np.ndarray,
                 ratio: float, worse: float = float("nan")) -> EarlySwitch:
        """A try of the stored condition that predicts X, Y best, in place of ``maps`` (nothing changed yet)."""
        best, best_maps = self._best_stored(X, Y, mask)
        return EarlySwitch(best, ratio, best_maps, copy.deepcopy(self.stored[best]), _snapshot(maps), worse)

    def _start_try(self, proposal: EarlySwitch, pending: list[int], rmse: float) -> InverseMaps:
        """Make the proposed stored condition the current one, on trial; store the maps it replaces."""
        self.stored.pop(proposal.context)
        self.probe = {"from": self.current, "backup": proposal.backup, "pending": pending, "rmse": float(rmse)}
        self.stored[self.current] = proposal.snapshot
        self.current = proposal.context
        return proposal.maps

    def _best_stored(self, X: np.ndarray, Y: np.ndarray, mask: np.ndarray) -> tuple[int, InverseMaps]:
        """The stored condition whose maps predict X, Y best (summed over legs), and those maps."""
        candidates = {k: InverseMaps.from_state(copy.deepcopy(state)) for k, state in self.stored.items()}
        best = min(candidates, key=lambda k: float(_per_leg_loss(candidates[k], X, Y, mask).sum()))
        return best, candidates[best]

    def _record(self, loss: np.ndarray | None, rmse: float) -> None:
        if loss is not None:
            self.losses[self.current].append([float(v) for v in loss])
        if np.isfinite(rmse):
            self.rmses.setdefault(self.current, []).append(float(rmse))

    def usual_rmse(self, context: int, memory: int) -> float | None:
        """Median RMSE of the last ``memory`` trials the condition's maps ran (None before any)."""
        usual = _recent_median(self.rmses.get(context, []), memory)
        return None if usual is None else float(usual)

    def borrowed_share(self, kinds: list[str], share: float, young_trials: int) -> float:
        """The other conditions' share of the training weight for the current condition.

        What the others' data are for: a condition's own trials cover only the task's path, the
        others' data (their babbling and trials) the space around it. A young condition leans on
        them; one with more than ``young_trials`` trials of its own borrows in proportion less,
        so a body that comes back is not pulled towards the one it was away in; and one that has
        babbling of its own (the body the robot babbled in) borrows nothing beyond
        ``young_trials``: its own data cover that space, and another body's on the same path
        only pull its maps away (the original body back after a change with more friction:
        medians 0.34 / 0.30 deg against 0.25 / 0.24 before it, borrowing 0.3 x 5 / its trials).
        ``young_trials`` 0: always ``share``.

        Args:
            kinds: each segment's kind (``babble`` segments are not trials), in order.
        """
        own = self.own_trials(kinds)
        if young_trials <= 0:
            return share
        if own > young_trials and any(k == "babble" and c == self.current for k, c in zip(kinds, self.labels,
                                                                                         strict=True)):
            return 0.0
        return share * min(1.0, young_trials / max(own, 1))

    def own_trials(self, kinds: list[str]) -> int:
        """Trial segments labelled with the current condition (``kinds``: each segment's kind, in order)."""
        if len(kinds) != len(self.labels):
            raise ValueError(f"{len(self.labels)} condition labels for {len(kinds)} segments")
        return sum(1 for kind, c in zip(kinds, self.labels, strict=True) if kind != "babble" and c == self.current)

    def segment_factors(self, sizes: np.ndarray, base: np.ndarray, share: float,
                        shared: np.ndarray | None = None) -> np.ndarray:
        """Per-leg sample factors (4, n) that give the other conditions ``share`` of the weight.

        Args:
            sizes: training pairs of each segment, in order.
            base: (4, n) sample weights before the library (scheme, babble weight, mask).
            shared: segments that count as the current condition's whatever their label (the
                babbling, with ``keep_babble``).
        """
        if len(self.labels) != len(sizes):
            raise ValueError(f"{len(self.labels)} condition labels for {len(sizes)} segments")
        own_seg = np.array(self.labels) == self.current
        if shared is not None:
            own_seg |= np.asarray(shared, dtype=bool)
        mine = np.repeat(own_seg, sizes.astype(np.int64))[None, :]
        own = (base * mine).sum(axis=1, keepdims=True)
        other = (base * ~mine).sum(axis=1, keepdims=True)
        scale = np.where((own > 0) & (other > 0), np.minimum(1.0, share * own / np.maximum(other, 1e-12)), 1.0)
        return np.where(mine, 1.0, scale)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        torch.save({"current": self.current, "labels": list(self.labels), "stored": self.stored,
                    "losses": {int(k): v for k, v in self.losses.items()},
                    "rmses": {int(k): v for k, v in self.rmses.items()}, "probe": self.probe}, tmp)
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
            lib.rmses = {int(k): [float(x) for x in v] for k, v in state["rmses"].items()}
            lib.probe = state.get("probe")
        except (KeyError, TypeError, ValueError, RuntimeError, EOFError, pickle.UnpicklingError) as exc:
            raise ValueError(f"{path} does not hold a condition library ({exc})") from exc
        if len(lib.labels) != n_segments:
            raise ValueError(f"{path} labels {len(lib.labels)} segments, the data set has {n_segments}")
        return lib


def _evidence(ratio: float, worse: float) -> str:
    """" (held-out loss 3.8x the usual[, RMSE 4.8x the usual])", or "" without a ratio."""
    if not np.isfinite(ratio):
        return ""
    rmse = f", RMSE {worse:.1f}x the usual" if np.isfinite(worse) else ""
    return f" (held-out loss {ratio:.1f}x the usual{rmse})"


def _some_mask(mask: np.ndarray) -> np.ndarray:
    """The mask, with every sample of a leg that has none in it (all at the joint ends)."""
    mask = mask.copy()
    mask[~mask.any(axis=1)] = True
    return mask


def _snapshot(maps: InverseMaps) -> dict:
    """The maps' state, sharing no tensor with them (the optimiser's state_dict shares its moments)."""
    return copy.deepcopy(maps.state())


def _recent_median(values: list, memory: int) -> np.ndarray | None:
    recent = values[-memory:]
    return np.median(np.array(recent), axis=0) if recent else None


def _per_leg_loss(maps: InverseMaps, X: np.ndarray, Y: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per leg, the median over the samples in ``mask`` of the squared error (mean over outputs).

    The median, not the mean: a trial in which a leg got stuck and babbled free for a few
    seconds has samples far off the task's path, where any maps predict worse; the median
    follows how well the maps predict the bulk of the trial.
    """
    err = ((maps.predict_batch(X, clip=False) - Y) ** 2).mean(axis=2)  # (4, n)
    return np.array([np.median(e[m]) for e, m in zip(err, mask, strict=True)])


__all__ = ["Assignment", "ContextConfig", "ContextLibrary"]
