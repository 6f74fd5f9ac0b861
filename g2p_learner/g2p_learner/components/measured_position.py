"""The measured angle as the maps' position input, as a computed-torque law takes it.

The paper feeds the maps the desired kinematics (plus the feedback demand on the acceleration).
A computed-torque controller evaluates the static part of the torque (here, the tendons'
moment arms and the joints' stiffness, which change with the pose) at the pose the leg is
really in. With this component the maps' position input is the measured angle, moved one pairing
lag ahead along the reference's path. (Keeping it within 0.1 or 0.2 rad of the reference was
measured and changed nothing: docs/results.md, "Measurements".)

Measured: the reduced ablation (docs/results.md, "Ablation, reduced"): without it, trial 6 at
0.97 deg against 0.77 on one seed, and trial 1 at 27.7 against 19.5.

Setting (group ``feedback``): ``measured_position`` (on/off).
"""
from __future__ import annotations

from g2p_learner.tick import Tick, TickComponent


class MeasuredPosition(TickComponent):
    """The maps' position input: the reference ahead plus the measured offset from the reference now."""

    name = "measured_position"

    def inputs(self, ctl, tick: Tick) -> None:
        tick.q_in = tick.ahead[0] + (tick.q_meas - tick.ref_now[0])
