"""The trial controller's additions as components: which are built for which settings, the
hooks each acts at, and that the controller without them is the paper's law."""
import numpy as np
import pytest

from g2p_learner import components
from g2p_learner.components import (
    Cocontract,
    IntegralFeedback,
    MeasuredPosition,
    MonotoneHold,
    StuckLegRecovery,
    tick_components,
)
from g2p_learner.inverse_map import InverseMaps, MapConfig
from g2p_learner.presets import preset_settings
from g2p_learner.refinement import FeedbackConfig, TrialController
from g2p_learner.session import LearnerConfig
from g2p_learner.task_memory import Feedforward, TaskMemoryInput
from g2p_learner.tick import HOOKS, TickComponent, overrides

ENDS = np.tile([-1.0, 1.0], (8, 1))


class _Babble:
    def activation(self, t_s):
        return np.full(12, 0.25)


class _Probe(InverseMaps):
    """Maps that answer a constant and record what they are asked."""

    def __init__(self, answer=0.5):
        super().__init__(MapConfig(hidden=2))
        self.seen = []
        self.answer = answer

    def predict(self, x):
        self.seen.append(x.copy())
        return np.full((4, 3), self.answer)


def _level(t):
    return np.full(8, 0.1), np.zeros(8), np.zeros(8)


def _feedforward():
    return Feedforward(np.zeros((64, 8)), 1.0, 0.01)


def _names(fb, **kw):
    return [c.name for c in tick_components(fb, 0.01, **kw)]


def test_the_paper_preset_builds_no_component_and_the_default_its_own():
    paper = LearnerConfig.for_preset("paper").feedback_config()
    assert _names(paper, joint_ends=ENDS, babble=_Babble(), feedforward=None) == []
    default = LearnerConfig().feedback_config()
    assert default.ki > 0  # integral feedback is on, from trial ki_after + 1 (the session zeroes it before)
    assert _names(default, joint_ends=ENDS, babble=_Babble(), feedforward=_feedforward()) == list(components.ORDER)


@pytest.mark.parametrize("setting, name", [
    ({"ki": 0.0}, "integral_feedback"),
    ({"measured_position": False}, "measured_position"),
    ({"monotone_steps": 0}, "monotone_hold"),
    ({"monotone_steps": 1}, "monotone_hold"),
    ({"cocontract": False}, "cocontract"),
    ({"recover": False}, "recovery"),
])
def test_a_component_switched_off_is_not_built(setting, name):
    fb = FeedbackConfig(**{"ki": 500.0, "measured_position": True, **setting})
    built = _names(fb, joint_ends=ENDS, babble=_Babble(), feedforward=_feedforward())
    assert name not in built and len(built) == len(components.ORDER) - 1


def test_without_feedback_only_the_answer_shaping_of_negative_tensions_is_left():
    fb = FeedbackConfig(enabled=False, ki=500.0)
    assert _names(fb, joint_ends=ENDS, babble=_Babble(), feedforward=_feedforward()) == ["cocontract"]
    # The recovery needs the babbling range and a schedule; the task memory its feedforward.
    assert "recovery" not in _names(FeedbackConfig(), joint_ends=None, babble=_Babble())
    assert "task_memory" not in _names(FeedbackConfig())


def test_each_component_overrides_only_its_hooks():
    hooks = {c: {h for h in HOOKS if overrides(c, h)} for c in (
        IntegralFeedback(1.0, 1.0, 0.01), MeasuredPosition(), TaskMemoryInput(_feedforward(), 0.3),
        MonotoneHold(8, 30.0), Cocontract(1e-4), StuckLegRecovery(ENDS, _Babble(), 0.3, 0.5, 2.0, 0.01))}
    assert [sorted(h) for h in hooks.values()] == [
        ["demand", "leg_restarted"], ["inputs"], ["inputs"], ["answer"], ["answer"], ["answer"]]
    assert not any(overrides(TickComponent(), h) for h in HOOKS)


