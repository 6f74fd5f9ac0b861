"""The command delay of the loop, measured from a babbling record.

The learner knows nothing of its plant, but the delay between the activation it sends and the
acceleration it sees matters to the position-error feedback of the trials: it turns unstable when
the loop delay grows and its gains do not shrink (a 20 ms command delay took the default gains
from 0.5 deg to 17-18 deg in the 15th trial). The training pairs keep their ``lag_ticks``: moving
it with the delay was measured and is worse (docs/results.md, "Learning").

Babbling holds random activations for random durations, so every switch is a step input.
Per joint, a least-squares fit of the measured acceleration (second differences of the
encoder angles, no smoothing, which would smear the timing) on the leg's three activations at
lags 0..K-1 (a finite impulse response), plus the pose and velocity terms that gravity and
damping bring, gives an impulse response whose largest tap is where the acceleration follows
the command. With the default plant (3 ms of command delay, one 10 ms tick per control step)
that tap is lag 0; each further tick of delay moves it one lag later. The 8 joints' responses,
each normalised to its largest tap, are averaged and their peak read off.

The estimate is in whole control ticks beyond the reference (the plant the defaults were tuned
on); :func:`delayed_gains` says how the feedback slows with it. It comes with a confidence: the
share of the 8 joints whose own response peaks within a tick of the mean's peak. The learner
takes an estimate only if it is :attr:`DelayEstimate.reliable`: clear, from a record of at
least ``MIN_RELIABLE_TICKS`` ticks, and with a confidence of at least ``MIN_CONFIDENCE``;
otherwise it keeps the delay it had (the default, 0, before any) and says so. A 10 s babbling
run over the graph once read 5 ticks on the default plant (whose delay is the reference's) and
cut kp from 400 to 114; 60 s runs read the default plant as 0 and a 23 ms delay as 2 ticks.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from g2p_common.names import LEGS, N_JOINTS, N_TENDONS, leg_joint_indices, leg_tendon_indices
from g2p_learner.dataset import split_at_gaps

DEFAULT_TAPS = 12  # lags fitted (ticks); longer delays than taps - 1 read as unclear
MIN_PEAK_RATIO = 1.5  # the peak tap over the median tap below which the record says nothing clear
MIN_RELIABLE_TICKS = 2500  # a shorter record's estimate is not used (25 s of babbling at 100 Hz)
MIN_CONFIDENCE = 0.5  # share of joints that must agree with the peak for the estimate to be used


@dataclass(frozen=True)
class DelayEstimate:
    """What a babbling record says about the command delay.

    Attributes:
        ticks: control ticks of delay beyond the reference plant's (0 when unclear).
        profile: mean normalised impulse-response magnitude per lag (length = taps).
        peak_ratio: the profile's peak over its median (how clear the estimate is).
        clear: whether the peak stood out enough (``peak_ratio >= MIN_PEAK_RATIO``).
        confidence: share (0..1) of the joints whose own response peaks within one tick of
            the profile's peak.
        record_ticks: ticks of the record the estimate came from.
    """

    ticks: int
    profile: np.ndarray
    peak_ratio: float
    clear: bool
    confidence: float = 0.0
    record_ticks: int = 0

    @property
    def reliable(self) -> bool:
        """Clear, from a long enough record, and agreed on by enough joints: the learner uses it."""
        return self.clear and self.record_ticks >= MIN_RELIABLE_TICKS and self.confidence >= MIN_CONFIDENCE

    def describe(self) -> str:
        shape = " ".join(f"{p:.2f}" for p in self.profile[:6])
        if not self.clear:
            return (f"no clear command delay in the babbling record (peak ratio {self.peak_ratio:.2f}, confidence "
                    f"{self.confidence:.2f}; taps {shape} ...)")
        said = (f"command delay {self.ticks} tick(s) beyond the reference (peak ratio {self.peak_ratio:.2f}, "
                f"confidence {self.confidence:.2f}; taps {shape} ...)")
        if self.record_ticks < MIN_RELIABLE_TICKS:
            return f"{said}, from {self.record_ticks} ticks: too short a record to rely on (needs {MIN_RELIABLE_TICKS})"
        if self.confidence < MIN_CONFIDENCE:
            return f"{said}: too few joints agree to rely on it (needs confidence {MIN_CONFIDENCE:.2f})"
        return said


def estimate_delay(position: np.ndarray, activation: np.ndarray, taps: int = DEFAULT_TAPS,
                   t_s: np.ndarray | None = None) -> DelayEstimate:
    """Estimate the command delay from one babbling record.

    Args:
        position: (n, 8) measured joint angles (rad), one row per control tick.
        activation: (n, 12) activations sent at those ticks.
        taps: lags of the fitted impulse response (2..50).
        t_s: (n,) tick times (s); where given, rows whose lags or differences reach across a
            gap in the record (:func:`g2p_learner.dataset.split_at_gaps`) are left out of the fit.

    Returns:
        the estimate (ticks 0 when the record shows no clear peak).

    Raises:
        ValueError: on mismatched shapes, non-finite values, or a record too short for the fit.
    """
    q = np.asarray(position, dtype=np.float64)
    a = np.asarray(activation, dtype=np.float64)
    if not 2 <= taps <= 50:
        raise ValueError(f"taps must be in 2..50, got {taps}")
    if q.ndim != 2 or q.shape[1] != N_JOINTS or a.shape != (q.shape[0], N_TENDONS):
        raise ValueError(f"expected position (n, {N_JOINTS}) and activation (n, {N_TENDONS}), "
                         f"got {q.shape} and {a.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(a))):
        raise ValueError("position and activation must be finite")
    n = q.shape[0] - 2
    n_cols = 1 + 3 * taps + 8
    if n < 10 * n_cols:
        raise ValueError(f"a record of {q.shape[0]} ticks is too short to estimate the delay "
                         f"(at least {10 * n_cols + 2} needed)")
    use = np.arange(n) >= taps  # rows whose lags all lie in the record
    if t_s is not None:
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        if t.size != q.shape[0]:
            raise ValueError(f"expected {q.shape[0]} tick times, got {t.size}")
        piece = np.zeros(t.size, dtype=np.int64)
        for k, (start, _) in enumerate(split_at_gaps(t)):
            piece[start:] = k
        rows = np.arange(n)
        use &= piece[np.maximum(rows - taps + 1, 0)] == piece[rows + 2]  # lags and differences in one piece
    acc = q[2:] - 2.0 * q[1:-1] + q[:-2]  # row i: acceleration about tick i + 1
    vel = np.vstack([np.zeros((1, N_JOINTS)), np.diff(q, axis=0)])[:n]  # causal: known at tick i
    responses = []
    for leg in LEGS:
        joints, tendons = list(leg_joint_indices(leg)), list(leg_tendon_indices(leg))
        a_leg = a[:n, tendons]
        cols = [np.ones((n, 1))]
        for k in range(taps):
            shifted = np.zeros_like(a_leg)
            shifted[k:] = a_leg[:n - k]
            cols.append(shifted)
        q_leg = q[:n, joints]
        cols += [q_leg, np.sin(q_leg), np.cos(q_leg), vel[:, joints]]
        X = np.concatenate(cols, axis=1)
        coef, *_ = np.linalg.lstsq(X[use], acc[use][:, joints], rcond=None)
        for j in range(len(joints)):
            h = np.abs(coef[1:1 + 3 * taps, j].reshape(taps, 3)).sum(axis=1)
            if h.max() > 0:
                responses.append(h / h.max())
    if not responses:
        return DelayEstimate(0, np.zeros(taps), 0.0, False, 0.0, q.shape[0])
    profile = np.mean(responses, axis=0)
    peak = int(np.argmax(profile))
    ratio = float(profile[peak] / max(float(np.median(profile)), 1e-12))
    clear = ratio >= MIN_PEAK_RATIO and peak < taps - 1
    agree = float(np.mean([abs(int(np.argmax(h)) - peak) <= 1 for h in responses])) * len(responses) / N_JOINTS
    return DelayEstimate(peak if clear else 0, profile, ratio, clear, agree, q.shape[0])


def delayed_gains(kp: float, kv: float, ki: float, lag_ticks: int, delay_ticks: int) -> tuple[float, float, float]:
    """Feedback gains for a loop ``delay_ticks`` slower than the one ``kp, kv, ki`` were tuned on.

    Every gain is scaled by L0 / L, where L0 = max(lag_ticks, 1) is the pairing lag of the
    reference plant and L = L0 + delay_ticks: the loop's bandwidth falls by sqrt(L0 / L), and so
    does its damping ratio, since the velocity error (filtered, and as late as the rest) is the
    part of the feedback that loses most with the delay. Measured in-process, trial 15 in deg: at
    20 ms (2 ticks beyond the reference; seeds 1 / 2) kp 200, kv 20 give 0.97 / 0.71 against
    1.02 / 0.90 with kv 28.3 (the damping ratio kept) and 16.7 (seed 2) with kp 400, kv 40; at
    10 ms (seed 2) kp 267, kv 26.7 give 0.57 against 2.11.

    Raises:
        ValueError: for a negative delay.
    """
    if delay_ticks < 0:
        raise ValueError(f"delay_ticks must be >= 0, got {delay_ticks}")
    base = max(int(lag_ticks), 1)
    r = base / (base + int(delay_ticks))
    return kp * r, kv * r, ki * r


class CommandDelay:
    """The learner's command delay beyond the reference plant's, in whole control ticks, and the
    feedback gains it gives: the ``delay_estimation`` component (settings group ``delay``).

    ``delay.ticks`` >= 0 fixes it; -1 estimates it from each babbling run (:meth:`babbled`),
    keeping the delay in use when the estimate is not reliable. A delay of 0 leaves the gains
    as they are.
    """

    def __init__(self, ticks_setting: int) -> None:
        self.ticks = max(int(ticks_setting), 0)
        self.estimate: DelayEstimate | None = None

    def babbled(self, position: np.ndarray, activation: np.ndarray, t_s: np.ndarray, ticks_setting: int,
                log, feedback) -> None:
        """Take a babbling record's estimate (with ``ticks_setting`` -1); ``feedback()`` gives the
        feedback settings the new delay leads to, for the log."""
        if ticks_setting >= 0:
            return
        try:
            est = estimate_delay(position, activation, t_s=t_s)
        except ValueError as exc:
            log(f"babbling: command delay not estimated ({exc}); keeping {self.ticks} tick(s)")
            return
        self.estimate = est
        if not est.reliable:
            log(f"babbling: {est.describe()}; keeping {self.ticks} tick(s)")
            return
        self.ticks = est.ticks
        fb = feedback()
        log(f"babbling: {est.describe()}; feedback kp {fb.kp:.0f} kv {fb.kv:.1f}")

    def feedback(self, fb, lag_ticks: int):
        """``fb`` (a FeedbackConfig) with its gains slowed for this delay (:func:`delayed_gains`)."""
        if self.ticks == 0:
            return fb
        kp, kv, ki = delayed_gains(fb.kp, fb.kv, fb.ki, lag_ticks, self.ticks)
        return replace(fb, kp=kp, kv=kv, ki=ki)


__all__ = ["DEFAULT_TAPS", "MIN_CONFIDENCE", "MIN_PEAK_RATIO", "MIN_RELIABLE_TICKS",
           "CommandDelay", "DelayEstimate", "delayed_gains", "estimate_delay"]
