"""Typed results and feedback of the learner's jobs, built from its messages (no rclpy here).

The converters take the generated message objects (``g2p_msgs`` results, feedback and
``TrialResult``) or anything with the same fields, so they test with hand-built messages.
Angles are radians; ``*_deg`` properties give degrees.
"""
from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

JOINTS = ("fl_hip", "fl_knee", "fr_hip", "fr_knee", "hl_hip", "hl_knee", "hr_hip", "hr_knee")


@dataclass(frozen=True)
class Trial:
    """One refinement trial, as the learner scored it (``g2p_msgs/msg/TrialResult``)."""

    trial: int
    """Trial number, counted on across calls (1: the maps trained on babbling alone)."""
    kind: str
    rmse_rad: np.ndarray
    """(8,) per-joint RMSE over the last half of the trial, joint order of docs/interfaces.md."""
    rmse_mean_rad: float
    dataset_size: int
    """Pairs in the data set after this trial's data were added."""
    train_loss: float
    train_seconds: float
    """Wall time of the retraining after the trial."""
    start_s: float
    end_s: float
    """Robot time of the trial's first and last tick."""

    @property
    def rmse_deg(self) -> np.ndarray:
        return np.degrees(self.rmse_rad)

    @property
    def rmse_mean_deg(self) -> float:
        return math.degrees(self.rmse_mean_rad)


@dataclass(frozen=True)
class BabbleResult:
    """The end of a babbling job."""

    samples: int
    """Pairs recorded by babbling (what the maps were trained on)."""
    train_loss: float
    message: str
    trained: bool = True
    """False when a cancelled run was too short to be kept."""
    cancelled: bool = False

    @property
    def train_seconds(self) -> float:
        """The training's wall time, read from the learner's message (``... in 6.77 s``); NaN if absent."""
        found = re.findall(r"\bin (\d+(?:\.\d*)?) s\b", self.message)
        return float(found[-1]) if found else math.nan


@dataclass(frozen=True)
class RefineResult:
    """The end of a refinement job: one :class:`Trial` per completed trial."""

    trials: tuple[Trial, ...]
    message: str
    trials_requested: int = 0
    cancelled: bool = False

    @property
    def rmse_mean_rad(self) -> np.ndarray:
        """(trials,) mean per-joint RMSE of each trial."""
        return np.array([t.rmse_mean_rad for t in self.trials])

    @property
    def rmse_rad(self) -> np.ndarray:
        """(trials, 8) per-joint RMSE of each trial."""
        return np.array([t.rmse_rad for t in self.trials]).reshape(len(self.trials), len(JOINTS))

    @property
    def dataset_size(self) -> int:
        """Pairs in the data set after the last trial (0 if none completed)."""
        return self.trials[-1].dataset_size if self.trials else 0

    @property
    def train_seconds(self) -> float:
        """Wall time of all the retrainings."""
        return float(sum(t.train_seconds for t in self.trials))

    def table(self) -> str:
        """The trials as a text table: trial, mean and per-joint RMSE (deg), data set, training."""
        head = f"{'trial':>5} {'mean':>7} " + " ".join(f"{j:>8}" for j in JOINTS) + f" {'data':>8} {'train s':>7}"
        lines = [head, "-" * len(head)]
        for t in self.trials:
            lines.append(f"{t.trial:>5} {t.rmse_mean_deg:>7.3f} " + " ".join(f"{v:>8.3f}" for v in t.rmse_deg)
                         + f" {t.dataset_size:>8} {t.train_seconds:>7.2f}")
        lines.append("RMSE in degrees, over the last half of each trial.")
        return "\n".join(lines)


@dataclass(frozen=True)
class Feedback:
    """Progress of a running job (either action's feedback)."""

    phase: str
    """``babbling``, ``trial``, ``training`` or ``done``."""
    robot_s_done: float
    robot_s_left: float
    wall_s_left: float | None
    """Estimate of the wall time to the end; None while unknown."""
    trial: int = 0
    """Trial k of ``trials`` within this job (refinement only)."""
    trials: int = 0
    last_rmse_mean_rad: float | None = None
    """Mean RMSE of the last completed trial; None before the first."""


def _stamp_s(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def trial_from_msg(msg: Any) -> Trial:
    """A :class:`Trial` from a ``g2p_msgs/msg/TrialResult``."""
    return Trial(
        trial=int(msg.trial), kind=str(msg.kind), rmse_rad=np.asarray(msg.rmse, dtype=np.float64).copy(),
        rmse_mean_rad=float(msg.rmse_mean), dataset_size=int(msg.dataset_size), train_loss=float(msg.train_loss),
        train_seconds=float(msg.train_seconds), start_s=_stamp_s(msg.start), end_s=_stamp_s(msg.end))


def babble_result(msg: Any, cancelled: bool = False) -> BabbleResult:
    """A :class:`BabbleResult` from a Babbling result or a Babble service response."""
    return BabbleResult(samples=int(msg.samples), train_loss=float(msg.train_loss), message=str(msg.message),
                        trained=bool(getattr(msg, "trained", True)), cancelled=cancelled)


def refine_result(msg: Any, trials_requested: int = 0, cancelled: bool = False) -> RefineResult:
    """A :class:`RefineResult` from a Refinement result or a Refine service response."""
    return RefineResult(trials=tuple(trial_from_msg(r) for r in msg.results), message=str(msg.message),
                        trials_requested=trials_requested, cancelled=cancelled)


def feedback_from_msg(msg: Any) -> Feedback:
    """A :class:`Feedback` from a Babbling or Refinement feedback message."""
    wall = float(msg.wall_s_left)
    last = float(getattr(msg, "last_rmse_mean", math.nan))
    return Feedback(phase=str(msg.phase), robot_s_done=float(msg.robot_s_done), robot_s_left=float(msg.robot_s_left),
                    wall_s_left=wall if wall >= 0 and math.isfinite(wall) else None,
                    trial=int(getattr(msg, "trial", 0)), trials=int(getattr(msg, "trials", 0)),
                    last_rmse_mean_rad=last if math.isfinite(last) else None)


def trials_table(trials: Sequence[Trial]) -> str:
    """:meth:`RefineResult.table` for trials gathered from several jobs."""
    return RefineResult(tuple(trials), "").table()