def test_the_core_without_components_is_the_papers_feedback_through_the_maps():
    # The paper's feedback: q''_in = q''_d(t + L) + kv e' + kp e, the maps' answer sent as it is.
    assert preset_settings("paper")["ki"] == 0.0
    fb = FeedbackConfig(ki=0.0, measured_position=False, monotone_steps=0, cocontract=False, recover=False,
                        kp=100.0, kv=10.0, start_blend_s=0.0)
    probe = _Probe(answer=-0.2)
    ctl = TrialController(probe, _level, fb, dt_s=0.01, lead_s=0.0, joint_ends=ENDS, babble=_Babble())
    assert ctl.components == []
    act, _ = ctl.step(0.0, np.full(8, 0.1))
    act, _ = ctl.step(0.01, np.full(8, 0.05))
    e = 0.1 - 0.05
    x = probe.seen[-1]
    np.testing.assert_allclose(x[:, 0], 0.1)  # the desired position, not the measured one
    # kp e plus kv e' (the measured velocity's causal estimate is negative: the legs moved down)
    assert np.all(x[:, 4] > 100.0 * e)
    np.testing.assert_array_equal(act, np.full(12, -0.2))  # no shaping: a negative answer goes out
    assert (ctl.recoveries, ctl.held, ctl.lifted, ctl.feedforward) == (0, 0, 0, None)
    assert ctl.trace_t == [] and ctl.legs_recovering().tolist() == [False] * 4


def test_integral_feedback_adds_the_bounded_integral_and_restarts_with_the_leg():
    fb = FeedbackConfig(kp=0.0, kv=0.0, ki=10.0, integral_limit=0.02, start_blend_s=0.0, measured_position=False,
                        monotone_steps=0, cocontract=False, recover=False)
    probe = _Probe()
    ctl = TrialController(probe, _level, fb, dt_s=0.01, lead_s=0.0)
    integral = ctl.component("integral_feedback")
    for k in range(3):
        ctl.step(0.01 * k, np.zeros(8))  # e = 0.1 each tick
    np.testing.assert_allclose(integral.integral, 0.003)
    np.testing.assert_allclose(probe.seen[-1][:, 4], 10.0 * 0.003)
    for k in range(3, 40):
        ctl.step(0.01 * k, np.zeros(8))
    np.testing.assert_allclose(integral.integral, 0.02)  # held at its limit
    ctl.restart_leg(np.array([0, 1]), 0.4, np.zeros(8), np.full(8, 0.1))
    np.testing.assert_array_equal(integral.integral[[0, 1]], 0.0)
    np.testing.assert_allclose(integral.integral[2:], 0.02)


def test_measured_position_takes_the_measured_pose():
    fb = FeedbackConfig(kp=0.0, kv=0.0, start_blend_s=0.0, measured_position=True, monotone_steps=0,
                        cocontract=False, recover=False)
    probe = _Probe()
    ctl = TrialController(probe, _level, fb, dt_s=0.01, lead_s=0.0)
    ctl.step(0.0, np.full(8, 0.11))
    np.testing.assert_allclose(probe.seen[-1][:, 0], 0.11)
    ctl.step(0.01, np.full(8, 0.5))
    np.testing.assert_allclose(probe.seen[-1][:, 0], 0.5)


def test_the_task_memory_feeds_forward_and_traces_the_demand():
    ff = _feedforward()
    ff.values[:] = 2.0
    fb = FeedbackConfig(kp=100.0, kv=0.0, start_blend_s=0.0, measured_position=False, monotone_steps=0,
                        cocontract=False, recover=False)
    probe = _Probe()
    ctl = TrialController(probe, _level, fb, dt_s=0.01, lead_s=0.0, duration_s=1.0, feedforward=ff)
    assert ctl.feedforward is ff
    ctl.step(0.0, np.full(8, 0.05))
    np.testing.assert_allclose(probe.seen[-1][:, 4], 100.0 * 0.05 + 2.0)
    assert ctl.trace_t == [0.0] and np.allclose(ctl.trace_fb[0], 5.0) and ctl.trace_ok[0].all()
    ctl.step(1.5, np.full(8, 0.05))  # after the trial's duration: fed forward, not traced
    assert len(ctl.trace_t) == 1
    others = [c for c in ctl.components if c.name != "task_memory"]
    ctl.feedforward = None  # the session switching to a condition without a memory
    assert ctl.component("task_memory") is None and ctl.feedforward is None
    assert ctl.components == others  # the same objects, their state kept
    ctl.feedforward = ff
    assert ctl.feedforward is ff and [c.name for c in ctl.components] == ["task_memory", *(c.name for c in others)]


