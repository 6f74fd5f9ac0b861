"""The learner's state machine, free of ROS: babble, train, refine, checkpoint.

A :class:`LearnerSession` is driven by control ticks (time stamp + measured angles) and
answers each with 12 activations. Between phases it is IDLE (zero activation). A phase is
armed by :meth:`LearnerSession.begin_babble` or :meth:`LearnerSession.begin_trial`, starts at
the next tick, and ends on the first tick at or after its duration (robot time, from the tick
stamps); the caller then calls :meth:`finish_babble` / :meth:`finish_trial`, which append the
phase's record to the data set and (re)train the maps. Ticks may go on from another thread
while that trains; they are answered IDLE.

The ROS node (``learner_node``) and the in-process pipeline (``pipeline``) both drive this
class, so what is tuned in-process is what runs over the graph.
"""
from __future__ import annotations

import json
import os
import shutil
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from g2p_common.names import N_JOINTS, N_TENDONS
from g2p_learner.babbling import BabbleConfig, BabbleSchedule
from g2p_learner.components.integral_feedback import from_trial as integral_from_trial
from g2p_learner.contexts import ContextConfig, ContextLibrary, EarlySwitch
from g2p_learner.dataset import Dataset, Segment, Smoothing, Weighting
from g2p_learner.delay import CommandDelay, DelayEstimate
from g2p_learner.inverse_map import InverseMaps, MapConfig
from g2p_learner.param_names import param_name
from g2p_learner.presets import PRESET_NAMES, preset_settings
from g2p_learner.refinement import FeedbackConfig, TrialController, TrialLog
from g2p_learner.task_memory import MemoryConfig, TaskMemory, load_memory, save_memory

IDLE, BABBLE, REFINE = 0, 1, 2  # the Activation message's mode constants
MAX_PHASE_S = 3600.0
"""Longest babbling run or trial accepted (s of robot time); longer is taken as a mistake."""
MAX_TRIALS = 1000
CHECKPOINT_FILES = ("maps.pt", "dataset.npz", "progress.json")
CONTEXTS_FILE = "contexts.pt"  # the condition library (older checkpoints have none: one condition)
MEMORY_FILE = "task_memory.npz"  # the task memory per condition (none when it is off or empty)


# Tick times are float seconds from integer stamps, so "the tick at 4 s into a trial" can come
# out as 3.9999999999 s or 4.0000000001 s depending on when the trial started. A trial's ticks
# from its duration on are its closing part, and a phase ends at the first tick at or after its
# end: compared with this tolerance (far below a tick), the tick on the mark is on the far side
# whatever the start, as the offline trainer, which reads the duration back from the stamps,
# assumes.
_TIME_TOLERANCE_S = 1e-6


def _at_or_after(elapsed_s: float, mark_s: float) -> bool:
    """``elapsed_s >= mark_s`` up to the float error of tick times (``_TIME_TOLERANCE_S``)."""
    return elapsed_s >= mark_s - _TIME_TOLERANCE_S


class RequestError(ValueError):
    """A babble or refine request that cannot be carried out; the message says why."""


