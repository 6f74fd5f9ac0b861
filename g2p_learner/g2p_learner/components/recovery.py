"""Stuck-leg recovery: a leg pressed against a hard stop babbles free, then blends back into the task.

Near a hard stop the maps have no data (babbling rarely holds a joint there), and a map asked
about such a pose can answer with what pushes the leg further in; the feedback then only
presses harder. With this component (group ``recovery``, with feedback), a leg whose joint stays
farther than ``stuck_error`` (rad) from its reference for ``stuck_time`` (s) babbles, as in
motor babbling, until both its joints are back in the inner 70 % of their babbling range (at
least 0.2 s), or for at most ``max_s``; its reference then starts again from where the leg is
and blends into the task over the start blend. The recovery's ticks are recorded, learned from
and scored like the others.

Measured (docs/results.md, "Measurements", stuck legs): without it, a leg that reaches a stop in
an early trial can stay there for the whole trial, and its data teach the maps nothing new. In the
reduced ablation (one seed, default plant) off gave 0.66 deg in trial 6 against 0.77: to be
judged over seeds and on changed plants.
"""
from __future__ import annotations

import numpy as np

from g2p_learner.dataset import N_LEGS
from g2p_learner.tick import JOINT_IDX, TENDON_IDX, Tick, TickComponent


class StuckLegRecovery(TickComponent):
    """Detect stuck legs, babble them free, and restart their reference (see the module).

    Args:
        joint_ends: (8, 2) the lowest and highest angle of each joint while babbling.
        babble: the babbling schedule to recover with (``activation(t_s)`` -> 12 activations).
        stuck_error, stuck_time_s, max_s, dt_s: see the module.
    """

    name = "recovery"

    def __init__(self, joint_ends: np.ndarray, babble, stuck_error: float, stuck_time_s: float, max_s: float,
                 dt_s: float) -> None:
        ends = np.asarray(joint_ends, dtype=np.float64).reshape(-1, 2)
        span = ends[:, 1] - ends[:, 0]
        self._inner_lo, self._inner_hi = ends[:, 0] + 0.15 * span, ends[:, 1] - 0.15 * span
        self._babble = babble
        self.stuck_error = float(stuck_error)
        self.stuck_time_s = float(stuck_time_s)
        self.max_s = float(max_s)
        self.dt_s = float(dt_s)
        self._stuck_s = np.zeros(N_LEGS)
        self._recover_t0 = np.full(N_LEGS, np.nan)
        self.recoveries = 0
        self.recovery_s = 0.0  # robot time legs spent babbling in recoveries, summed over legs
        self.leg_recoveries = np.zeros(N_LEGS, dtype=np.int64)  # recoveries per leg

    @property
    def recovering(self) -> np.ndarray:
        """(4,) legs babbling in a recovery now."""
        return ~np.isnan(self._recover_t0)

    def answer(self, ctl, tick: Tick) -> None:
        """In place on ``tick.per_leg``; a leg set free restarts its reference (``ctl.restart_leg``)."""
        t_s, q_meas, per_leg = tick.t_s, tick.q_meas, tick.per_leg
        far = np.any(np.abs(tick.e[JOINT_IDX]) > self.stuck_error, axis=1)  # (4,)
        self._stuck_s = np.where(far, self._stuck_s + self.dt_s, 0.0)
        if np.isnan(self._recover_t0).all() and self._stuck_s.max() < self.stuck_time_s:
            return  # no leg recovering and none stuck long enough to start: the loop below would do nothing
        babble = None
        for leg in range(N_LEGS):
            joints = JOINT_IDX[leg]
            if np.isnan(self._recover_t0[leg]):
                if self._stuck_s[leg] < self.stuck_time_s:
                    continue
                self._recover_t0[leg] = t_s
                self.recoveries += 1
                self.leg_recoveries[leg] += 1
            inner = np.all((q_meas[joints] > self._inner_lo[joints]) & (q_meas[joints] < self._inner_hi[joints]))
            elapsed = t_s - self._recover_t0[leg]
            if (inner and elapsed >= 0.2) or elapsed >= self.max_s:
                # Free again (or given up for now): follow the task from here.
                self._recover_t0[leg] = np.nan
                self._stuck_s[leg] = 0.0
                ctl.restart_leg(joints, t_s, q_meas, tick.task_now[0])
                continue
            self.recovery_s += self.dt_s
            if babble is None:
                babble = self._babble.activation(max(t_s, 0.0))
            per_leg[leg] = babble[TENDON_IDX[leg]]
