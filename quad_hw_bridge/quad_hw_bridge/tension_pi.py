"""PI control of the twelve tendon tensions: activation in, amplifier voltage out.

Pure module (numpy only, no rclpy): the ``tension_controller`` node wires it to topics, and
in-process experiments (plant + controller + learner without ROS) use it directly.

Per tendon i, at control step k of length dt (a two-degree-of-freedom PI):

    setpoint_n[k] = pretension_n + a_i * (max_tension_n - pretension_n)       a_i clipped to [0, 1]
    reference[k]  = reference[k-1] + alpha * (setpoint_n[k-d] - reference[k-1])
    error_n       = reference[k] - measured tension
    command_v     = feedforward_v_per_n * setpoint_n[k] + kp * error_n + integral_v
    integral_v   += ki * error_n * dt      (only if that does not push a saturated output further)

The feed-forward is the inverse of the drive's static gain: 0.2 A/V * 0.026 N m/A / 5 mm =
1.04 N/V, so about 0.96 V per newton (+10 V = 10.4 N stall tension); it makes the step. The
feedback does not compare the measurement with the raw setpoint but with the *reference*: the
tension the drive should read now if it behaved as modelled, i.e. the setpoint of
d = ``response_delay_steps`` steps ago (in lockstep the tension measured at a tick answers the
command of the tick before, so d = 1) through a first-order lag of ``reference_lag_s``
(alpha = 1 - exp(-dt / reference_lag_s); the motor's current lag and the cable's stretch).
So the PI corrects what the model misses (friction, a weak motor, the legs pulling on the
cables) without kicking the integrator during every step's inevitable delay, which would
otherwise overshoot. With ``reference_lag_s`` = 0 and d = 0 it is the plain PI on
(setpoint - measurement).

The command is clamped to [pretension floor, max_voltage_v], where the floor is the
feed-forward voltage of the pretension: a tendon can only pull, a negative voltage would only
unwind the spool, so the output never drops below what holds the minimal pre-tension and the
tendons never go slack. ``max_voltage_v`` and ``min_voltage_v`` are the amplifier's input
range (+-10 V). An optional slew limit bounds the change of the command per second.

Anti-windup is by conditional integration plus a bound on the integral term: the integrator
does not grow while the output is saturated in the direction the error pushes, and its
contribution never exceeds the amplifier's span.

:class:`TensionController` adds the bookkeeping a node needs: input checks (out-of-range
activations clipped and counted; NaN, infinite, wrong length or stale ones refused and counted,
the last good value held), the watchdog (no *good* activation for ``watchdog_timeout_s`` -> zero
volts, integrators reset: a commander that sends only refused messages is not alive), and the
stamp rule for the PI's step: dt is the difference of the activations' stamps while they move
forward, and the difference of the caller's clock otherwise (a stamp that is zero, repeated or
going backwards, counted). Times are whatever clock the caller uses (sim time in simulation),
in seconds.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from g2p_common.arrays import clip
from g2p_common.names import N_TENDONS
from g2p_common.validate import BadArrayError, finite_array

AMPLIFIER_A_PER_V = 0.2
MOTOR_NM_PER_A = 0.026
SPOOL_RADIUS_M = 0.005
DRIVE_N_PER_V = AMPLIFIER_A_PER_V * MOTOR_NM_PER_A / SPOOL_RADIUS_M
"""Static tension per amplifier volt of a stalled motor on a taut tendon: 1.04 N/V."""

_CLOCK_MISMATCH_S = 86400.0
"""An activation older than this was stamped on another clock (sim time read on wall time)."""


@dataclass(frozen=True)
class TensionPIConfig:
    """Gains and limits of the tension PI, the same for all twelve tendons.

    Attributes:
        kp_v_per_n: proportional gain (V per N of error).
        ki_v_per_n_s: integral gain (V per N s of error).
        feedforward_v_per_n: static feed-forward gain (V per N of setpoint); 0 disables it.
        pretension_n: tension at activation 0, and the floor of the command (N).
        max_tension_n: tension at activation 1 (N).
        min_voltage_v, max_voltage_v: the amplifier's input range (V).
        slew_rate_v_per_s: the largest change of a command per second; 0 = no limit.
        max_dt_s: a control step longer than this (a pause, a stall) is integrated as this long.
        reference_lag_s: time constant of the modelled drive response the feedback compares
            with (s); 0 = no lag.
        response_delay_steps: control steps between a command and the first measurement it
            shows in (1 in lockstep); the reference lags the setpoint by as many steps.

    Raises:
        ValueError: if a value is not finite, a gain is negative, or the limits are inconsistent
            (pretension must be >= 0 and below max_tension; the pretension's feed-forward
            voltage must fit in the amplifier's range).
    """

    kp_v_per_n: float = 0.2
    ki_v_per_n_s: float = 25.0
    feedforward_v_per_n: float = 1.0 / DRIVE_N_PER_V
    pretension_n: float = 0.3
    max_tension_n: float = 10.0
    min_voltage_v: float = -10.0
    max_voltage_v: float = 10.0
    slew_rate_v_per_s: float = 0.0
    max_dt_s: float = 0.05
    reference_lag_s: float = 0.01
    response_delay_steps: int = 1

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        for name in ("kp_v_per_n", "ki_v_per_n_s", "feedforward_v_per_n", "slew_rate_v_per_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.max_dt_s > 0:
            raise ValueError(f"max_dt_s must be > 0, got {self.max_dt_s}")
        if self.reference_lag_s < 0:
            raise ValueError(f"reference_lag_s must be >= 0, got {self.reference_lag_s}")
        if int(self.response_delay_steps) != self.response_delay_steps or not 0 <= self.response_delay_steps <= 100:
            raise ValueError(
                f"response_delay_steps must be a whole number in [0, 100], got {self.response_delay_steps}"
            )
        if not 0 <= self.pretension_n < self.max_tension_n:
            raise ValueError(
                f"need 0 <= pretension_n < max_tension_n, got {self.pretension_n} and {self.max_tension_n}"
            )
        if not self.min_voltage_v < self.max_voltage_v:
            raise ValueError(f"need min_voltage_v < max_voltage_v, got {self.min_voltage_v}, {self.max_voltage_v}")
        if not self.min_voltage_v <= self.floor_v <= self.max_voltage_v:
            raise ValueError(
                f"the pretension's feed-forward voltage {self.floor_v:.3f} V is outside the amplifier range "
                f"[{self.min_voltage_v}, {self.max_voltage_v}] V; lower pretension_n or feedforward_v_per_n"
            )

    @property
    def floor_v(self) -> float:
        """The lowest command: the feed-forward voltage that holds the pretension (V)."""
        return self.feedforward_v_per_n * self.pretension_n

    def setpoint_n(self, activation: np.ndarray) -> np.ndarray:
        """Tension setpoints (N) for activations already clipped to [0, 1]."""
        return self.pretension_n + activation * (self.max_tension_n - self.pretension_n)


class TensionPI:
    """Twelve independent PI loops with feed-forward, anti-windup, clamping and a slew limit.

    Args:
        config: gains and limits.
        n: number of tendons (12 on the robot).
    """

    def __init__(self, config: TensionPIConfig, n: int = N_TENDONS) -> None:
        self.n = n
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Zero the integrators; the next step starts the reference at its setpoint."""
        self.integral_v = np.zeros(self.n)
        self.last_command_v: np.ndarray | None = None
        self.reference_n: np.ndarray | None = None
        self._setpoints: collections.deque[np.ndarray] = collections.deque()

    def set_config(self, config: TensionPIConfig) -> None:
        """Change gains or limits at run time; the integral is re-bounded to the new limits."""
        if config.response_delay_steps != self.config.response_delay_steps:
            self._setpoints.clear()
            self.reference_n = None
        self.config = config
        bound = config.max_voltage_v - config.min_voltage_v
        np.clip(self.integral_v, -bound, bound, out=self.integral_v)

    def step(self, activation: np.ndarray, tension_n: np.ndarray | None, dt_s: float) -> np.ndarray:
        """One control step.

        Args:
            activation: (n,) activations, already checked finite and clipped to [0, 1].
            tension_n: (n,) measured tensions (N), or None before any measurement arrived
                (then the command is feed-forward only and the integrators hold).
            dt_s: time since the previous step (s); clamped to [0, max_dt_s].

        Returns:
            (n,) amplifier voltages (V), a new array.
        """
        cfg = self.config
        dt = min(max(dt_s, 0.0), cfg.max_dt_s)
        setpoint = cfg.setpoint_n(activation)
        reference = self._advance_reference(setpoint, dt)
        base = cfg.feedforward_v_per_n * setpoint
        lo, hi = cfg.floor_v, cfg.max_voltage_v
        if tension_n is None:
            command = base + self.integral_v
        else:
            error = reference - tension_n
            proportional = cfg.kp_v_per_n * error
            trial = self.integral_v + cfg.ki_v_per_n_s * error * dt
            unsat = base + proportional + trial
            # Conditional integration: hold the integrator where the output is saturated and the
            # error pushes it further into saturation.
            winding = ((unsat > hi) & (error > 0)) | ((unsat < lo) & (error < 0))
            self.integral_v = np.where(winding, self.integral_v, trial)
            bound = hi - cfg.min_voltage_v
            self.integral_v = clip(self.integral_v, -bound, bound)
            command = base + proportional + self.integral_v
        if cfg.slew_rate_v_per_s > 0 and self.last_command_v is not None:
            max_step = cfg.slew_rate_v_per_s * dt
            command = clip(command, self.last_command_v - max_step, self.last_command_v + max_step)
        command = clip(command, lo, hi)
        self.last_command_v = command
        return command.copy()

    def _advance_reference(self, setpoint: np.ndarray, dt: float) -> np.ndarray:
        """The modelled measured tension at this step: the delayed setpoint through the lag."""
        cfg = self.config
        if self.reference_n is None:
            self.reference_n = setpoint.copy()
            self._setpoints.clear()
        self._setpoints.append(setpoint)
        while len(self._setpoints) > cfg.response_delay_steps + 1:
            self._setpoints.popleft()
        delayed = self._setpoints[0]
        alpha = 1.0 - math.exp(-dt / cfg.reference_lag_s) if cfg.reference_lag_s > 0 else 1.0
        self.reference_n = self.reference_n + alpha * (delayed - self.reference_n)
        return self.reference_n


@dataclass
class ControllerCounters:
    """What the controller counted since start (for logs and diagnostics)."""

    commands: int = 0
    activations_clipped: int = 0
    """Activation messages with at least one value outside [0, 1] (clipped, then used)."""
    activations_rejected: int = 0
    """Activation messages refused (NaN, infinite, wrong length, stale); the last good one held."""
    activations_stale: int = 0
    """Of those, the ones refused for a stamp older than the watchdog timeout."""
    refused_since_good: int = 0
    """Activations refused since the last good one (0 while good ones arrive)."""
    stamps_unusable: int = 0
    """Accepted activations whose stamp was zero, repeated or going backwards: their PI step
    was taken from the caller's clock instead."""
    tensions_rejected: int = 0
    """Tension measurements refused; the last good one held."""
    watchdog_trips: int = 0
    """Times the watchdog zeroed the outputs because activations stopped."""
    tensions_late: int = 0
    """Activations answered with a tension measurement older than the activation's stamp."""
    last_error: str = field(default="")


class TensionController:
    """The PI plus input checks and the activation watchdog, as the node uses it.

    Args:
        config: PI gains and limits.
        watchdog_timeout_s: silence of activations after which the output is zero (s, > 0).
        nominal_dt_s: step length assumed for the first step after (re)start (s, > 0),
            normally 1 / control_rate.

    Raises:
        ValueError: on a non-positive timeout or step.
    """

    def __init__(self, config: TensionPIConfig, watchdog_timeout_s: float = 0.1,
                 nominal_dt_s: float = 0.01, n: int = N_TENDONS) -> None:
        if not (math.isfinite(watchdog_timeout_s) and watchdog_timeout_s > 0):
            raise ValueError(f"watchdog_timeout_s must be > 0, got {watchdog_timeout_s}")
        if not (math.isfinite(nominal_dt_s) and nominal_dt_s > 0):
            raise ValueError(f"nominal_dt_s must be > 0, got {nominal_dt_s}")
        self.n = n
        self.pi = TensionPI(config, n)
        self.watchdog_timeout_s = watchdog_timeout_s
        self.nominal_dt_s = nominal_dt_s
        self.counters = ControllerCounters()
        self.activation: np.ndarray | None = None
        self.tension_n: np.ndarray | None = None
        self._last_activation_s: float | None = None
        self._last_now_s: float | None = None  # caller's clock at the last step
        self._last_stamp_s: float | None = None  # the stamp stream's latest since the last (re)start
        self._stamp_chain = False  # the last step had a usable stamp
        self.tripped = True  # no activation yet: outputs are zero

    def set_tension(self, tension: np.ndarray | list[float]) -> bool:
        """Take a tension measurement (N). Returns False (and counts) if it was refused."""
        try:
            self.tension_n = finite_array(tension, self.n, "tendon tension")
        except BadArrayError as exc:
            self.counters.tensions_rejected += 1
            self.counters.last_error = str(exc)
            return False
        return True

    def set_activation(self, activation: np.ndarray | list[float], now_s: float,
                       stamp_s: float | None = None) -> bool:
        """Take an activation command received at ``now_s``, stamped ``stamp_s`` (optional).

        Values outside [0, 1] are clipped (the message is counted once). A message with NaN,
        infinite values or the wrong length, or with a non-zero stamp older than the watchdog
        timeout (stale), is refused and counted, and the last good activation is held until
        the watchdog trips: a refused message is no sign of life. A zero stamp is "unstamped"
        (a bare ``ros2 topic pub``), not stale.

        Returns:
            True if the activation was accepted (possibly clipped), False if refused.
        """
        c = self.counters
        if stamp_s is not None and stamp_s > 0 and now_s - stamp_s > self.watchdog_timeout_s:
            c.activations_rejected += 1
            c.activations_stale += 1
            c.refused_since_good += 1
            age_s = now_s - stamp_s
            c.last_error = (f"activation stamped {stamp_s:.3f} s is {age_s:.3f} s old "
                            f"(more than watchdog_timeout {self.watchdog_timeout_s:g} s)")
            if age_s > _CLOCK_MISMATCH_S:
                c.last_error += ("; is this node on its commander's clock (use_sim_time:=true in "
                                 "simulation)?")
            return False
        try:
            a = finite_array(activation, self.n, "activation")
        except BadArrayError as exc:
            c.activations_rejected += 1
            c.refused_since_good += 1
            c.last_error = str(exc)
            return False
        if a.min() < 0.0 or a.max() > 1.0:
            c.activations_clipped += 1
            np.clip(a, 0.0, 1.0, out=a)
        self.activation = a
        self._last_activation_s = now_s
        c.refused_since_good = 0
        return True

    def stale(self, now_s: float) -> bool:
        """True if no good activation arrived within the watchdog timeout before ``now_s``."""
        return self._last_activation_s is None or now_s - self._last_activation_s > self.watchdog_timeout_s

    def command(self, now_s: float, step_s: float | None = None) -> np.ndarray:
        """The voltages (V) to apply: the PI output, or zeros if the watchdog tripped.

        Args:
            now_s: the caller's clock: the watchdog compares it with the last good activation's
                arrival, and its differences give the PI's dt when ``step_s`` cannot.
            step_s: the stamp of this control step (the activation's): while stamps move
                forward, their differences give the PI's dt. A stamp that is zero (but the
                first after a (re)start), repeated or going backwards is counted
                (``stamps_unusable``) and the step taken from ``now_s`` instead. None: the step
                is taken from ``now_s``, uncounted.

        Without a good activation yet, or after the watchdog tripped, the output is zero and
        the integrators are reset; only a good activation received after the trip restarts
        the outputs, so a restarted commander starts from a clean state. The first step after
        a (re)start, or after the clock went back, is ``nominal_dt_s`` long.
        """
        self.counters.commands += 1
        if self.activation is None or self.stale(now_s):
            self._trip()
            return np.zeros(self.n)
        usable = False
        prev_stamp_s = self._last_stamp_s
        if step_s is not None:
            # The first stamp after a (re)start may be zero (a simulation's first tick); after it, a
            # zero stamp is an unstamped message, and one going back starts a new stream from there.
            usable = step_s >= 0 and (prev_stamp_s is None or step_s > prev_stamp_s)
            if not usable:
                self.counters.stamps_unusable += 1
            if usable or step_s > 0:
                self._last_stamp_s = step_s
        if self.tripped or self._last_now_s is None:
            dt = self.nominal_dt_s  # a (re)start
        elif usable and self._stamp_chain:
            dt = step_s - prev_stamp_s
        elif now_s < self._last_now_s:
            dt = self.nominal_dt_s  # the clock jumped back (a restarted simulation)
        else:
            dt = now_s - self._last_now_s
        self._stamp_chain = usable
        self.tripped = False
        self._last_now_s = now_s
        return self.pi.step(self.activation, self.tension_n, dt)

    def watchdog(self, now_s: float) -> bool:
        """Check the watchdog at ``now_s``; return True if it has just tripped (outputs now zero)."""
        if not self.tripped and self.stale(now_s):
            self._trip()
            return True
        return False

    def _trip(self) -> None:
        if not self.tripped:
            self.counters.watchdog_trips += 1
        self.tripped = True
        self.pi.reset()
        self.activation = None  # only a fresh good activation restarts the outputs
        self._last_now_s = None
        self._last_stamp_s = None
        self._stamp_chain = False


@dataclass(frozen=True)
class StepMetrics:
    """How one tendon's tension answered a setpoint step.

    Attributes:
        rise_time_s: 10 % to 90 % of the step (linear interpolation between samples).
        overshoot_pct: peak beyond the target, in % of the step (0 if it never passed it).
        steady_state_error_n: |mean of the last ``tail_s`` of the record - target| (N).
        settling_time_s: from the step until the tension stays within a band around the
            target: 2 % of the step, but at least 0.05 N.
    """

    rise_time_s: float
    overshoot_pct: float
    steady_state_error_n: float
    settling_time_s: float


def step_metrics(times_s: np.ndarray, tension_n: np.ndarray, step_time_s: float, initial_n: float,
                 target_n: float, tail_s: float = 0.2) -> StepMetrics:
    """Rise time, overshoot, steady-state error and settling time of one step response.

    Args:
        times_s: (m,) sample times, increasing; samples from ``step_time_s`` on are the response.
        tension_n: (m,) measured tension at those times.
        step_time_s: when the setpoint stepped.
        initial_n: the tension before the step (e.g. the mean of the last samples before it).
        target_n: the setpoint after the step (must differ from ``initial_n``).
        tail_s: length of the record's end averaged for the steady-state error (s).

    Returns:
        The metrics; rise or settling time is NaN if the response never got there.

    Raises:
        ValueError: on mismatched arrays, no samples after the step, or a zero step.
    """
    t = np.asarray(times_s, dtype=np.float64)
    y = np.asarray(tension_n, dtype=np.float64)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"times and tensions must be 1-D of one length, got {t.shape} and {y.shape}")
    step = target_n - initial_n
    if step == 0:
        raise ValueError("the step is zero: initial_n equals target_n")
    after = t >= step_time_s
    if np.count_nonzero(after) < 2:
        raise ValueError("fewer than 2 samples after the step")
    t, y = t[after], y[after]
    frac = (y - initial_n) / step

    def crossing(level: float) -> float:
        above = np.nonzero(frac >= level)[0]
        if above.size == 0:
            return math.nan
        i = int(above[0])
        if i == 0:
            return float(t[0])
        f0, f1 = frac[i - 1], frac[i]
        return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))

    rise = crossing(0.9) - crossing(0.1)
    overshoot = max(0.0, float(frac.max() - 1.0) * 100.0)
    tail = y[t >= t[-1] - tail_s]
    sse = abs(float(tail.mean()) - target_n)
    band = max(0.02 * abs(step), 0.05)
    outside = np.nonzero(np.abs(y - target_n) > band)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == y.size - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1] - step_time_s)
    return StepMetrics(rise, overshoot, sse, settling)
