"""One control tick of a refinement trial, and the hooks through which components change it.

The trial controller (:class:`g2p_learner.refinement.TrialController`) computes, at every tick,
the paper's answer: the reference ahead, the position-error feedback demand, the maps' inputs
and the maps' answer. The additions to G2P that act on a tick are
:class:`TickComponent` s; each is built only when it is on, and the controller calls it at
the hooks it defines, in this order:

1. ``demand(ctl, tick)``: add to the feedback's acceleration demand ``tick.a_fb``;
2. ``inputs(ctl, tick)``: change the maps' inputs ``tick.q_in``, ``tick.v_in``, ``tick.a_in``
   (the feedback demand is in ``tick.a_in`` already);
3. ``answer(ctl, tick)``: change the answer ``tick.per_leg`` (4 legs x 3 tensions) or the
   inputs it was taken at, ``tick.x``;
4. ``leg_restarted(ctl, joints)``: a leg's reference starts again from where the leg is (a
   stuck-leg recovery ended); state kept per joint starts again too.

A component that is off is not in the controller's lists, so it costs nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g2p_common.names import LEGS, N_JOINTS, leg_joint_indices, leg_tendon_indices

JOINT_IDX = np.array([leg_joint_indices(leg) for leg in LEGS])  # (4, 2): [hip, knee] of each leg
TENDON_IDX = np.array([leg_tendon_indices(leg) for leg in LEGS])  # (4, 3)
LEG_OF_JOINT = np.empty(N_JOINTS, dtype=np.int64)
LEG_OF_JOINT[JOINT_IDX.ravel()] = np.repeat(np.arange(len(LEGS)), JOINT_IDX.shape[1])


def smoothstep(s):
    """10 s^3 - 15 s^4 + 6 s^5: 0 -> 1 on [0, 1] with zero slope and curvature at both ends."""
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def smoothstep_rates(s, T: float):
    """d/dt and d2/dt2 of :func:`smoothstep` at s = t / T."""
    return 30.0 * s * s * (1.0 - s) ** 2 / T, 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T)


Kinematics = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass
class Tick:
    """What the controller has computed so far in one tick (arrays of 8 joints unless noted).

    Attributes:
        t_s: time since the trial started (s).
        task_now: the task's (q, q', q'') now.
        ref_now: the reference now (the task with the start and closing blends).
        ahead: the reference one pairing lag ahead (what the maps are asked about).
        q_meas, v_meas: the measured angles and their causal velocity estimate.
        e, ev: position and velocity error of the reference now (None without feedback).
        a_fb: the feedback's acceleration demand, added to the acceleration input after the
            ``demand`` hooks (None without feedback).
        q_in, v_in, a_in: the maps' inputs.
        x: (4, 6) the maps' inputs per leg, once the maps were asked.
        per_leg: (4, 3) the maps' answer per leg.
    """

    t_s: float
    task_now: Kinematics
    ref_now: Kinematics
    ahead: Kinematics
    q_meas: np.ndarray
    v_meas: np.ndarray
    q_in: np.ndarray
    v_in: np.ndarray
    a_in: np.ndarray
    e: np.ndarray | None = None
    ev: np.ndarray | None = None
    a_fb: np.ndarray | None = None
    x: np.ndarray | None = None
    per_leg: np.ndarray | None = None


class TickComponent:
    """An addition that acts on a trial's ticks; override the hooks it needs (see the module)."""

    name = ""

    def demand(self, ctl, tick: Tick) -> None:
        pass

    def inputs(self, ctl, tick: Tick) -> None:
        pass

    def answer(self, ctl, tick: Tick) -> None:
        pass

    def leg_restarted(self, ctl, joints: np.ndarray) -> None:
        pass


HOOKS = ("demand", "inputs", "answer", "leg_restarted")


def overrides(component: TickComponent, hook: str) -> bool:
    """Whether ``component`` defines ``hook`` (the base class's does nothing)."""
    return getattr(type(component), hook) is not getattr(TickComponent, hook)