@dataclass(frozen=True)
class LearnerConfig:
    """Every setting of the learner (the node's ROS parameters, one field each, named by
    :meth:`param_name`: in groups, ``maps.hidden``, ``feedback.kp``, ...).

    The field defaults are the ``default`` preset. ``preset`` names the preset the other
    settings started from: build a config of another preset with :meth:`for_preset` (settings
    given there override the preset); the constructor does not apply it.
    """

    preset: str = field(default="default", metadata={
        "doc": "paper: the seed paper's G2P as written (g2p_learner.presets); default: what measures best; "
               "settings given explicitly override it"})
    seed: int = field(default=0, metadata={"doc": "seed of babbling, weight init and batch order"})
    trial_duration: float = field(default=20.0, metadata={"doc": "default refinement trial length (s)",
                                                          "dynamic": True})
    control_rate: float = field(default=100.0, metadata={"doc": "control tick rate of the driver (Hz)"})
    # babbling
    babble_low: float = field(default=0.0, metadata={"doc": "smallest babbling activation", "dynamic": True})
    babble_high: float = field(default=0.2, metadata={"doc": "largest babbling activation", "dynamic": True})
    babble_scale: tuple[float, ...] = field(default=(1.0, 1.0, 1.0), metadata={
        "doc": "per-tendon factor on the babbling range (m0, m1, m2 of each leg, or 12 values)", "dynamic": True})
    babble_hold: str = field(default="uniform", metadata={"doc": "hold distribution: uniform or exponential",
                                                          "dynamic": True})
    babble_hold_min: float = field(default=0.05, metadata={"doc": "shortest hold (s)", "dynamic": True})
    babble_hold_max: float = field(default=0.5, metadata={"doc": "longest hold (s)", "dynamic": True})
    babble_hold_mean: float = field(default=0.2, metadata={"doc": "mean hold, exponential (s)", "dynamic": True})
    # data
    lag_ticks: int = field(default=2, metadata={"doc": "activation at tick i pairs with kinematics at i+lag"})
    delay_ticks: int = field(default=-1, metadata={
        "doc": "command delay beyond the reference plant's (ticks; -1 = estimated from each babbling run): the "
               "feedback gains slow with it"})
    limit_margin: float = field(default=0.03, metadata={
        "doc": "samples with a joint this close (rad) to its babbling extremes are not trained on"})
    smooth_window: int = field(default=9, metadata={"doc": "Savitzky-Golay window (ticks, odd)"})
    smooth_order: int = field(default=3, metadata={"doc": "Savitzky-Golay polynomial order"})
    weighting: str = field(default="uniform", metadata={"doc": "sample weighting: uniform or recency",
                                                        "dynamic": True})
    weighting_half_life: float = field(default=3.0, metadata={"doc": "recency half-life (segments)",
                                                              "dynamic": True})
    weighting_floor: float = field(default=0.1, metadata={"doc": "recency weight floor", "dynamic": True})
    babble_weight: float = field(default=0.1, metadata={
        "doc": "weight of babbling samples relative to refinement samples", "dynamic": True})
    contexts: bool = field(default=False, metadata={
        "doc": "lifelong learning with one set of maps per plant condition (g2p_learner.contexts)", "dynamic": True})
    context_ratio: float = field(default=5.0, metadata={
        "doc": "held-out loss over its usual, under the maps that ran a trial, that says the plant changed",
        "dynamic": True})
    context_share: float = field(default=0.3, metadata={
        "doc": "weight of other conditions' data as a share of the current one's", "dynamic": True})
    context_share_trials: int = field(default=5, metadata={
        "doc": "the current condition borrows context_share while it has at most this many trials, "
               "in proportion less beyond, and nothing beyond if it has babbling of its own "
               "(0 = always context_share)", "dynamic": True})
    context_young_steps: int = field(default=1500, metadata={
        "doc": "cap on optimiser steps per retraining while the current condition is young (a library of more "
               "than one condition, and at most context_share_trials trials of its own, none with that at 0; "
               "0 = max_steps_refine)",
        "dynamic": True})
    context_check_s: float = field(default=6.0, metadata={
        "doc": "time into a trial (s) at which its first part is checked for a change; on one, a stored condition "
               "runs the rest of the trial (0 = only after each trial)", "dynamic": True})
    max_contexts: int = field(default=4, metadata={"doc": "most plant conditions kept", "dynamic": True})
    context_memory: int = field(default=3, metadata={
        "doc": "trials whose held-out loss (and RMSE) make a condition's usual", "dynamic": True})
    context_rmse_ratio: float = field(default=1.5, metadata={
        "doc": "a stored condition tried after a change is taken back within this times its usual RMSE",
        "dynamic": True})
    context_keep_babble: bool = field(default=False, metadata={
        "doc": "babbling keeps its weight in every condition (false: it belongs to the condition it was "
               "recorded in, and is part of the other conditions' share for the others)",
        "dynamic": True})
    context_rmse_change: float = field(default=3.0, metadata={
        "doc": "a trial run more than this times worse (RMSE) than its condition's usual says the plant changed "
               "at half context_ratio (0 = the held-out loss alone)", "dynamic": True})
    task_memory_gain: float = field(default=0.25, metadata={
        "doc": "trial-to-trial memory of the task (g2p_learner.task_memory): share of a trial's feedback term, by "
               "phase of the cycle, added to the maps' acceleration input of the next trials (0 = off)",
        "dynamic": True})
    task_memory_after: int = field(default=2, metadata={
        "doc": "task memory: used and learned only after this many trials (while the maps change fastest, in "
               "the first trials after babbling, it would count twice what they learn)", "dynamic": True})
    task_memory_lead: int = field(default=2, metadata={
        "doc": "task memory: the feedback of tick i goes to the feedforward of tick i - lead", "dynamic": True})
    task_memory_leak: float = field(default=0.0, metadata={
        "doc": "task memory: share of the feedforward forgotten at each update (0 = none)", "dynamic": True})
    task_memory_smooth: float = field(default=0.05, metadata={
        "doc": "task memory: Gaussian smoothing over the phase (s)", "dynamic": True})
    # maps
    hidden: int = field(default=32, metadata={"doc": "hidden neurons per network of a leg map"})
    ensemble: int = field(default=5, metadata={
        "doc": "networks per leg map, each from its own initial weights and batch order; the map is their mean"})
    hidden_activation: str = field(default="tanh", metadata={"doc": "tanh, sigmoid or relu"})
    output_activation: str = field(default="linear", metadata={"doc": "linear (clipped) or sigmoid"})
    learning_rate: float = field(default=3e-3, metadata={"doc": "Adam step size"})
    learning_rate_refine: float = field(default=1e-3, metadata={
        "doc": "Adam step size of the retrainings after later trials (0 = learning_rate)", "dynamic": True})
    learning_rate_refine_after: int = field(default=5, metadata={
        "doc": "trials retrained at learning_rate before learning_rate_refine takes over", "dynamic": True})
    context_learning_rate_after: int = field(default=0, metadata={
        "doc": "with the condition library holding more than one condition: trials of the current condition "
               "retrained at learning_rate before learning_rate_refine takes over", "dynamic": True})
    batch_size: int = field(default=512, metadata={"doc": "mini-batch size"})
    epochs_babble: int = field(default=60, metadata={"doc": "epochs of the first training"})
    min_steps_babble: int = field(default=3000, metadata={
        "doc": "at least this many optimiser steps in a training after babbling (short babbling runs)"})
    epochs_refine: int = field(default=5, metadata={"doc": "epochs of each retraining", "dynamic": True})
    max_steps_refine: int = field(default=600, metadata={"doc": "cap on steps per retraining (0 = none)",
                                                          "dynamic": True})
    min_steps_refine: int = field(default=300, metadata={
        "doc": "at least this many optimiser steps per retraining, in whole epochs (short babbling runs; 0 = none)",
        "dynamic": True})
    weight_decay: float = field(default=0.0, metadata={"doc": "Adam weight decay"})
    babble_prior: float = field(default=0.0, metadata={
        "doc": "L2 prior on the weights in the training after babbling: Adam weight decay weight_decay + "
               "babble_prior / n over n pairs (1e-4 after 60 s of babbling, 2e-5 after 300 s; 0 = none); "
               "the retrainings after trials take weight_decay alone", "dynamic": True})
    babble_decay: float = field(default=2700.0, metadata={
        "doc": "decoupled (AdamW) weight decay in the training after babbling, min(babble_decay / n, 1) over n "
               "pairs: before every optimiser step the weights are scaled by 1 - learning_rate x that "
               "(0.45 after 60 s of babbling, 0.09 after 300 s; 0 = none); unlike babble_prior's decay it does "
               "not scale with the gradient; the retrainings after trials have none", "dynamic": True})
    train_threads: int = field(default=1, metadata={"doc": "torch threads for training"})
    train_threads_paused: int = field(default=2, metadata={
        "doc": "torch threads for training while the learner has paused the simulation (pause_while_training "
               "with a driver serving /quad/pause): nothing else runs then; same weights, less time", "dynamic": True})
    # refinement
    feedback: bool = field(default=True, metadata={"doc": "position-error feedback in trials", "dynamic": True})
    measured_position: bool = field(default=True, metadata={
        "doc": "feedback: measured angles as the maps' position input (computed-torque style)", "dynamic": True})
    kp: float = field(default=400.0, metadata={"doc": "position error -> acceleration (1/s^2)", "dynamic": True})
    kv: float = field(default=40.0, metadata={"doc": "velocity error -> acceleration (1/s)", "dynamic": True})
    ki: float = field(default=500.0, metadata={"doc": "integral of position error -> acceleration (1/s^3)",
                                             "dynamic": True})
    ki_after: int = field(default=5, metadata={
        "doc": "ki acts only after this many trials of the session (while the maps are poor the integral "
               "winds legs into their stops)", "dynamic": True})
    integral_limit: float = field(default=0.05, metadata={"doc": "bound on the error integral (rad s)",
                                                          "dynamic": True})
    velocity_cutoff_hz: float = field(default=20.0, metadata={"doc": "low-pass of the measured velocity (Hz)",
                                                              "dynamic": True})
    start_blend: float = field(default=2.0, metadata={"doc": "blend from the starting pose into the task (s)",
                                                      "dynamic": True})
    end_blend: float = field(default=2.0, metadata={
        "doc": "after a trial, blend to the task's centre pose over this long (s); held there between trials",
        "dynamic": True})
    recover: bool = field(default=True, metadata={
        "doc": "with feedback: a leg stuck far from its reference babbles free, then blends back into the task",
        "dynamic": True})
    stuck_error: float = field(default=0.3, metadata={"doc": "error that counts as stuck (rad)", "dynamic": True})
    stuck_time: float = field(default=0.5, metadata={"doc": "how long a leg is stuck before it recovers (s)",
                                                     "dynamic": True})
    recover_max: float = field(default=2.0, metadata={"doc": "longest babbling of one recovery (s)",
                                                      "dynamic": True})
    monotone_steps: int = field(default=8, metadata={
        "doc": "with feedback: steps along a large feedback demand at which the maps are evaluated; the answer "
               "is held where it stops growing (0 = off)", "dynamic": True})
    monotone_above: float = field(default=30.0, metadata={
        "doc": "feedback demand (rad/s^2, either joint of a leg) from which monotone_steps looks", "dynamic": True})
    cocontract: bool = field(default=True, metadata={
        "doc": "an answer with a negative tension is replaced by the non-negative one whose joint accelerations, "
               "in the maps' own view (their acceleration slopes), come closest", "dynamic": True})
    cocontract_ridge: float = field(default=1e-4, metadata={
        "doc": "cocontract: weight of the change in tensions against the change in accelerations (relative); "
               "larger stays nearer the maps' answer, very large is the clip", "dynamic": True})
    clip_inputs: bool = field(default=True, metadata={"doc": "clip map inputs to their babbling range"})
    clip_quantile: float = field(default=0.01, metadata={
        "doc": "the clipping range spans these quantiles of the babbling inputs (0 = min..max)"})
    # persistence
    checkpoint_dir: str = field(default="", metadata={"doc": "checkpoint folder ('' = none)"})
    resume: bool = field(default=False, metadata={"doc": "continue from the checkpoint in checkpoint_dir"})

    @classmethod
    def for_preset(cls, preset: str = "default", **overrides):
        """The settings of ``preset`` (``paper`` or ``default``), with ``overrides`` on top.

        Raises:
            ValueError: for an unknown preset.
        """
        return cls(**{**preset_settings(preset), "preset": preset, **overrides})

    @staticmethod
    def param_name(name: str) -> str:
        """The ROS parameter name of the field ``name`` (``hidden`` -> ``maps.hidden``; g2p_learner.param_names)."""
        return param_name(name)

    def with_preset(self, preset: str):
        """These settings with ``preset``'s applied on top (what the node does first with ``-p preset:=``).

        Raises:
            ValueError: for an unknown preset.
        """
        return replace(self, preset=preset, **preset_settings(preset))

    # ------------------------------------------------------------------ derived settings
    def babble(self) -> BabbleConfig:
        return BabbleConfig(self.babble_low, self.babble_high, self.babble_hold, self.babble_hold_min,
                            self.babble_hold_max, self.babble_hold_mean, self.babble_scale)

    def maps(self) -> MapConfig:
        return MapConfig(hidden=self.hidden, ensemble=self.ensemble, hidden_activation=self.hidden_activation,
                         output_activation=self.output_activation, learning_rate=self.learning_rate,
                         batch_size=self.batch_size, epochs_babble=self.epochs_babble,
                         epochs_refine=self.epochs_refine, max_steps_refine=self.max_steps_refine,
                         weight_decay=self.weight_decay,
                         threads=self.train_threads, clip_inputs=self.clip_inputs,
                         clip_quantile=self.clip_quantile)

    def feedback_config(self) -> FeedbackConfig:
        return FeedbackConfig(self.feedback, self.measured_position,
                              self.kp, self.kv, self.ki, self.integral_limit, self.velocity_cutoff_hz,
                              self.start_blend, self.end_blend, self.recover, self.stuck_error,
                              self.stuck_time, self.recover_max, self.monotone_steps, self.monotone_above,
                              self.cocontract, self.cocontract_ridge)

    def memory_config(self) -> MemoryConfig:
        return MemoryConfig(self.task_memory_gain, self.task_memory_lead, self.task_memory_smooth,
                            leak=self.task_memory_leak)

    def smoothing(self) -> Smoothing:
        return Smoothing(self.smooth_window, self.smooth_order)

    def weighting_config(self) -> Weighting:
        return Weighting(self.weighting, self.weighting_half_life, self.weighting_floor, self.babble_weight)

    def context_config(self) -> ContextConfig:
        return ContextConfig(self.contexts, self.context_ratio, self.context_share, self.max_contexts,
                             self.context_memory, self.context_rmse_ratio, self.context_keep_babble,
                             self.context_rmse_change)

    def validate(self) -> None:
        """Raise ValueError with the reason for any setting that cannot work."""
        if self.preset not in PRESET_NAMES:
            raise ValueError(f"preset must be one of {', '.join(PRESET_NAMES)}, got {self.preset!r}")
        self.memory_config().validate()
        if not 0 < self.trial_duration <= MAX_PHASE_S:
            raise ValueError(f"trial_duration must be in (0, {MAX_PHASE_S:g}] s, got {self.trial_duration}")
        if not 1.0 <= self.control_rate <= 5000.0:
            raise ValueError(f"control_rate must be in [1, 5000] Hz, got {self.control_rate}")
        if not 0 <= self.limit_margin <= 0.5:
            raise ValueError(f"limit_margin must be in [0, 0.5] rad, got {self.limit_margin}")
        if not (np.isfinite(self.babble_prior) and 0 <= self.babble_prior <= 100):
            raise ValueError(f"babble_prior must be in [0, 100], got {self.babble_prior}")
        if not (np.isfinite(self.babble_decay) and 0 <= self.babble_decay <= 1e6):
            raise ValueError(f"babble_decay must be in [0, 1e6], got {self.babble_decay}")
        if not self.weight_decay < 0.5:
            raise ValueError(f"weight_decay must be < 0.5, got {self.weight_decay}")
        if not 0 <= self.min_steps_babble <= 1_000_000:
            raise ValueError(f"min_steps_babble must be in 0..1000000, got {self.min_steps_babble}")
        if not 0 <= self.min_steps_refine <= 1_000_000:
            raise ValueError(f"min_steps_refine must be in 0..1000000, got {self.min_steps_refine}")
        if not 1 <= self.train_threads_paused <= 64:
            raise ValueError(f"train_threads_paused must be in 1..64, got {self.train_threads_paused}")
        if not 0 <= self.lag_ticks <= 50:
            raise ValueError(f"lag_ticks must be in 0..50, got {self.lag_ticks}")
        if not -1 <= self.delay_ticks <= 50:
            raise ValueError(f"delay_ticks must be in -1..50 (-1 = estimated from babbling), got {self.delay_ticks}")
        if not (np.isfinite(self.context_check_s) and 0 <= self.context_check_s <= MAX_PHASE_S):
            raise ValueError(f"context_check_s must be in [0, {MAX_PHASE_S:g}] s, got {self.context_check_s}")
        if not 0 <= self.context_share_trials <= 10_000:
            raise ValueError(f"context_share_trials must be in 0..10000, got {self.context_share_trials}")
        if not 0 <= self.context_young_steps <= 1_000_000:
            raise ValueError(f"context_young_steps must be in 0..1000000, got {self.context_young_steps}")
        if not (np.isfinite(self.learning_rate_refine) and 0 <= self.learning_rate_refine < 1):
            raise ValueError(f"learning_rate_refine must be in [0, 1), got {self.learning_rate_refine}")
        if not 0 <= self.ki_after <= 10_000:
            raise ValueError(f"ki_after must be in 0..10000, got {self.ki_after}")
        if not 0 <= self.learning_rate_refine_after <= 10_000:
            raise ValueError(f"learning_rate_refine_after must be in 0..10000, got {self.learning_rate_refine_after}")
        if self.resume and not self.checkpoint_dir:
            raise ValueError("resume needs checkpoint_dir: the folder of the checkpoint to continue from")
        self.babble().validate()
        self.maps().validate()
        self.feedback_config().validate()
        self.smoothing().validate()
        self.weighting_config().validate()
        self.context_config().validate()


