"""Presets of the learner, and the additions to the seed paper's G2P as named components.

G2P as the seed paper describes it is: motor babbling; kinematics estimated from the encoder
angles; one small network per leg (6 inputs -> one hidden layer of 6 linear neurons -> 3
activations) trained with Adam on the mean squared error; every trial's data appended to the
data set and the maps retrained warm-started; position-error feedback through the maps in the
trials; the RMSE of the last half of each trial. The ``paper`` preset is that and nothing else.

Everything the learner does beyond it is a :class:`Component`: a named set of settings, with
the value that switches it off (the paper's) and the value it has in the ``default`` preset
(what measures best). A preset is the defaults of :class:`g2p_learner.session.LearnerConfig`
with its settings applied; settings given explicitly override the preset
(:meth:`LearnerConfig.for_preset`, and the node's parameters: ``-p preset:=paper -p hidden:=12``).

The ablation bench (``bench/bench_ablation.py``) runs ``default`` minus each component and
``paper`` plus each component from this table.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

PRESET_NAMES = ("default", "paper")


@dataclass(frozen=True)
class Component:
    """One addition to the paper's G2P, as settings of the learner.

    Attributes:
        name: short name (the ablation table's row label).
        summary: what it does, in one sentence.
        measured: what it was measured to buy (see docs/results.md, "Learning").
        off: the settings that leave it out (the paper's values).
        on: the settings it has in the ``default`` preset (where they differ from
            LearnerConfig's field defaults, which are the ``default`` preset's).
        where: the module that holds its code (relative to the package folder g2p_learner/).
    """

    name: str
    summary: str
    measured: str
    off: Mapping[str, Any]
    on: Mapping[str, Any]
    where: str = ""


COMPONENTS: tuple[Component, ...] = (
    Component(
        "wide_maps", "32 tanh hidden neurons per network instead of the paper's 6 linear ones",
        "paper-size maps with every other addition: 23.2 -> 1.10 deg (median of trials 11-15 8.4); "
        "32 tanh: 5.18 -> 0.27",
        off={"hidden": 6, "hidden_activation": "linear"},
        on={"hidden": 32, "hidden_activation": "tanh"},
        where="inverse_map.py"),
    Component(
        "ensemble", "each leg's map is the mean of 5 networks from their own initial weights and batch order",
        "5 against 1: steadier where the data are thin (60 s goal 214 of 216 with 7, default kept at 5)",
        off={"ensemble": 1}, on={"ensemble": 5},
        where="inverse_map.py"),
    Component(
        "training_schedule", "a floor and cap on optimiser steps per training, a smaller step size after "
        "trial 5, and a decoupled weight decay after babbling that fades with the data",
        "written for short babbling runs, whose maps otherwise stop far from where the data lead them; "
        "alone: the ablation table",
        off={"min_steps_babble": 0, "min_steps_refine": 0, "max_steps_refine": 0, "learning_rate_refine": 0.0,
             "babble_decay": 0.0},
        on={"min_steps_babble": 3000, "min_steps_refine": 300, "max_steps_refine": 600,
            "learning_rate_refine": 1e-3, "babble_decay": 2700.0},
        where="session.py"),
    Component(
        "babble_weight", "babbling samples weigh 0.1 of a trial's in training",
        "alone: the ablation table",
        off={"babble_weight": 1.0}, on={"babble_weight": 0.1},
        where="dataset.py"),
    Component(
        "limit_margin", "samples with a joint within 0.03 rad of its babbling extremes are not trained on",
        "alone: the ablation table",
        off={"limit_margin": 0.0}, on={"limit_margin": 0.03},
        where="dataset.py"),
    Component(
        "input_clipping", "the maps' inputs are clipped to the 1-99 % quantiles of the babbling inputs",
        "alone: the ablation table",
        off={"clip_inputs": False, "clip_quantile": 0.0}, on={"clip_inputs": True, "clip_quantile": 0.01},
        where="inverse_map.py"),
    Component(
        "measured_position", "the maps' position input is the measured angle (computed-torque style)",
        "alone: the ablation table",
        off={"measured_position": False}, on={"measured_position": True},
        where="components/measured_position.py"),
    Component(
        "integral_feedback", "integral of the position error into the acceleration input, from trial 6",
        "alone: the ablation table",
        off={"ki": 0.0}, on={"ki": 500.0},
        where="components/integral_feedback.py"),
    Component(
        "delay_estimation", "the command delay is estimated from each babbling run and the feedback "
        "gains slowed with it",
        "20 ms of command delay, seed 2: trial 15 at 0.71 deg with the slowed gains, 16.7 deg with "
        "the reference plant's",
        off={"delay_ticks": 0}, on={"delay_ticks": -1},
        where="delay.py"),
    Component(
        "recovery", "a leg stuck far from its reference babbles free, then blends back into the task",
        "alone: the ablation table",
        off={"recover": False}, on={"recover": True},
        where="components/recovery.py"),
    Component(
        "answer_shaping", "an answer is held where it stops growing along a large feedback demand, and an "
        "answer asking for a negative tension is replaced by the maps' nearest non-negative one",
        "alone: the ablation table",
        off={"monotone_steps": 0, "cocontract": False}, on={"monotone_steps": 8, "cocontract": True},
        where="components/answer_shaping.py"),
    Component(
        "task_memory", "a share of each trial's feedback, by phase of the cycle, is fed forward in the next "
        "trials (g2p_learner.task_memory)",
        "alone: the ablation table",
        off={"task_memory_gain": 0.0}, on={"task_memory_gain": 0.25},
        where="task_memory.py"),
    Component(
        "condition_library", "one set of maps per plant condition, a change detected from a trial's "
        "record (g2p_learner.contexts); off in both presets",
        "adaptation to a changed plant and back without forgetting (config/experiment_adaptation.yaml)",
        off={"contexts": False}, on={"contexts": True},
        where="contexts.py"),
)
COMPONENT_NAMES = tuple(c.name for c in COMPONENTS)
_BY_NAME = {c.name: c for c in COMPONENTS}

# In the default preset but off there: the library is for runs whose plant changes.
_OFF_IN_DEFAULT = ("condition_library",)


def component(name: str) -> Component:
    """The component called ``name``.

    Raises:
        ValueError: for an unknown name (the message lists the known ones).
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"unknown component {name!r}; components are: {', '.join(COMPONENT_NAMES)}") from None


def preset_settings(name: str) -> dict[str, Any]:
    """The settings a preset changes from LearnerConfig's field defaults.

    Raises:
        ValueError: for an unknown preset.
    """
    if name == "default":
        return {}
    if name == "paper":
        out: dict[str, Any] = {}
        for c in COMPONENTS:
            out.update(c.off)
        return out
    raise ValueError(f"preset must be one of {', '.join(PRESET_NAMES)}, got {name!r}")


def with_component(name: str, on: bool) -> dict[str, Any]:
    """The settings that switch one component on or off."""
    c = component(name)
    return dict(c.on if on else c.off)


def default_in_preset(name: str) -> bool:
    """Whether the component is on in the ``default`` preset."""
    component(name)
    return name not in _OFF_IN_DEFAULT


__all__ = ["COMPONENTS", "COMPONENT_NAMES", "PRESET_NAMES", "Component", "component", "default_in_preset",
           "preset_settings", "with_component"]
