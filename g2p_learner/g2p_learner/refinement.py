"""Refinement trials: desired kinematics (plus position-error feedback) through the maps, and their error.

At each control tick of a trial the controller takes the task's desired kinematics a little
ahead (``lag_ticks`` ticks, the same lag the training pairs use: the activation sent now shows
up in the kinematics that much later), adds feedback from the measured angles, and asks each
leg's map for its activations:

    q_in   = q_d(t + L)
    q'_in  = q'_d(t + L)
    q''_in = q''_d(t + L) + kv e' + kp e

with e = q_d(t) - q(t) and e' = q'_d(t) - q'(t), q' of the measured angles estimated causally
(:class:`g2p_common.kinematics.CausalDifferentiator`). With feedback off the maps see the
desired kinematics alone. The error of a trial is the per-joint RMSE of the angles over the
last half of the trial. That is the paper's trial; the additions that change it (an integral
term, the measured angle as the position input, the task memory's feedforward, answer
shaping, stuck-leg recovery) are components (:mod:`g2p_learner.components`) that the
controller calls at the hooks of :mod:`g2p_learner.tick`, only when they are on.

A trial starts from wherever the legs rest. So that the first instants do not ask for a leap,
the reference the controller follows starts at the measured pose and blends into the task
over ``start_blend_s`` (a quintic blend of the initial offset, with its derivatives): it is
the task's own path from then on, and only the last half of the trial is scored. After the
trial's duration the reference blends, over ``end_blend_s``, from the task to its centre pose
(the mean of one cycle), so that every trial ends, and the next one starts, from the same
interior pose rather than wherever the cycle happened to be (see ``LearnerSession``: the legs
are held there between the trials of one refine call). Those closing ticks are learned from
but not scored.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g2p_common.arrays import clip
from g2p_common.kinematics import CausalDifferentiator
from g2p_common.names import N_JOINTS, N_TENDONS
from g2p_learner.components import ORDER, tick_components
from g2p_learner.components.answer_shaping import COCONTRACT_RIDGE
from g2p_learner.dataset import N_LEGS, Segment
from g2p_learner.inverse_map import InverseMaps
from g2p_learner.task_memory import TaskMemoryInput
from g2p_learner.tick import HOOKS, JOINT_IDX, TENDON_IDX, Tick, TickComponent, overrides, smoothstep, smoothstep_rates


@dataclass(frozen=True)
class FeedbackConfig:
    """Position-error feedback of refinement trials.

    Attributes:
        enabled: False runs the maps alone on the desired kinematics.
        measured_position: feed the measured angles (not the desired ones) as the maps'
            position input, as a computed-torque law evaluates the static torques at the
            actual pose; the feedback then acts through the acceleration input.
        kp: position error into the acceleration input (1/s^2).
        kv: velocity error into the acceleration input (1/s).
        ki: integral of the position error into the acceleration input (1/s^3).
        integral_limit: bound on |integral(e)| (rad s), against wind-up.
        velocity_cutoff_hz: low-pass corner of the causal velocity estimate of the measured angles.
        start_blend_s: time over which the reference blends from the starting pose into the task (s).
        end_blend_s: time over which the reference blends from the task to its centre pose after
            the trial (s, 0 = none).
        recover: with feedback, a leg whose joint stays farther than ``stuck_error`` from its
            reference for ``stuck_time_s`` (pressed on a hard stop, where the maps have no data and
            answer with what pushes it there) babbles until its joints are back in the inner part of
            their babbling range, at most ``recover_max_s``; its reference then blends from where
            it is into the task again, over ``start_blend_s``. Those ticks are recorded and learned
            from like the others, and scored like the others.
        stuck_error: see ``recover`` (rad).
        stuck_time_s: see ``recover`` (s).
        recover_max_s: longest babbling of one recovery (s).
        monotone_steps: with feedback, a leg whose feedback asks for more than ``monotone_above``
            has its maps evaluated at this many steps from the demand without feedback to the
            whole demand, and takes the answer that lies farthest in the direction of the first
            step. Where the data thin out, a fitted map's answer can turn back as the demand grows
            (asked for a harder extension, it pulls less on the extensor), and the feedback then
            drives the leg away from its reference into a stop; the answer is held where it stops
            growing. 0 or 1 = off.
        monotone_above: the size of the feedback's acceleration demand at either joint of a leg
            (rad/s^2) from which ``monotone_steps`` looks; below it the maps answer at once.
        cocontract: when a leg's answer asks for a negative tension (which the tendons cannot
            give; clipped to zero, the leg loses the torque that tension was to remove), replace
            it by the non-negative answer whose joint accelerations, as the maps themselves see
            them, come closest to the answer's own. The maps' view is the pseudo-inverse of
            their slopes along the two acceleration inputs at the point asked (a map learned from
            uniform babbling has slopes close to the tendon matrix's pseudo-inverse). Where the
            maps' co-contraction direction (the tensions they say change no acceleration) has
            three components of one sign, this is a lift along it, just far enough that no
            tension is negative; elsewhere it trades a little of one joint's acceleration for
            the other's instead of dropping the negative tension's torque. A small ridge
            (``cocontract_ridge``) makes the answer unique. Applies with and without feedback.
        cocontract_ridge: ``nearest_nonnegative``'s ``ridge``: the weight of the change in the
            tensions themselves against the change in accelerations (relative to the view's
            size). Larger values keep the answer nearer the maps' own, and very large ones give
            the clip; small ones follow the maps' view of the accelerations more closely.
    """

    enabled: bool = True
    measured_position: bool = False
    kp: float = 400.0
    kv: float = 40.0
    ki: float = 0.0
    integral_limit: float = 0.05
    velocity_cutoff_hz: float = 20.0
    start_blend_s: float = 2.0
    end_blend_s: float = 2.0
    recover: bool = True
    stuck_error: float = 0.3
    stuck_time_s: float = 0.5
    recover_max_s: float = 2.0
    monotone_steps: int = 8
    monotone_above: float = 30.0
    cocontract: bool = True
    cocontract_ridge: float = COCONTRACT_RIDGE

    def validate(self) -> None:
        for name in ("kp", "kv", "ki", "integral_limit"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"feedback {name} must be finite and >= 0, got {v}")
        if not (np.isfinite(self.end_blend_s) and self.end_blend_s >= 0):
            raise ValueError(f"end_blend_s must be >= 0, got {self.end_blend_s}")
        if not (np.isfinite(self.start_blend_s) and self.start_blend_s >= 0):
            raise ValueError(f"start_blend_s must be >= 0, got {self.start_blend_s}")
        if not (isinstance(self.monotone_steps, (int, np.integer)) and 0 <= self.monotone_steps <= 64):
            raise ValueError(f"monotone_steps must be an integer in [0, 64], got {self.monotone_steps!r}")
        if not (np.isfinite(self.monotone_above) and self.monotone_above >= 0):
            raise ValueError(f"monotone_above must be finite and >= 0, got {self.monotone_above}")
        for name in ("cocontract_ridge", "stuck_error", "stuck_time_s", "recover_max_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"feedback {name} must be finite and > 0, got {v}")
        if not self.velocity_cutoff_hz > 0:
            raise ValueError(f"velocity_cutoff_hz must be > 0, got {self.velocity_cutoff_hz}")


def map_inputs(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Per-leg map inputs (4, 6) from 8-joint kinematics: [q_hip, q_knee, q'_hip, q'_knee, q''_hip, q''_knee]."""
    return np.concatenate([q[JOINT_IDX], qd[JOINT_IDX], qdd[JOINT_IDX]], axis=1)


def activations_from_legs(per_leg: np.ndarray) -> np.ndarray:
    """12 activations in the tendon order of docs/interfaces.md from per-leg outputs (4, 3)."""
    out = np.empty(N_TENDONS)
    out[TENDON_IDX] = per_leg
    return out


def rmse_last_half(t_s: np.ndarray, q_desired: np.ndarray, q_measured: np.ndarray,
                   duration_s: float | None = None) -> np.ndarray:
    """Per-joint RMSE of the angles over the last half of a trial.

    Args:
        t_s: (n,) tick times (s) of the trial.
        q_desired: (n, j) desired angles at those times.
        q_measured: (n, j) measured angles at those times.
        duration_s: the trial's duration; default the span of ``t_s``. Samples with
            t >= t_s[0] + duration_s / 2 count.

    Returns:
        (j,) RMSE (rad).

    Raises:
        ValueError: on mismatched shapes or when no sample falls in the last half.
    """
    t_s = np.asarray(t_s, dtype=np.float64).reshape(-1)
    qd = np.asarray(q_desired, dtype=np.float64)
    qm = np.asarray(q_measured, dtype=np.float64)
    if qd.shape != qm.shape or qd.ndim != 2 or qd.shape[0] != t_s.size:
        raise ValueError(f"expected desired and measured of shape ({t_s.size}, j), got {qd.shape} and {qm.shape}")
    if t_s.size == 0:
        raise ValueError("a trial without samples has no RMSE")
    span = float(t_s[-1] - t_s[0]) if duration_s is None else float(duration_s)
    keep = t_s >= t_s[0] + 0.5 * span
    if not np.any(keep):
        raise ValueError("no sample in the last half of the trial")
    err = qd[keep] - qm[keep]
    return np.sqrt(np.mean(err * err, axis=0))


class TrialController:
    """Maps plus feedback, one call per control tick: the paper's controller, and the additions
    that are on (:func:`g2p_learner.components.tick_components`) at their hooks
    (:mod:`g2p_learner.tick`).

    Args:
        maps: the inverse maps (read at every tick; retraining between trials updates them).
        sample: function t_s -> (q, q', q'') (8 each) of the task, t_s from the trial's start.
        feedback: feedback settings.
        dt_s: control period (s), for the velocity estimate and the components.
        lead_s: how far ahead the desired kinematics are fed to the maps (the pairing lag).
        duration_s: the trial's duration (s); after it the reference blends to the centre pose.
        period_s: the task's period (s), whose cycle's mean is that centre pose (None: no closing blend).
        joint_ends, babble: the joints' babbling range and a babbling schedule, for the stuck-leg recovery.
        feedforward: the task memory's feedforward for this trial (None: off).
    """

    def __init__(self, maps: InverseMaps, sample, feedback: FeedbackConfig, dt_s: float, lead_s: float,
                 duration_s: float = float("inf"), period_s: float | None = None,
                 joint_ends: np.ndarray | None = None, babble=None, feedforward=None) -> None:
        feedback.validate()
        self.maps = maps
        self.sample = sample
        self.fb = feedback
        self.dt_s = float(dt_s)
        self.lead_s = float(lead_s)
        self._diff = CausalDifferentiator(N_JOINTS, self.dt_s, min(feedback.velocity_cutoff_hz, 0.45 / self.dt_s))
        self._offset: np.ndarray | None = None
        self.duration_s = float(duration_s)
        if period_s is not None and period_s > 0:
            grid = np.linspace(0.0, period_s, 200, endpoint=False)
            self.centre = np.asarray(sample(grid)[0]).mean(axis=0)
        else:
            self.centre = None
        self._blend_t0 = np.zeros(N_JOINTS)
        self._blend_end_s: float | None = None  # max(_blend_t0) + start_blend_s, None = to be computed
        self._wire(tick_components(feedback, self.dt_s, joint_ends, babble, feedforward))

    # ------------------------------------------------------------------ components
    def _wire(self, components: list[TickComponent]) -> None:
        self.components = components
        self._by_name = {c.name: c for c in components}
        self._hooks = {hook: [getattr(c, hook) for c in components if overrides(c, hook)] for hook in HOOKS}

    def component(self, name: str) -> TickComponent | None:
        """The component called ``name`` if it is on in this trial (names: g2p_learner.components.ORDER)."""
        return self._by_name.get(name)

    def legs_recovering(self) -> np.ndarray:
        """(4,) legs babbling in a stuck-leg recovery now (none without the recovery)."""
        rec = self._by_name.get("recovery")
        return rec.recovering if rec is not None else np.zeros(N_LEGS, dtype=bool)

    @property
    def feedforward(self):
        """The task memory's feedforward in this trial (None: off)."""
        mem = self._by_name.get("task_memory")
        return mem.feedforward if mem is not None else None

    @feedforward.setter
    def feedforward(self, ff) -> None:
        """Another feedforward for the rest of the trial; None takes the task memory out. The other
        components keep their state."""
        mem = self._by_name.get("task_memory")
        if mem is not None and ff is not None:
            mem.feedforward = ff
        elif mem is not None:
            self._wire([c for c in self.components if c is not mem])
        elif ff is not None and self.fb.enabled:
            self._wire(sorted([*self.components, TaskMemoryInput(ff, self.fb.stuck_error)],
                              key=lambda c: ORDER.index(c.name)))

    def _count(self, name: str, attr: str, empty):
        c = self._by_name.get(name)
        return getattr(c, attr) if c is not None else empty

    @property
    def recoveries(self) -> int:
        return self._count("recovery", "recoveries", 0)

    @property
    def recovery_s(self) -> float:
        return self._count("recovery", "recovery_s", 0.0)

    @property
    def leg_recoveries(self) -> np.ndarray:
        return self._count("recovery", "leg_recoveries", np.zeros(N_LEGS, dtype=np.int64))

    @property
    def held(self) -> int:
        return self._count("monotone_hold", "held", 0)

    @property
    def lifted(self) -> int:
        return self._count("cocontract", "lifted", 0)

    @property
    def trace_t(self) -> list[float]:
        return self._count("task_memory", "trace_t", [])

    @property
    def trace_fb(self) -> list[np.ndarray]:
        return self._count("task_memory", "trace_fb", [])

    @property
    def trace_ok(self) -> list[np.ndarray]:
        return self._count("task_memory", "trace_ok", [])

    # ------------------------------------------------------------------ the reference
    def reference(self, t_s: float, task: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The task's (q, q', q'') at ``t_s`` plus the fading start offset (and the closing blend).

        ``task`` is ``sample(t_s)`` when the caller has it already (it is not sampled again).
        """
        q, qd, qdd = self._start_reference(t_s, task)
        Te = self.fb.end_blend_s
        if self.centre is None or Te <= 0 or t_s <= self.duration_s:
            return q, qd, qdd
        s = min((t_s - self.duration_s) / Te, 1.0)
        beta = smoothstep(s)
        dbeta, ddbeta = smoothstep_rates(s, Te)
        d = self.centre - q
        return (q + beta * d, (1.0 - beta) * qd + dbeta * d,
                (1.0 - beta) * qdd - 2.0 * dbeta * qd + ddbeta * d)

    def _start_reference(self, t_s: float, task: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, qd, qdd = self.sample(t_s) if task is None else task
        T = self.fb.start_blend_s
        if self._offset is None or T <= 0:
            return q, qd, qdd
        if self._blend_end_s is None:
            # From this time on every joint has blended in: t >= max(t0 + T) is all(t >= t0 + T).
            self._blend_end_s = float(np.max(self._blend_t0 + T))
        if t_s >= self._blend_end_s:
            return q, qd, qdd
        # Each joint blends from its own start (0, or the end of a recovery of its leg).
        s = self.blend_progress(t_s)
        # b(s) = 1 - (10 s^3 - 15 s^4 + 6 s^5): 1 -> 0 with zero slope and curvature at both ends.
        b = 1.0 - smoothstep(s)
        rise, curve = smoothstep_rates(s, T)
        return q + b * self._offset, qd - rise * self._offset, qdd - curve * self._offset

    def blend_progress(self, t_s: float) -> np.ndarray:
        """(8,) how far each joint has blended into the task at ``t_s`` (0 at its start, 1 once in)."""
        T = self.fb.start_blend_s
        return clip((t_s - self._blend_t0) / T, 0.0, 1.0) if T > 0 else np.ones(N_JOINTS)

    def restart_leg(self, joints: np.ndarray, t_s: float, q_meas: np.ndarray, q_task: np.ndarray) -> None:
        """Start the reference of ``joints`` again from where they are, blending into the task from ``t_s``."""
        self._offset[joints] = q_meas[joints] - q_task[joints]
        self._blend_t0[joints] = t_s
        self._blend_end_s = None
        for hook in self._hooks["leg_restarted"]:
            hook(self, joints)

    # ------------------------------------------------------------------ the tick
    def step(self, t_s: float, q_measured: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """One tick.

        Args:
            t_s: time since the trial started (s).
            q_measured: the 8 measured angles of this tick.

        Returns:
            (12 activations, the task's (q_d, q'_d, q''_d) at ``t_s``).
        """
        # The task is sampled twice per tick: now (returned, and the reference now) and ahead.
        task_now = self.sample(t_s)
        if self._offset is None:
            self._offset = np.asarray(q_measured, dtype=np.float64) - task_now[0]
        ref_now = self.reference(t_s, task_now)
        ahead = self.reference(t_s + self.lead_s) if self.lead_s > 0 else ref_now
        q_meas, v_meas, _ = self._diff.update(q_measured)
        tick = Tick(t_s, task_now, ref_now, ahead, q_meas, v_meas, ahead[0], ahead[1].copy(), ahead[2].copy())
        hooks = self._hooks
        if self.fb.enabled:
            # Position-error feedback through the maps: the demand goes into the acceleration input.
            tick.e = ref_now[0] - q_meas
            tick.ev = ref_now[1] - v_meas
            tick.a_fb = self.fb.kv * tick.ev + self.fb.kp * tick.e
            for hook in hooks["demand"]:
                hook(self, tick)
            tick.a_in += tick.a_fb
        for hook in hooks["inputs"]:
            hook(self, tick)
        tick.x = map_inputs(tick.q_in, tick.v_in, tick.a_in)
        tick.per_leg = self.maps.predict(tick.x)
        for hook in hooks["answer"]:
            hook(self, tick)
        return activations_from_legs(tick.per_leg), task_now


class TrialLog:
    """What one trial recorded, tick by tick: times, measured and desired angles, activations."""

    def __init__(self) -> None:
        self.t_s: list[float] = []
        self.q: list[np.ndarray] = []
        self.q_desired: list[np.ndarray] = []
        self.activation: list[np.ndarray] = []

    def add(self, t_s: float, q: np.ndarray, q_desired: np.ndarray, activation: np.ndarray) -> None:
        self.t_s.append(float(t_s))
        self.q.append(np.asarray(q, dtype=np.float64))
        self.q_desired.append(np.asarray(q_desired, dtype=np.float64))
        self.activation.append(np.asarray(activation, dtype=np.float64))

    def __len__(self) -> int:
        return len(self.t_s)

    def rmse(self, duration_s: float | None = None) -> np.ndarray:
        """Per-joint RMSE over the last half (see :func:`rmse_last_half`)."""
        return rmse_last_half(np.array(self.t_s), np.array(self.q_desired), np.array(self.q), duration_s)

    def segment(self, kind: str, index: int) -> Segment:
        return Segment(kind, index, np.array(self.t_s), np.array(self.q).reshape(-1, N_JOINTS),
                       np.array(self.activation).reshape(-1, N_TENDONS))