@dataclass
class TrialOutcome:
    """The result of one refinement trial (what TrialResult carries)."""

    trial: int
    kind: str
    start_s: float
    end_s: float
    rmse: list[float]
    rmse_mean: float
    dataset_size: int
    train_loss: float
    train_seconds: float
    feedback: bool
    samples: int
    recoveries: int = 0
    recovery_s: float = 0.0
    context: int = 0
    held: int = 0  # leg-ticks whose answer was held where it stopped growing (monotone_steps)
    lifted: int = 0  # leg-ticks whose negative tensions were replaced by the nearest non-negative answer (cocontract)


@dataclass
class BabbleOutcome:
    samples: int
    dataset_size: int
    train_loss: float
    train_seconds: float
    start_s: float
    end_s: float


class _Phase:
    """A running babble or trial: its start, duration and what it records."""

    def __init__(self, mode: int, duration_s: float) -> None:
        self.mode = mode
        self.duration_s = duration_s
        self.t0_s: float | None = None
        self.log = TrialLog()
        self.done = threading.Event()
        self.end_s: float | None = None
        self.babble: BabbleSchedule | None = None
        self.controller: TrialController | None = None
        self.kind = ""
        self.feedback = False
        self.log_last_elapsed = -1.0
        self.closing = TrialLog()
        self.closing_s = 0.0
        self.last_act = np.zeros(N_TENDONS)
        self.check_at_s: float | None = None  # when the condition library looks at the trial so far
        self.check: threading.Thread | None = None  # that look, beside the control loop
        self.proposal: EarlySwitch | None = None  # its outcome: a stored condition for the rest
        self.switch_tick: int | None = None  # ticks of the trial (and closing) before the switch
        self.switch_rmse = float("nan")  # mean RMSE (rad) of the last half of the part before the check
        self.memory_context = 0  # the condition whose task memory ran the trial