def test_recovery_babbles_a_stuck_leg_free_and_restarts_its_reference():
    fb = FeedbackConfig(kp=0.0, kv=0.0, start_blend_s=0.5, stuck_error=0.2, stuck_time_s=0.05, recover_max_s=0.3,
                        measured_position=False, monotone_steps=0, cocontract=False)
    ctl = TrialController(_Probe(), _level, fb, dt_s=0.01, lead_s=0.0, joint_ends=ENDS, babble=_Babble())
    rec = ctl.component("recovery")
    assert rec is not None
    q = np.full(8, 0.1)
    q[[0, 1]] = 0.9  # leg fl pressed far from its reference (0.1)
    ctl.step(0.0, np.full(8, 0.1))
    for k in range(1, 10):
        act, _ = ctl.step(0.01 * k, q)
    assert ctl.recoveries == 1 and ctl.leg_recoveries.tolist() == [1, 0, 0, 0]
    assert ctl.legs_recovering().tolist() == [True, False, False, False]
    np.testing.assert_allclose(act[:3], 0.25)  # fl's three tendons babble
    assert np.allclose(act[3:], 0.5)  # the other legs follow the maps
    for k in range(10, 41):
        ctl.step(0.01 * k, q)
    # Not back in the inner part of its range: given up after recover_max_s, the leg's reference
    # starts again from where it is, and blends into the task.
    assert not ctl.legs_recovering().any() and ctl.recoveries == 1
    restart = float(ctl._blend_t0[0])
    assert 0.3 < restart < 0.4 and ctl._blend_t0[2:].tolist() == [0.0] * 6
    np.testing.assert_allclose(ctl.reference(restart)[0][[0, 1]], 0.9)
    np.testing.assert_allclose(ctl.reference(restart + 0.5)[0][[0, 1]], 0.1)


def test_the_integral_acts_from_the_trial_after_ki_after():
    from g2p_learner.components.integral_feedback import from_trial

    fb = FeedbackConfig(ki=500.0)
    assert [from_trial(fb, k, 5).ki for k in (1, 5, 6, 15)] == [0.0, 0.0, 500.0, 500.0]
    assert from_trial(fb, 1, 0) is fb
    assert "integral_feedback" not in _names(from_trial(fb, 5, 5))


def test_the_command_delay_slows_the_gains_only_when_there_is_one():
    from g2p_learner.delay import CommandDelay

    fb = FeedbackConfig(kp=400.0, kv=40.0, ki=500.0)
    none = CommandDelay(-1)
    assert none.ticks == 0 and none.feedback(fb, 2) is fb
    two = CommandDelay(2)
    slowed = two.feedback(fb, 2)
    assert (slowed.kp, slowed.kv, slowed.ki) == pytest.approx((200.0, 20.0, 250.0))
    fixed = CommandDelay(3)
    fixed.babbled(np.zeros((10, 8)), np.zeros((10, 12)), np.arange(10) * 0.01, 3, log=print, feedback=lambda: fb)
    assert fixed.ticks == 3 and fixed.estimate is None  # a fixed delay is not estimated
    lines = []
    short = CommandDelay(-1)
    short.babbled(np.zeros((10, 8)), np.zeros((10, 12)), np.arange(10) * 0.01, -1, log=lines.append,
                  feedback=lambda: fb)
    assert short.ticks == 0 and lines and "not estimated" in lines[0]


def test_the_task_memory_gives_a_trial_its_conditions_feedforward_for_the_task():
    from g2p_learner.task_memory import TaskMemory

    mem = TaskMemory()
    args = dict(sample=lambda t: (np.sin(np.atleast_1d(t))[:, None] * np.ones(8), None, None), dt_s=0.01)
    assert mem.for_trial(0.0, 0, 5, period_s=1.0, condition=0, **args) is None  # off
    assert mem.for_trial(0.25, 2, 1, period_s=1.0, condition=0, **args) is None  # before its first trial
    assert mem.for_trial(0.25, 0, 1, period_s=None, condition=0, **args) is None  # no cycle
    ff = mem.for_trial(0.25, 2, 2, period_s=1.0, condition=0, **args)
    assert ff is not None and mem.for_trial(0.25, 2, 3, period_s=1.0, condition=0, **args) is ff
    other = mem.for_trial(0.25, 2, 3, period_s=2.0, condition=0, **args)  # another task: a new memory
    assert other is not ff and mem.by_condition == {0: other}
    assert mem.for_condition(1, other, 0.01) is not other and mem.for_condition(0, other, 0.01) is other
