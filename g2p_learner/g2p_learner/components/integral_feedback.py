"""Integral feedback: the integral of the position error into the maps' acceleration input.

    a_fb += ki * integral(e),   |integral(e)| <= integral_limit (rad s, against wind-up)

The paper's feedback is proportional and derivative; the integral takes out what a trial's
maps get wrong on average along its path, which the proportional term leaves as a steady
offset. It acts from trial ``ki_after`` + 1 (``feedback.ki_after``, 5 in the default preset):
on the first trials the maps' errors are large and an integral winds up on them. A leg's
integral starts again from zero when its reference does (after a stuck-leg recovery).

Measured (docs/results.md, "Integral feedback from trial 6"; in-process, 300 s of babbling, 15
trials, seeds 1-4): 500 /s^3 from trial 6 took the mean over seeds of the median of trials 11-15
from 0.363 to 0.300 deg on the default plant; better in 3 of 4 changed plants and tasks, 0.06
deg worse on heavy legs. From the first trial it winds legs into their stops.

Settings (group ``feedback``): ``ki`` (1/s^3, 0 = off), ``ki_after``, ``integral_limit``.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from g2p_common.arrays import clip
from g2p_common.names import N_JOINTS
from g2p_learner.tick import Tick, TickComponent


def from_trial(fb, trial: int, ki_after: int):
    """The feedback settings of trial ``trial`` (1-based): no integral in the first ``ki_after`` trials."""
    return fb if trial > ki_after or fb.ki == 0 else replace(fb, ki=0.0)


class IntegralFeedback(TickComponent):
    """``ki`` times the bounded integral of the position error, added to the feedback demand."""

    name = "integral_feedback"

    def __init__(self, ki: float, limit: float, dt_s: float) -> None:
        self.ki = float(ki)
        self.limit = float(limit)
        self.dt_s = float(dt_s)
        self.integral = np.zeros(N_JOINTS)

    def demand(self, ctl, tick: Tick) -> None:
        self.integral = clip(self.integral + tick.e * self.dt_s, -self.limit, self.limit)
        tick.a_fb += self.ki * self.integral

    def leg_restarted(self, ctl, joints: np.ndarray) -> None:
        self.integral[joints] = 0.0
