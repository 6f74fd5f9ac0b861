"""Refinement trials: desired kinematics (plus position-error feedback) through the maps, and their error.

At each control tick of a trial the controller takes the task's desired kinematics a little
ahead (``lag_ticks`` ticks, the same lag the training pairs use: the activation sent now shows
up in the kinematics that much later), adds feedback from the measured angles, and asks each
leg's map for its activations:

    q_in   = q_d(t + L)   (or the measured angle, with measured_position)
    q'_in  = q'_d(t + L)
    q''_in = q''_d(t + L) + kv e' + kp e + ki integral(e)

with e = q_d(t) - q(t) and e' = q'_d(t) - q'(t), q' of the measured angles estimated causally
(:class:`g2p_common.kinematics.CausalDifferentiator`). With feedback off the maps see the
desired kinematics alone. The error of a trial is the per-joint RMSE of the angles over the
last half of the trial.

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

import itertools
from dataclasses import dataclass

import numpy as np

from g2p_common.arrays import clip
from g2p_common.kinematics import CausalDifferentiator
from g2p_common.names import LEGS, N_JOINTS, N_TENDONS, leg_joint_indices, leg_tendon_indices
from g2p_learner.dataset import N_INPUTS, N_LEGS, Segment
from g2p_learner.inverse_map import InverseMaps

_JOINT_IDX = np.array([leg_joint_indices(leg) for leg in LEGS])  # (4, 2)
_TENDON_IDX = np.array([leg_tendon_indices(leg) for leg in LEGS])  # (4, 3)
_LEG_OF_JOINT = np.empty(N_JOINTS, dtype=np.int64)
_LEG_OF_JOINT[_JOINT_IDX.ravel()] = np.repeat(np.arange(len(LEGS)), _JOINT_IDX.shape[1])
# nearest_nonnegative's ridge unless told otherwise: FeedbackConfig.cocontract_ridge's default.
COCONTRACT_RIDGE = 1e-4


def _smoothstep(s):
    """10 s^3 - 15 s^4 + 6 s^5: 0 -> 1 on [0, 1] with zero slope and curvature at both ends."""
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _smoothstep_rates(s, T: float):
    """d/dt and d2/dt2 of :func:`_smoothstep` at s = t / T."""
    return 30.0 * s * s * (1.0 - s) ** 2 / T, 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T)


@dataclass(frozen=True)
class FeedbackConfig:
    """Position-error feedback of refinement trials.

    Attributes:
        enabled: False runs the maps alone on the desired kinematics.
        measured_position: feed the measured angles (not the desired ones) as the maps'
            position input, as a computed-torque law evaluates the static torques at the
            actual pose; the feedback then acts through the acceleration input.
        measured_band: with measured_position, the position input stays within this distance
            of the reference (rad).
        kp: position error into the acceleration input (1/s^2).
        kv: velocity error into the acceleration input (1/s).
        ki: integral of the position error into the acceleration input (1/s^3).
        integral_limit: bound on |integral(e)| (rad s), against wind-up.
        velocity_cutoff_hz: low-pass corner of the causal velocity estimate of the measured angles.
        start_blend_s: time over which the reference blends from the starting pose into the task (s).
        end_blend_s: time over which the reference blends from the task to its centre pose after
            the trial (s, 0 = none).
        knee_gain: factor on kp, kv and ki at the knees (the distal joints carry less inertia, so the
            same acceleration gains give them a softer hold).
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
    measured_band: float = 1000.0
    kp: float = 400.0
    kv: float = 40.0
    ki: float = 0.0
    integral_limit: float = 0.05
    velocity_cutoff_hz: float = 20.0
    start_blend_s: float = 2.0
    knee_gain: float = 1.0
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
        for name in ("kp", "kv", "ki", "integral_limit", "knee_gain", "measured_band"):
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
    return np.concatenate([q[_JOINT_IDX], qd[_JOINT_IDX], qdd[_JOINT_IDX]], axis=1)