class LearnerSession:
    """Babbling, maps, data and trials of one learner.

    Args:
        config: the learner's settings (validated here).
        log: function taking one progress line (the node passes its logger).

    Raises:
        ValueError: for invalid settings.
    """

    def __init__(self, config: LearnerConfig, log: Callable[[str], None] = print) -> None:
        config.validate()
        self.config = config
        self.log = log
        # Command delay beyond the reference plant's, in ticks: fixed by the settings, or
        # measured from each babbling run (g2p_learner.delay).
        self.command_delay = CommandDelay(config.delay_ticks)
        self.dataset = Dataset(config.lag_ticks, config.smoothing(), config.limit_margin)
        self.maps: InverseMaps | None = None
        self.contexts = ContextLibrary()
        self.task_memory = TaskMemory()  # per condition
        self.trials_done = 0
        self.outcomes: list[TrialOutcome] = []
        self.babbles_done = 0
        self._lock = threading.Lock()
        self._phase: _Phase | None = None
        self.ticks = 0
        self.stale_ticks = 0
        self.hold_activation: np.ndarray | None = None
        # The mid-trial look of the condition library runs in a thread of its own, so that the
        # control loop does not wait for it (tens of ms); the in-process rig runs it inline, for
        # runs that repeat tick for tick.
        self.background_checks = True

    # ------------------------------------------------------------------ settings
    def set_config(self, config: LearnerConfig) -> None:
        """Take new settings at run time (only the dynamic ones change behaviour mid-run)."""
        config.validate()
        if self.maps is not None:
            self.maps.set_config(config.maps())
        self.dataset.limit_margin_rad = config.limit_margin
        self.config = config

    @property
    def delay_ticks(self) -> int:
        """The command delay in use, in ticks beyond the reference plant's (g2p_learner.delay)."""
        return self.command_delay.ticks

    @delay_ticks.setter
    def delay_ticks(self, ticks: int) -> None:
        self.command_delay.ticks = int(ticks)

    @property
    def delay(self) -> DelayEstimate | None:
        """The last babbling run's delay estimate (None: none made)."""
        return self.command_delay.estimate

    @property
    def memory(self) -> dict:
        """The task memory per condition (g2p_learner.task_memory.Feedforward by condition index)."""
        return self.task_memory.by_condition

    @memory.setter
    def memory(self, by_condition: dict) -> None:
        self.task_memory.by_condition = by_condition

    def feedback_config(self) -> FeedbackConfig:
        """The trials' feedback settings, with the gains slowed for a delay beyond the reference's."""
        return self.command_delay.feedback(self.config.feedback_config(), self.config.lag_ticks)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.config.control_rate

    @property
    def busy(self) -> bool:
        return self._phase is not None

    # ------------------------------------------------------------------ arming phases
    def begin_babble(self, duration_s: float, seed: int) -> _Phase:
        """Arm a babbling run of ``duration_s`` s of robot time, starting at the next tick.

        Raises:
            RequestError: for a non-positive or absurd duration, or while another phase runs.
        """
        check_duration(duration_s, "babble duration")
        self.release_hold()
        phase = _Phase(BABBLE, float(duration_s))
        phase.babble = BabbleSchedule(N_TENDONS, self.config.babble(), int(seed))
        self._arm(phase)
        return phase

    def begin_trial(self, duration_s: float, sample, kind: str, period_s: float | None = None) -> _Phase:
        """Arm a refinement trial following ``sample`` (t_s -> q, q', q'').

        ``period_s`` (the task's period) gives the centre pose the trial closes on; without it
        the trial ends at the task's last pose.

        Raises:
            RequestError: before any babbling, for a bad duration, or while another phase runs.
        """
        if self.maps is None or not self.maps.trained:
            raise RequestError("no inverse maps yet: call /g2p/babble first (refinement needs maps trained "
                               "on babbling)")
        check_duration(duration_s, "trial duration")
        phase = _Phase(REFINE, float(duration_s))
        number = self.trials_done + 1
        fb = integral_from_trial(self.feedback_config(), number, self.config.ki_after)
        recovery_babble = BabbleSchedule(N_TENDONS, self.config.babble(), self.config.seed * 1009 + number)
        c = self.config
        ff = self.task_memory.for_trial(c.task_memory_gain, c.task_memory_after, self.trials_done, sample, period_s,
                                        self.contexts.current, self.dt_s) if fb.enabled else None
        phase.controller = TrialController(self.maps, sample, fb, self.dt_s, self.config.lag_ticks * self.dt_s,
                                           float(duration_s), period_s, self.dataset.joint_ends(), recovery_babble,
                                           ff)
        phase.memory_context = self.contexts.current
        phase.closing_s = fb.end_blend_s if period_s else 0.0
        phase.kind = kind
        phase.feedback = fb.enabled
        check = self.config.context_check_s
        if self.config.contexts and 0 < check < duration_s:
            phase.check_at_s = check
        self._arm(phase)
        return phase

    def _arm(self, phase: _Phase) -> None:
        with self._lock:
            if self._phase is not None:
                raise RequestError("the learner is busy with another babbling run or trial; wait for it to end")
            self._phase = phase

    def abort(self, phase: _Phase) -> None:
        """Drop an armed or running phase (e.g. when the robot stopped ticking); its data are discarded."""
        with self._lock:
            if self._phase is phase:
                self._phase = None
        phase.done.set()

    def release_hold(self) -> None:
        """Go back to zero activation in IDLE (called when a refine call ends)."""
        self.hold_activation = None

    def _idle(self) -> np.ndarray:
        return np.zeros(N_TENDONS) if self.hold_activation is None else self.hold_activation.copy()

    # ------------------------------------------------------------------ the control tick
    def tick(self, t_s: float, q: np.ndarray) -> tuple[np.ndarray, int, int, tuple | None]:
        """Answer one control tick.

        Args:
            t_s: the tick's time stamp (s, robot time).
            q: the 8 measured joint angles.

        Returns:
            (12 activations, mode, trial number, desired (q, q', q'') at t_s or None).
        """
        self.ticks += 1
        phase = self._phase
        if phase is None or phase.done.is_set():
            return self._idle(), IDLE, 0, None
        with self._lock:
            if phase.t0_s is None:
                phase.t0_s = t_s
            elapsed = t_s - phase.t0_s
            if elapsed <= phase.log_last_elapsed:
                # A tick not newer than the last one of this phase (a duplicate or a clock
                # that went back): answered with the phase's last activation, not recorded.
                self.stale_ticks += 1
                return phase.last_act.copy(), phase.mode, 0 if phase.mode != REFINE else self.trials_done + 1, None
            phase.log_last_elapsed = elapsed
            if _at_or_after(elapsed, phase.duration_s + phase.closing_s):
                phase.end_s = t_s
                self._phase = None
                if phase.mode == REFINE and phase.closing_s > 0:
                    self.hold_activation = phase.last_act.copy()  # hold the centre pose until released
                phase.done.set()
                return self._idle(), IDLE, 0, None
        if phase.mode == BABBLE:
            act = phase.babble.activation(elapsed)
            phase.log.add(t_s, q, q, act)
            phase.last_act = act
            return act, BABBLE, 0, None
        if phase.proposal is not None and phase.switch_tick is None:
            self._switch(phase, elapsed)
        act, desired = phase.controller.step(elapsed, q)
        if not _at_or_after(elapsed, phase.duration_s):
            phase.log.add(t_s, q, desired[0], act)
            if phase.check_at_s is not None and elapsed >= phase.check_at_s:
                phase.check_at_s = None
                self._start_check(phase)
        else:
            phase.closing.add(t_s, q, desired[0], act)
        phase.last_act = act
        return act, REFINE, self.trials_done + 1, desired

    def _start_check(self, phase: _Phase) -> None:
        """Let the condition library judge the trial so far (see ``context_check_s``).

        A trial after the body changed back would otherwise run, all of it, on the maps of the
        body it was away in: the library can only tell from a trial's record, and a whole trial
        would be lost to the score. The look takes one pass of the maps over the pairs so far
        (tens of ms), in a thread beside the control loop; the switch, if any, happens at the
        first tick after it.
        """
        seg = phase.log.segment("trial", self.trials_done + 1)
        stuck = phase.controller.leg_recoveries > 0
        try:
            phase.switch_rmse = float(np.mean(phase.log.rmse()))
        except ValueError:
            return

        def look() -> None:
            try:
                X, Y = self.dataset.pairs(seg)
            except ValueError:
                return  # too few ticks so far to differentiate: judged after the trial as usual
            phase.proposal = self.contexts.propose_early(self.maps, X, Y, self.dataset.free_mask(X),
                                                         self.config.context_config(), stuck, phase.switch_rmse)

        if not self.background_checks:
            look()
            return
        phase.check = threading.Thread(target=look, name="g2p-context-check", daemon=True)
        phase.check.start()

    def _switch(self, phase: _Phase, elapsed_s: float) -> None:
        """Run the rest of the trial (and its closing) with the proposed stored condition's maps."""
        p = phase.proposal
        phase.switch_tick = len(phase.log) + len(phase.closing)
        self.maps = phase.controller.maps = self.contexts.take_early(p)
        ff = phase.controller.feedforward
        if ff is not None:
            # The body that came back has its own task memory (or none yet).
            phase.controller.feedforward = self.task_memory.for_condition(p.context, ff, self.dt_s)
        self.log(f"trial {self.trials_done + 1}, {elapsed_s:.2f} s in: {p.describe()}: stored condition "
                 f"{p.context} runs the rest of the trial")

    def recorded_phase(self, mode: int, ticks, duration_s: float, kind: str = "", feedback: bool = False) -> _Phase:
        """A finished phase rebuilt from recorded ticks, for :meth:`finish_babble` / :meth:`finish_trial`.

        The offline trainer (:mod:`g2p_learner.offline_train`) rebuilds each babbling run and
        trial of a bag with this, so that the ticks are logged as :meth:`tick` logs them (a
        trial's ticks from ``duration_s`` on are its closing part). Keep the two in step.

        Args:
            mode: BABBLE or REFINE.
            ticks: (t_s, measured q (8), desired q (8), activation (12)) of the phase's ticks as
                recorded, in time order (desired q = measured q for babbling).
            duration_s: the requested duration (s of robot time).
            kind: the trial's task kind; feedback: whether the trial ran with feedback.
        """
        phase = _Phase(mode, float(duration_s))
        phase.kind, phase.feedback = kind, bool(feedback)
        for t_s, q, q_desired, act in ticks:
            if phase.t0_s is None:
                phase.t0_s = t_s
            if mode == REFINE and _at_or_after(t_s - phase.t0_s, phase.duration_s):
                phase.closing.add(t_s, q, q_desired, act)
            else:
                phase.log.add(t_s, q, q_desired, act)
        phase.done.set()
        return phase

    # ------------------------------------------------------------------ after a phase
    def finish_babble(self, phase: _Phase, threads: int = 0) -> BabbleOutcome:
        """Append a finished babbling run and train the maps (from scratch if none yet).

        ``threads``: torch threads for this training (0 = ``train_threads``); see
        :meth:`InverseMaps.fit`.

        Raises:
            RequestError: if the run recorded too few samples to train on.
        """
        return self.learn_babble(phase.log.segment("babble", self.babbles_done), threads)

    def learn_babble(self, seg: Segment, threads: int = 0) -> BabbleOutcome:
        """What :meth:`finish_babble` does with a babbling record: append it, fix the input
        scaler from all babbling data, train. Offline training from a recorded bag calls this
        (and :meth:`learn_trial`) with the records in their order, to get the maps of the live run.

        Raises:
            RequestError: if the record is too short to train on.
        """
        self.command_delay.babbled(seg.position, seg.activation, seg.t_s, self.config.delay_ticks, self.log,
                                   self.feedback_config)
        try:
            n_new = self.dataset.append(seg)
        except ValueError as exc:
            raise RequestError(f"babbling recorded {len(seg)} ticks, too few to train on ({exc}); "
                               f"babble for longer") from exc
        self.contexts.label()
        self.babbles_done += 1
        X, Y = self.dataset.arrays()
        Xb, _ = self.dataset.arrays(("babble",))
        if self.maps is None:
            self.maps = InverseMaps(self.config.maps(), self.config.seed)
        self.maps.fit_scaler(Xb, self.dataset.free_mask(Xb))
        # At least min_steps_babble optimiser steps: a short babbling run gives few steps per epoch,
        # and its maps would otherwise stop far from where the data lead them.
        # A prior that fades with the data: few babbling pairs leave the maps free where they have
        # none (large accelerations far from the pairs), and a decay keeps them smooth there.
        # babble_decay's is decoupled from the gradient (AdamW), babble_prior's is added to it.
        n = X.shape[1]
        decay = self.config.weight_decay + min(self.config.babble_prior / n, 0.5)
        loss, secs = self.maps.fit(X, Y, self._weights(), epochs=self.config.epochs_babble,
                                   min_steps=self.config.min_steps_babble, threads=threads,
                                   weight_decay=decay, decoupled_decay=min(self.config.babble_decay / n, 1.0))
        self.log(f"babbling: {len(seg)} ticks, {n_new} pairs, data set {len(self.dataset)}, "
                 f"loss {loss:.5f}, training {secs:.2f} s")
        return BabbleOutcome(n_new, len(self.dataset), loss, secs, float(seg.t_s[0]), float(seg.t_s[-1]))

    def learn_trial(self, seg: Segment, retrain: bool = True, rmse: float = float("nan"),
                    stuck_legs: np.ndarray | None = None, threads: int = 0) -> tuple[float, float]:
        """Append a trial's record (scored ticks and closing ticks) and retrain, warm-started.

        ``rmse`` (the trial's mean RMSE, rad) and ``stuck_legs`` (4 flags: legs that needed a
        stuck-leg recovery in the trial) help the condition library (``contexts``) judge it.
        ``threads``: torch threads for the retraining (0 = ``train_threads``).

        Returns:
            (training loss, training seconds); (nan, 0) without retraining.

        Raises:
            RequestError: before any maps exist, or if the record is too short.
        """
        if self.maps is None:
            raise RequestError("no inverse maps yet: a trial record can only follow babbling")
        try:
            self.dataset.append(seg)
        except ValueError as exc:
            raise RequestError(f"trial {seg.index} recorded too few ticks to learn from ({exc})") from exc
        self.trials_done = max(self.trials_done, int(seg.index))
        Xs, Ys = self.dataset.segment_arrays(-1)
        self.maps, decision = self.contexts.assign(self.maps, Xs, Ys, self.dataset.free_mask(Xs),
                                                   self.config.context_config(), rmse, stuck_legs)
        if self.config.contexts:
            self.log(f"trial {seg.index}: {decision.describe()}")
        if not retrain:
            return float("nan"), 0.0
        X, Y = self.dataset.arrays()
        cfg = self.config.maps()
        return self.maps.fit(X, Y, self._weights(), epochs=cfg.epochs_refine, max_steps=self._step_cap(),
                             min_steps=self.config.min_steps_refine, step_size=self.refine_step_size(),
                             threads=threads)  # the maps' own weight_decay

    def refine_step_size(self) -> float:
        """Adam's step size of the retraining after the trial just appended.

        The first ``learning_rate_refine_after`` trials retrain at ``learning_rate``: the maps of a
        short babbling run still have far to go. Later ones take ``learning_rate_refine`` (if set),
        so that the maps settle instead of jittering at the noise of their mini-batches. With the
        condition library holding more than one condition, the trials counted are the current
        condition's own, against ``context_learning_rate_after`` (0: a new body's maps, warm-started
        from another body's and helped by the task memory, take the small step from the first).
        """
        c = self.config
        if c.learning_rate_refine <= 0:
            return c.learning_rate
        own = self._condition_trials()
        if own is None:
            return c.learning_rate_refine if self.trials_done > c.learning_rate_refine_after else c.learning_rate
        return c.learning_rate_refine if own > c.context_learning_rate_after else c.learning_rate

    def _condition_trials(self) -> int | None:
        """The current condition's own trials while the library holds more than one (else None)."""
        if not (self.config.contexts and self.contexts.count > 1):
            return None
        return self.contexts.own_trials([seg.kind for seg in self.dataset.segments])

    def _step_cap(self) -> int:
        """Cap on the optimiser steps of this retraining (0 = none).

        A condition the library has just started (after a change) gets ``context_young_steps``
        for its first ``context_share_trials`` trials: its maps start from another body's, and
        the usual cap moves them only part of the way to its few trials.
        """
        cap, young = self.config.max_steps_refine, self.config.context_young_steps
        own = self._condition_trials() if young > 0 and cap > 0 else None
        return max(cap, young) if own is not None and own <= self.config.context_share_trials else cap

    def _weights(self) -> np.ndarray:
        """Training weights of all pairs: the data set's weighting, times the condition library's."""
        w = self.dataset.weights(self.config.weighting_config())
        if self.contexts.count > 1:
            shared = np.array([s.kind == "babble" for s in self.dataset.segments]) if self.config.context_keep_babble \
                else None
            w = w * self.contexts.segment_factors(self.dataset.segment_sizes(), w, self.contexts.borrowed_share(
                [seg.kind for seg in self.dataset.segments], self.config.context_share,
                self.config.context_share_trials), shared)
            w = w * w.shape[1] / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
        return w

    def finish_trial(self, phase: _Phase, retrain: bool = True, threads: int = 0) -> TrialOutcome:
        """Score a finished trial, append its data and retrain (warm-started).

        Raises:
            RequestError: if the trial recorded no sample in its last half.
        """
        if phase.check is not None:
            phase.check.join()  # a look that ended too late to switch leaves the library as it was
        log = phase.log
        try:
            rmse = log.rmse(phase.duration_s)
        except ValueError as exc:
            raise RequestError(f"trial recorded {len(log)} ticks: {exc}") from exc
        number = self.trials_done + 1
        seg = log.segment("trial", number)
        if len(phase.closing):
            c = phase.closing
            seg = Segment("trial", number, np.r_[seg.t_s, c.t_s], np.r_[seg.position, np.array(c.q)],
                          np.r_[seg.activation, np.array(c.activation)])
        k = phase.switch_tick
        if k is not None:
            # Maps were switched mid-trial: the part before is the change's transition (a segment
            # of its own), the rest the try of the stored condition that ran it.
            self.dataset.append(Segment("trial", number, seg.t_s[:k], seg.position[:k], seg.activation[:k]))
            self.contexts.pending_part(phase.switch_rmse)
            seg = Segment("trial", number, seg.t_s[k:], seg.position[k:], seg.activation[k:])
        ctl = phase.controller
        loss, secs = self.learn_trial(seg, retrain, float(np.mean(rmse)),
                                      None if ctl is None else ctl.leg_recoveries > 0, threads)
        if ctl is not None and ctl.feedforward is not None and k is None:
            learned = self.task_memory.learn(ctl, phase.memory_context, self.contexts.current,
                                             self.config.memory_config(), self.dt_s)
            if learned is not None:
                ff, used = learned
                self.log(f"trial {self.trials_done}: task memory learned from {used} ticks ({ff.updates} trial(s) "
                         f"so far; largest feedforward {np.abs(ff.values).max():.1f} rad/s^2)")
        out = TrialOutcome(number, phase.kind, float(log.t_s[0]), float(log.t_s[-1]), [float(v) for v in rmse],
                           float(np.mean(rmse)), len(self.dataset), loss, secs, phase.feedback, len(log),
                           ctl.recoveries if ctl is not None else 0, ctl.recovery_s if ctl is not None else 0.0,
                           self.contexts.current, ctl.held if ctl is not None else 0,
                           ctl.lifted if ctl is not None else 0)
        self.outcomes.append(out)
        return out

    # ------------------------------------------------------------------ persistence
    def save_checkpoint(self, folder: str | os.PathLike | None = None) -> Path | None:
        """Write maps, data set and progress to ``folder`` (default: config.checkpoint_dir).

        The files go to a sibling temporary folder first, which then replaces the old
        checkpoint, so a crash while writing leaves the previous checkpoint intact.

        Returns:
            the checkpoint folder, or None if no folder is configured.
        """
        folder = folder or self.config.checkpoint_dir
        if not folder:
            return None
        folder = Path(folder).expanduser()
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = folder.with_name(folder.name + ".tmp")
        old = folder.with_name(folder.name + ".old")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        self.dataset.save(tmp / "dataset.npz")
        if self.maps is not None:
            self.maps.save(tmp / "maps.pt")
        if self.config.contexts or self.contexts.count > 1:
            # With the library on, also with one condition: its usual losses judge the next trial.
            self.contexts.save(tmp / CONTEXTS_FILE)
        if self.memory:
            save_memory(tmp / MEMORY_FILE, self.memory)
        progress = {"trials_done": self.trials_done, "babbles_done": self.babbles_done,
                    "delay_ticks": self.delay_ticks,
                    "outcomes": [asdict(o) for o in self.outcomes], "config": asdict(self.config)}
        (tmp / "progress.json").write_text(json.dumps(progress, indent=1))
        shutil.rmtree(old, ignore_errors=True)
        if folder.exists():
            os.replace(folder, old)
        os.replace(tmp, folder)
        shutil.rmtree(old, ignore_errors=True)
        return folder

    def load_checkpoint(self, folder: str | os.PathLike | None = None) -> None:
        """Continue from a checkpoint written by :meth:`save_checkpoint`.

        Raises:
            FileNotFoundError: if there is no checkpoint in the folder.
            ValueError: if it is unreadable.
        """
        folder = Path(folder or self.config.checkpoint_dir).expanduser()
        if not (folder / "progress.json").is_file():
            old = folder.with_name(folder.name + ".old")
            if (old / "progress.json").is_file():
                folder = old  # a crash between the two renames of save_checkpoint
            else:
                raise FileNotFoundError(f"no learner checkpoint in {folder} (expected {', '.join(CHECKPOINT_FILES)})")
        try:
            progress = json.loads((folder / "progress.json").read_text())
            dataset = Dataset.load(folder / "dataset.npz")
            maps = InverseMaps.load(folder / "maps.pt") if (folder / "maps.pt").is_file() else None
            outcomes = [TrialOutcome(**o) for o in progress["outcomes"]]
            contexts = ContextLibrary.load(folder / CONTEXTS_FILE, len(dataset.segments))
            memory = load_memory(folder / MEMORY_FILE, self.dt_s) if (folder / MEMORY_FILE).is_file() else {}
            trials_done, babbles_done = int(progress["trials_done"]), int(progress["babbles_done"])
            delay = self.config.delay_ticks if self.config.delay_ticks >= 0 else int(progress.get("delay_ticks", 0))
        except (KeyError, TypeError, json.JSONDecodeError) as exc:
            raise ValueError(f"checkpoint {folder} is unreadable ({exc}); remove it or point checkpoint_dir "
                             f"elsewhere") from exc
        dataset.limit_margin_rad = self.config.limit_margin
        if maps is not None:
            maps.set_config(self.config.maps())
        if dataset.lag_ticks != self.config.lag_ticks or dataset.smoothing != self.config.smoothing():
            dataset.set_pairing(self.config.lag_ticks, self.config.smoothing())
        self.command_delay.ticks = max(delay, 0)
        self.dataset, self.maps, self.outcomes, self.contexts = dataset, maps, outcomes, contexts
        self.memory = memory
        self.trials_done, self.babbles_done = trials_done, babbles_done
        self.log(f"resumed from {folder}: {babbles_done} babbling run(s), {trials_done} trial(s), "
                 f"{len(dataset)} pairs")


def check_duration(duration_s: float, what: str) -> None:
    """Raise RequestError unless 0 < duration_s <= MAX_PHASE_S (and finite)."""
    if not np.isfinite(duration_s) or duration_s <= 0:
        raise RequestError(f"{what} must be > 0 s, got {duration_s}")
    if duration_s > MAX_PHASE_S:
        raise RequestError(f"{what} {duration_s} s is absurd (more than {MAX_PHASE_S:g} s of robot time); "
                           f"split it into shorter calls")


__all__ = ["BABBLE", "IDLE", "N_JOINTS", "REFINE", "LearnerConfig", "LearnerSession", "RequestError"]
