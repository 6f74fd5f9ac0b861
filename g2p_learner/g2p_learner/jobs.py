"""One learning job at a time: what runs, how far it has got, and why it stopped (no ROS).

A job is one babble or refine request, from a service call or an action goal. The learner
node keeps one :class:`JobBoard`; a request takes its one slot or is refused at once with
what holds it, e.g. ``busy: refine running (service /g2p/refine), trial 3 of 15, 41.2 s of
300 s robot time``. A running job is stopped by :meth:`Job.request_stop` (an action's cancel,
a caller that left the graph, a graph that stopped ticking, the node shutting down); the
node then ends the phase under way at the next tick and keeps what was learned before it.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from g2p_learner.session import MAX_TRIALS, RequestError, check_duration

BABBLE_JOB, REFINE_JOB = "babble", "refine"
MIN_KEPT_BABBLE_S = 1.0
"""A babbling run stopped early is trained on if it recorded at least this much robot time (s)."""


class _RunningPhase(Protocol):
    t0_s: float | None  # stamp of the phase's first tick (s of robot time), None before it
    duration_s: float


@dataclass
class Job:
    """A babble or refine request under way, and its progress.

    Args:
        kind: ``babble`` or ``refine``.
        source: where it came from, for messages (``service /g2p/babble``, ``action /g2p/babbling``).
        robot_s_total: robot time the job asked for (s): the babbling run, or all its trials.
        trials: trials asked for (refine; 0 for babble).
    """

    kind: str
    source: str
    robot_s_total: float
    trials: int = 0
    stage: str = "starting"  # babbling, trial, training or done (an action's feedback phase)
    trial: int = 0  # the trial under way, from 1 within the job
    trials_completed: int = 0
    last_rmse_mean: float = math.nan  # rad, of the last completed trial
    robot_s_before: float = 0.0  # robot time of the job's finished phases (s)
    running: _RunningPhase | None = None  # the phase under way
    on_progress: Callable[[], None] | None = None  # called as the job goes (an action's feedback)
    wall_start_s: float = field(default_factory=time.monotonic)
    stop_reason: str | None = None

    def request_stop(self, reason: str) -> None:
        """Ask the job to stop at the next tick; the first reason given is kept."""
        if self.stop_reason is None:
            self.stop_reason = reason

    @property
    def stopping(self) -> bool:
        return self.stop_reason is not None

    def robot_s_done(self, now_s: float | None) -> float:
        """Robot time done so far (s), given the stamp of the latest tick (None before any)."""
        done = self.robot_s_before
        phase = self.running
        if phase is not None and phase.t0_s is not None and now_s is not None:
            done += min(max(now_s - phase.t0_s, 0.0), phase.duration_s)
        return min(done, self.robot_s_total)

    def wall_s_left(self, now_s: float | None, wall_now_s: float | None = None) -> float:
        """Wall-time estimate to the end (s), from the speed so far; -1 while unknown."""
        done = self.robot_s_done(now_s)
        if done < 0.5:
            return -1.0
        wall = (time.monotonic() if wall_now_s is None else wall_now_s) - self.wall_start_s
        return (self.robot_s_total - done) * wall / done

    def describe(self, now_s: float | None) -> str:
        """What runs and how far it has got, in one line."""
        parts = [f"{self.kind} running ({self.source})"]
        if self.kind == REFINE_JOB:
            parts.append(f"trial {max(self.trial, 1)} of {self.trials}")
        if self.stage == "training":
            parts.append("training")
        parts.append(f"{self.robot_s_done(now_s):.1f} s of {self.robot_s_total:g} s robot time")
        return ", ".join(parts)

    def progress(self) -> None:
        if self.on_progress is not None:
            self.on_progress()


class JobBoard:
    """The learner's one job slot.

    Args:
        now_s: gives the stamp of the latest control tick (s of robot time, None before any),
            for the progress in refusal messages.
    """

    def __init__(self, now_s: Callable[[], float | None]) -> None:
        self._now_s = now_s
        self._cond = threading.Condition()
        self._job: Job | None = None

    @property
    def current(self) -> Job | None:
        return self._job

    def take(self, job: Job) -> str | None:
        """Give ``job`` the slot; if another job holds it, return the refusal (``busy: ...``)."""
        with self._cond:
            if self._job is not None:
                return f"busy: {self._job.describe(self._now_s())}"
            self._job = job
        return None

    def release(self, job: Job) -> None:
        with self._cond:
            if self._job is job:
                self._job = None
                self._cond.notify_all()

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no job holds the slot; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self._job is None, timeout_s)


def check_babble(duration_s: float) -> float:
    """A babbling duration (s) as requested, or RequestError saying why it is refused."""
    duration_s = float(duration_s)
    check_duration(duration_s, "babble duration")
    return duration_s


def check_refine(trials: int, trial_duration_s: float, default_s: float) -> tuple[int, float]:
    """(trials, trial duration in s) of a refine request (duration 0 = ``default_s``).

    Raises:
        RequestError: for no trials, too many, or a bad duration.
    """
    n = int(trials)
    if n < 1:
        raise RequestError("trials must be >= 1")
    if n > MAX_TRIALS:
        raise RequestError(f"{n} trials is absurd (more than {MAX_TRIALS}); ask for fewer per call")
    duration_s = float(trial_duration_s)
    if duration_s == 0.0:
        duration_s = float(default_s)
    check_duration(duration_s, "trial duration")
    return n, duration_s


__all__ = ["BABBLE_JOB", "MIN_KEPT_BABBLE_S", "REFINE_JOB", "Job", "JobBoard", "check_babble", "check_refine"]