def activations_from_legs(per_leg: np.ndarray) -> np.ndarray:
    """12 activations in the tendon order of docs/interfaces.md from per-leg outputs (4, 3)."""
    out = np.empty(N_TENDONS)
    out[_TENDON_IDX] = per_leg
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
    """Maps plus feedback, one call per control tick.

    Args:
        maps: the inverse maps (read at every tick; retraining between trials updates them).
        sample: function t_s -> (q, q', q'') (8 each) of the task, t_s from the trial's start.
        feedback: feedback settings.
        dt_s: control period (s), for the integral and the velocity estimate.
        lead_s: how far ahead the desired kinematics are fed to the maps (the pairing lag).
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
        self._integral = np.zeros(N_JOINTS)
        self._offset: np.ndarray | None = None
        self.duration_s = float(duration_s)
        if period_s is not None and period_s > 0:
            grid = np.linspace(0.0, period_s, 200, endpoint=False)
            self.centre = np.asarray(sample(grid)[0]).mean(axis=0)
        else:
            self.centre = None
        self._gain = np.ones(N_JOINTS)
        self._gain[_JOINT_IDX[:, 1]] = feedback.knee_gain
        # Recovery of legs stuck against a stop: needs where the joints went while babbling (their
        # inner part is where a recovery ends) and a babbling schedule to recover with.
        self._can_recover = feedback.enabled and feedback.recover and joint_ends is not None and babble is not None
        if self._can_recover:
            ends = np.asarray(joint_ends, dtype=np.float64).reshape(N_JOINTS, 2)
            span = ends[:, 1] - ends[:, 0]
            self._inner_lo, self._inner_hi = ends[:, 0] + 0.15 * span, ends[:, 1] - 0.15 * span
        self._babble = babble
        self._blend_t0 = np.zeros(N_JOINTS)
        self._blend_end_s: float | None = None  # max(_blend_t0) + start_blend_s, None = to be computed
        self._stuck_s = np.zeros(N_LEGS)
        self._recover_t0 = np.full(N_LEGS, np.nan)
        self.recoveries = 0
        self.recovery_s = 0.0  # robot time legs spent babbling in recoveries, summed over legs
        self.leg_recoveries = np.zeros(N_LEGS, dtype=np.int64)  # recoveries per leg
        self.lifted = 0  # leg-ticks whose negative tensions cocontract replaced (nearest_nonnegative)
        self.held = 0  # leg-ticks whose answer monotone_steps held short of the whole demand
        if feedback.monotone_steps > 1:
            self._path = np.linspace(0.0, 1.0, feedback.monotone_steps + 1)[None, :, None]
        # Task memory (g2p_learner.task_memory): a feedforward on the acceleration input by phase,
        # and the trace of the feedback term it learns from.
        self.feedforward = feedforward if feedback.enabled else None
        self.trace_t: list[float] = []
        self.trace_fb: list[np.ndarray] = []
        self.trace_ok: list[np.ndarray] = []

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
        beta = _smoothstep(s)
        dbeta, ddbeta = _smoothstep_rates(s, Te)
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
        s = clip((t_s - self._blend_t0) / T, 0.0, 1.0)
        # b(s) = 1 - (10 s^3 - 15 s^4 + 6 s^5): 1 -> 0 with zero slope and curvature at both ends.
        b = 1.0 - _smoothstep(s)
        rise, curve = _smoothstep_rates(s, T)
        return q + b * self._offset, qd - rise * self._offset, qdd - curve * self._offset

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
        q_in, v_in, a_in = ahead[0], ahead[1].copy(), ahead[2].copy()
        q_meas, v_meas, _ = self._diff.update(q_measured)
        qd_now = ref_now
        if self.fb.enabled:
            e = qd_now[0] - q_meas
            ev = qd_now[1] - v_meas
            lim = self.fb.integral_limit
            self._integral = clip(self._integral + e * self.dt_s, -lim, lim)
            if self.fb.measured_position:
                # The measured pose, but never farther than measured_band from the reference: a leg
                # far off its path (against a stop) is not asked about poses the maps never saw.
                band = self.fb.measured_band
                q_in = ahead[0] + clip(q_meas - ref_now[0], -band, band)
            a_fb = self._gain * (self.fb.kv * ev + self.fb.kp * e + self.fb.ki * self._integral)
            a_in += a_fb
            if self.feedforward is not None:
                # Faded in with each joint's start blend (and again after a recovery of its leg).
                T = self.fb.start_blend_s
                s = clip((t_s - self._blend_t0) / T, 0.0, 1.0) if T > 0 else np.ones(N_JOINTS)
                a_in += _smoothstep(s) * self.feedforward.at(t_s)
                if t_s < self.duration_s:
                    free = np.isnan(self._recover_t0)[_LEG_OF_JOINT] & (np.abs(e) < self.fb.stuck_error)
                    self.trace_t.append(t_s)
                    self.trace_fb.append(a_fb)
                    self.trace_ok.append((s >= 1.0) & free)
        x = map_inputs(q_in, v_in, a_in)
        assert x.shape == (N_LEGS, N_INPUTS)
        per_leg = self.maps.predict(x)
        if self.fb.enabled and self.fb.monotone_steps > 1:
            x = self._hold_growing(x, a_fb, per_leg)
        if self.fb.cocontract and (per_leg <= 0.0).any():
            self._cocontract(x, per_leg)
        if self._can_recover:
            self._recover(t_s, q_meas, qd_now[0] - q_meas, per_leg, task_now[0])
        return activations_from_legs(per_leg), task_now

    def _hold_growing(self, x: np.ndarray, a_fb: np.ndarray, per_leg: np.ndarray) -> np.ndarray:
        """Hold each leg's answer where it stops growing along its feedback demand (in place on ``per_leg``).

        See ``FeedbackConfig.monotone_steps``. ``x`` are the maps' inputs with the demand ``a_fb``
        (8 joint accelerations) included; the path runs from ``x`` without it to ``x``. Returns
        the inputs each leg's answer was taken at.
        """
        demand = a_fb[_JOINT_IDX]  # (4, 2)
        big = np.abs(demand).max(axis=1) > self.fb.monotone_above
        if not big.any():
            return x
        d = np.zeros_like(x)
        d[:, 4:] = demand
        path = (x - d)[:, None, :] + self._path * d[:, None, :]  # (4, steps + 1, 6)
        u = self.maps.predict_batch(path, clip=False, clip_inputs=True)
        first = u[:, 1] - u[:, 0]
        along = np.einsum("lko,lo->lk", u - u[:, :1], first)
        last = along.shape[1] - 1
        best = last - np.argmax(along[:, ::-1], axis=1)  # the farthest point of the largest value
        held = np.nonzero(big & (best < last))[0]
        if not held.size:
            return x
        x = x.copy()
        for leg in held:
            per_leg[leg] = clip(u[leg, best[leg]], 0.0, 1.0)
            x[leg] = path[leg, best[leg]]
            self.held += 1
        return x

    def _cocontract(self, x: np.ndarray, per_leg: np.ndarray) -> None:
        """Replace answers that ask for a negative tension by the maps' nearest non-negative one (in place).

        See ``FeedbackConfig.cocontract``. ``x`` are the inputs each leg's answer was taken at.
        """
        raw, slopes = self.maps.predict_slopes(x)
        for leg in np.nonzero((raw < 0.0).any(axis=1))[0]:
            per_leg[leg] = clip(nearest_nonnegative(raw[leg], slopes[leg][:, 4:6], self.fb.cocontract_ridge), 0.0, 1.0)
            self.lifted += 1

    def _recover(self, t_s: float, q_meas: np.ndarray, e: np.ndarray, per_leg: np.ndarray,
                 q_task: np.ndarray) -> None:
        """Detect stuck legs, babble them free, and restart their reference blend (in place on ``per_leg``)."""
        fb = self.fb
        far = np.any(np.abs(e[_JOINT_IDX]) > fb.stuck_error, axis=1)  # (4,)
        self._stuck_s = np.where(far, self._stuck_s + self.dt_s, 0.0)
        if np.isnan(self._recover_t0).all() and self._stuck_s.max() < fb.stuck_time_s:
            return  # no leg recovering and none stuck long enough to start: the loop below would do nothing
        babble = None
        for leg in range(N_LEGS):
            joints = _JOINT_IDX[leg]
            if np.isnan(self._recover_t0[leg]):
                if self._stuck_s[leg] < fb.stuck_time_s:
                    continue
                self._recover_t0[leg] = t_s
                self.recoveries += 1
                self.leg_recoveries[leg] += 1
            inner = np.all((q_meas[joints] > self._inner_lo[joints]) & (q_meas[joints] < self._inner_hi[joints]))
            elapsed = t_s - self._recover_t0[leg]
            if (inner and elapsed >= 0.2) or elapsed >= fb.recover_max_s:
                # Free again (or given up for now): follow the task from here.
                self._recover_t0[leg] = np.nan
                self._stuck_s[leg] = 0.0
                self._offset[joints] = q_meas[joints] - q_task[joints]
                self._blend_t0[joints] = t_s
                self._blend_end_s = None
                self._integral[joints] = 0.0
                continue
            self.recovery_s += self.dt_s
            if babble is None:
                babble = self._babble.activation(max(t_s, 0.0))
            per_leg[leg] = babble[_TENDON_IDX[leg]]


# The sets of tensions left free when the others are held at zero (at least one held).
_FREE_SETS = [free for n in (0, 1, 2) for free in itertools.combinations(range(3), n)]


def nearest_nonnegative(answer: np.ndarray, slopes: np.ndarray, ridge: float = COCONTRACT_RIDGE) -> np.ndarray:
    """The non-negative tensions closest to ``answer`` in the joint accelerations they give.

    Args:
        answer: (3,) one leg's tensions; returned as they are if none is below zero.
        slopes: (3, 2) d tension / d acceleration of the leg's maps at the point asked; their
            pseudo-inverse F is the maps' view of how tensions move the two joints.
        ridge: weight of the change in tensions themselves, relative to F's size (||F||^2), so
            that among equally good answers the one nearest ``answer`` is taken.

    Returns:
        (3,) tensions >= 0 minimising d' H d with d = a - answer and H = F'F + ridge ||F||^2 I.
        With three unknowns the optimum is found by trying each set of tensions held at zero
        and solving for the others in closed form; a set whose free tensions come out negative
        is not feasible. Plain floats: this runs on the control tick.
    """
    if (answer >= 0.0).all():
        return answer.copy()
    (s00, s01), (s10, s11), (s20, s21) = slopes.tolist()
    g00 = s00 * s00 + s10 * s10 + s20 * s20
    g01 = s00 * s01 + s10 * s11 + s20 * s21
    g11 = s01 * s01 + s11 * s11 + s21 * s21
    det = g00 * g11 - g01 * g01
    if not det > 1e-12 * g00 * g11:  # the slopes in line, zero or NaN: no view of the accelerations
        return np.maximum(answer, 0.0)
    # F = (S'S)^-1 S', row by row, and H = F'F.
    f0 = [(g11 * u - g01 * v) / det for u, v in ((s00, s01), (s10, s11), (s20, s21))]
    f1 = [(g00 * v - g01 * u) / det for u, v in ((s00, s01), (s10, s11), (s20, s21))]
    h = [[f0[i] * f0[j] + f1[i] * f1[j] for j in range(3)] for i in range(3)]
    w = ridge * (h[0][0] + h[1][1] + h[2][2])
    for i in range(3):
        h[i][i] += w
    r = answer.tolist()
    best, best_cost = [0.0, 0.0, 0.0], None
    for free in _FREE_SETS:
        d = [-v for v in r]  # held at zero: the change is minus the answer
        if len(free) == 1:
            (i,) = free
            d[i] = -sum(h[i][j] * d[j] for j in range(3) if j != i) / h[i][i]
        elif len(free) == 2:
            i, k = free
            (j,) = [m for m in range(3) if m not in free]
            bi, bk = -h[i][j] * d[j], -h[k][j] * d[j]
            dd = h[i][i] * h[k][k] - h[i][k] * h[k][i]
            d[i] = (h[k][k] * bi - h[i][k] * bk) / dd
            d[k] = (h[i][i] * bk - h[k][i] * bi) / dd
        if any(r[m] + d[m] < 0.0 for m in free):
            continue
        cost = sum(d[i] * h[i][j] * d[j] for i in range(3) for j in range(3))
        if best_cost is None or cost < best_cost:
            best, best_cost = [r[m] + d[m] if m in free else 0.0 for m in range(3)], cost
    return np.array(best)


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
