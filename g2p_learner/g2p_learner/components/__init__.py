"""The additions to the paper's G2P that act on a refinement trial's ticks.

The trial controller (:mod:`g2p_learner.refinement`) is the paper's: the reference ahead,
position-error feedback, the maps' answer. Each addition here is a
:class:`g2p_learner.tick.TickComponent` in a module of its own, built by :func:`tick_components`
only when its settings switch it on; the controller calls it at its hooks (:mod:`g2p_learner.tick`),
in the order of this list:

- ``integral_feedback`` (:mod:`.integral_feedback`): the integral of the position error in the demand;
- ``measured_position`` (:mod:`.measured_position`): the measured angle as the maps' position input;
- ``task_memory`` (:class:`g2p_learner.task_memory.TaskMemoryInput`): the trial-to-trial feedforward;
- ``monotone_hold`` and ``cocontract`` (:mod:`.answer_shaping`): answers that turn back along
  the demand, or ask for negative tensions;
- ``recovery`` (:mod:`.recovery`): stuck legs babble free.

The additions that act between trials are in their own modules too: the command-delay estimate
(:mod:`g2p_learner.delay`), the task memory's learning (:mod:`g2p_learner.task_memory`), the
condition library (:mod:`g2p_learner.contexts`), ensembles and input clipping of the maps
(:mod:`g2p_learner.inverse_map`), the data's weighting (:mod:`g2p_learner.dataset`).
:mod:`g2p_learner.presets` names every addition with the settings that switch it off and on.
"""
from __future__ import annotations

from g2p_learner.components.answer_shaping import Cocontract, MonotoneHold
from g2p_learner.components.integral_feedback import IntegralFeedback
from g2p_learner.components.measured_position import MeasuredPosition
from g2p_learner.components.recovery import StuckLegRecovery
from g2p_learner.tick import TickComponent

ORDER = ("integral_feedback", "measured_position", "task_memory", "monotone_hold", "cocontract", "recovery")
"""The order in which the controller calls the components at each hook."""


def tick_components(fb, dt_s: float, joint_ends=None, babble=None, feedforward=None) -> list[TickComponent]:
    """The components a trial's settings switch on, in :data:`ORDER`.

    Args:
        fb: the trial's :class:`g2p_learner.refinement.FeedbackConfig`.
        dt_s: the control period (s).
        joint_ends: (8, 2) the joints' babbling range (needed by the recovery).
        babble: the babbling schedule a recovery babbles with (needed by the recovery).
        feedforward: the task memory's :class:`g2p_learner.task_memory.Feedforward` (None = off).
    """
    from g2p_learner.task_memory import TaskMemoryInput

    out: list[TickComponent] = []
    if fb.enabled:
        if fb.ki > 0:
            out.append(IntegralFeedback(fb.ki, fb.integral_limit, dt_s))
        if fb.measured_position:
            out.append(MeasuredPosition())
        if feedforward is not None:
            out.append(TaskMemoryInput(feedforward, fb.stuck_error))
        if fb.monotone_steps > 1:
            out.append(MonotoneHold(fb.monotone_steps, fb.monotone_above))
    if fb.cocontract:
        out.append(Cocontract(fb.cocontract_ridge))
    if fb.enabled and fb.recover and joint_ends is not None and babble is not None:
        out.append(StuckLegRecovery(joint_ends, babble, fb.stuck_error, fb.stuck_time_s, fb.recover_max_s, dt_s))
    return out


__all__ = ["ORDER", "Cocontract", "IntegralFeedback", "MeasuredPosition", "MonotoneHold", "StuckLegRecovery",
           "tick_components"]
