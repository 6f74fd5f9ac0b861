"""Pure tests of the tension PI core: mapping, integral action, anti-windup, clamps, watchdog, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from g2p_common.names import N_TENDONS
from quad_hw_bridge.tension_pi import (
    DRIVE_N_PER_V,
    TensionController,
    TensionPI,
    TensionPIConfig,
    step_metrics,
)

DT = 0.01


class LagDrive:
    """A drive for the unit tests: tension follows strength * 1.04 N/V * u, minus a friction
    offset, through a first-order lag; it cannot push (tension >= 0)."""

    def __init__(self, strength=1.0, friction_n=0.3, tau_s=0.006, n=N_TENDONS):
        self.strength = np.full(n, strength) if np.isscalar(strength) else np.asarray(strength)
        self.friction_n = friction_n
        self.tau_s = tau_s
        self.tension_n = np.zeros(n)

    def step(self, u, dt):
        target = np.maximum(self.strength * DRIVE_N_PER_V * u - self.friction_n, 0.0)
        self.tension_n += (target - self.tension_n) * (1.0 - np.exp(-dt / self.tau_s))
        return self.tension_n.copy()


def run(pi: TensionPI, drive: LagDrive, activation, steps: int):
    tension = drive.tension_n.copy()
    out = []
    for _ in range(steps):
        u = pi.step(np.asarray(activation, dtype=float), tension, DT)
        tension = drive.step(u, DT)
        out.append((u, tension))
    return out


def test_activation_maps_linearly_from_pretension_to_max_tension():
    cfg = TensionPIConfig(pretension_n=0.5, max_tension_n=10.0)
    np.testing.assert_allclose(cfg.setpoint_n(np.array([0.0, 0.5, 1.0])), [0.5, 5.25, 10.0])


def test_integral_action_removes_the_friction_offset():
    cfg = TensionPIConfig()
    act = np.full(N_TENDONS, 0.4)
    setpoint = cfg.setpoint_n(act)
    hist = run(TensionPI(cfg), LagDrive(friction_n=0.4), act, 300)
    assert np.abs(hist[-1][1] - setpoint).max() < 0.01
    # Without the integrator the same loop keeps an offset: the test above is not vacuous.
    p_only = TensionPIConfig(ki_v_per_n_s=0.0)
    hist_p = run(TensionPI(p_only), LagDrive(friction_n=0.4), act, 300)
    assert np.abs(hist_p[-1][1] - setpoint).min() > 0.2


def test_weak_motor_is_compensated_by_feedback():
    cfg = TensionPIConfig()
    act = np.full(N_TENDONS, 0.5)
    hist = run(TensionPI(cfg), LagDrive(strength=0.7, friction_n=0.1), act, 400)
    np.testing.assert_allclose(hist[-1][1], cfg.setpoint_n(act), atol=0.02)


def test_output_stays_in_range_and_never_below_the_pretension_floor():
    cfg = TensionPIConfig(kp_v_per_n=50.0, ki_v_per_n_s=500.0)
    pi = TensionPI(cfg)
    rng = np.random.default_rng(0)
    for _ in range(500):
        u = pi.step(rng.uniform(0, 1, N_TENDONS), rng.uniform(-5, 30, N_TENDONS), DT)
        assert np.all(u <= cfg.max_voltage_v) and np.all(u >= cfg.floor_v)
    assert cfg.floor_v == pytest.approx(cfg.pretension_n / DRIVE_N_PER_V)
    # A tendon pulled above its setpoint (e.g. by the leg) is still held taut, not unwound.
    u = TensionPI(cfg).step(np.zeros(N_TENDONS), np.full(N_TENDONS, 8.0), DT)
    np.testing.assert_allclose(u, cfg.floor_v)


def test_anti_windup_recovers_quickly_after_saturation():
    cfg = TensionPIConfig()
    pi = TensionPI(cfg)
    drive = LagDrive(strength=0.4)  # at most ~4 N: activation 1 (10 N) saturates the output
    hist = run(pi, drive, np.ones(N_TENDONS), 500)
    assert np.allclose(hist[-1][0], cfg.max_voltage_v)
    # A plain integrator would have summed the whole saturated error; this one held still.
    errors = np.array([cfg.setpoint_n(np.ones(N_TENDONS)) - t for _, t in hist])
    naive_v = cfg.ki_v_per_n_s * errors.sum(axis=0) * DT
    assert np.all(naive_v > 100.0)
    assert np.all(np.abs(pi.integral_v) < 5.0)
    # It leaves saturation within a few steps once the demand is reachable again.
    hist = run(pi, drive, np.full(N_TENDONS, 0.2), 10)
    first_unsat = next(i for i, (u, _) in enumerate(hist) if np.all(u < cfg.max_voltage_v - 1e-9))
    assert first_unsat <= 2


def test_slew_limit_bounds_the_change_per_step():
    cfg = TensionPIConfig(slew_rate_v_per_s=100.0)
    pi = TensionPI(cfg)
    u0 = pi.step(np.zeros(N_TENDONS), np.zeros(N_TENDONS), DT)
    u1 = pi.step(np.ones(N_TENDONS), np.zeros(N_TENDONS), DT)
    np.testing.assert_allclose(u1 - u0, 100.0 * DT)


def test_feedforward_only_before_the_first_measurement():
    cfg = TensionPIConfig()
    u = TensionPI(cfg).step(np.full(N_TENDONS, 0.5), None, DT)
    np.testing.assert_allclose(u, cfg.feedforward_v_per_n * cfg.setpoint_n(np.full(N_TENDONS, 0.5)))


@pytest.mark.parametrize("kwargs, match", [
    (dict(kp_v_per_n=-1.0), "kp_v_per_n must be >= 0"),
    (dict(ki_v_per_n_s=float("nan")), "finite"),
    (dict(pretension_n=-0.1), "pretension"),
    (dict(pretension_n=10.0, max_tension_n=10.0), "pretension"),
    (dict(min_voltage_v=5.0, max_voltage_v=5.0), "min_voltage_v < max_voltage_v"),
    (dict(pretension_n=9.0, max_voltage_v=2.0), "outside the amplifier range"),
    (dict(max_dt_s=0.0), "max_dt_s"),
])
def test_bad_config_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TensionPIConfig(**kwargs)


def make_controller(**kw) -> TensionController:
    return TensionController(TensionPIConfig(), watchdog_timeout_s=0.1, nominal_dt_s=DT, **kw)


def test_out_of_range_activations_are_clipped_and_counted():
    c = make_controller()
    a = np.full(N_TENDONS, 0.5)
    a[2], a[7] = 1.4, -0.2
    assert c.set_activation(a, 0.0)
    assert c.counters.activations_clipped == 1
    assert c.activation[2] == 1.0 and c.activation[7] == 0.0


@pytest.mark.parametrize("bad", [
    [0.5] * 11,
    [0.5] * 13,
    [0.5] * 11 + [float("nan")],
    [0.5] * 11 + [float("inf")],
])
def test_malformed_activations_are_refused_and_the_last_good_one_held(bad):
    c = make_controller()
    c.set_tension(np.zeros(N_TENDONS))
    good = np.full(N_TENDONS, 0.3)
    assert c.set_activation(good, 0.0)
    c.command(0.0)
    assert not c.set_activation(bad, 0.01)
    assert c.counters.activations_rejected == 1
    assert "activation" in c.counters.last_error
    np.testing.assert_array_equal(c.activation, good)
    assert np.all(c.command(0.01) > 0)  # still driven from the held activation


def test_malformed_tensions_are_refused():
    c = make_controller()
    assert c.set_tension(np.full(N_TENDONS, 1.0))
    assert not c.set_tension([1.0] * 11)
    assert not c.set_tension([1.0] * 11 + [float("nan")])
    assert c.counters.tensions_rejected == 2
    np.testing.assert_array_equal(c.tension_n, np.full(N_TENDONS, 1.0))


def test_watchdog_zeroes_outputs_resets_and_needs_a_fresh_activation():
    c = make_controller()
    np.testing.assert_array_equal(c.command(0.0), np.zeros(N_TENDONS))  # nothing received yet
    c.set_tension(np.zeros(N_TENDONS))
    t = 0.0
    for _ in range(20):
        c.set_activation(np.full(N_TENDONS, 0.5), t)
        u = c.command(t)
        t += DT
    assert np.all(u > 3.0)
    assert np.any(c.pi.integral_v != 0)
    assert not c.watchdog(t + 0.05)  # within the timeout
    assert c.watchdog(t + 0.2)  # tripped now
    assert not c.watchdog(t + 0.3)  # only once
    assert c.counters.watchdog_trips == 1
    np.testing.assert_array_equal(c.pi.integral_v, np.zeros(N_TENDONS))
    np.testing.assert_array_equal(c.command(t + 0.3), np.zeros(N_TENDONS))
    # A refused activation after the trip does not restart the motors on the stale value.
    c.set_activation([float("nan")] * N_TENDONS, t + 0.31)
    np.testing.assert_array_equal(c.command(t + 0.31), np.zeros(N_TENDONS))
    c.set_activation(np.full(N_TENDONS, 0.2), t + 0.32)
    assert np.all(c.command(t + 0.32) > 0)


def test_dt_comes_from_step_times_and_a_clock_jump_back_is_a_restart():
    c = make_controller()
    c.set_tension(np.zeros(N_TENDONS))
    c.set_activation(np.full(N_TENDONS, 0.2), 10.0)
    c.command(10.0, step_s=10.0)
    i1 = c.pi.integral_v.copy()
    c.set_activation(np.full(N_TENDONS, 0.2), 10.02)
    c.command(10.02, step_s=10.02)
    i2 = c.pi.integral_v.copy()
    np.testing.assert_allclose(i2 - i1, 2 * i1)  # twice the nominal step, same error
    c.set_activation(np.full(N_TENDONS, 0.2), 0.0)  # the clock went back (a sim reset)
    c.command(0.0, step_s=0.0)
    np.testing.assert_allclose(c.pi.integral_v - i2, i1)


def test_bad_controller_settings_are_refused():
    with pytest.raises(ValueError, match="watchdog_timeout_s"):
        TensionController(TensionPIConfig(), watchdog_timeout_s=0.0)
    with pytest.raises(ValueError, match="nominal_dt_s"):
        TensionController(TensionPIConfig(), nominal_dt_s=float("nan"))


def test_reference_model_removes_the_integrator_kick_of_a_step():
    act_low, act_high = np.full(N_TENDONS, 0.1), np.full(N_TENDONS, 0.6)
    results = {}
    for name, cfg in {
        "reference": TensionPIConfig(),
        "plain": TensionPIConfig(reference_lag_s=0.0, response_delay_steps=0),
    }.items():
        pi, drive = TensionPI(cfg), LagDrive(friction_n=0.0)
        run(pi, drive, act_low, 100)
        hist = run(pi, drive, act_high, 50)
        tension = np.array([t for _, t in hist])
        setpoint = cfg.setpoint_n(act_high)
        results[name] = ((tension.max() - setpoint[0]) / (setpoint[0] - cfg.setpoint_n(act_low)[0]),
                         np.abs(tension[-1] - setpoint).max())
    # Both settle on the setpoint; the plain PI overshoots from its integrator's kick, the
    # two-degree-of-freedom one (feedback against the modelled response) hardly at all.
    assert results["reference"][1] < 0.01 and results["plain"][1] < 0.05
    assert results["reference"][0] < 0.02
    assert results["plain"][0] > 0.05


@pytest.mark.parametrize("kwargs, match", [
    (dict(reference_lag_s=-0.01), "reference_lag_s"),
    (dict(response_delay_steps=-1), "response_delay_steps"),
    (dict(response_delay_steps=1.5), "response_delay_steps"),
])
def test_bad_reference_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TensionPIConfig(**kwargs)


def test_step_metrics_of_known_responses():
    t = np.arange(0.0, 2.0, 0.001)
    tau = 0.05
    y = np.where(t < 0.5, 1.0, 1.0 + 4.0 * (1.0 - np.exp(-(t - 0.5) / tau)))
    m = step_metrics(t, y, 0.5, 1.0, 5.0)
    assert m.rise_time_s == pytest.approx(tau * np.log(9.0), abs=2e-3)  # 10-90 % of a first-order lag
    assert m.overshoot_pct == 0.0
    assert m.steady_state_error_n < 1e-6
    assert m.settling_time_s == pytest.approx(tau * np.log(4.0 / 0.08), abs=2e-3)
    # A second-order underdamped response: overshoot exp(-zeta pi / sqrt(1 - zeta^2)).
    zeta, wn = 0.3, 60.0
    wd = wn * np.sqrt(1 - zeta**2)
    s = np.clip(t - 0.5, 0.0, None)
    resp = 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * s))
    m2 = step_metrics(t, 2.0 + 3.0 * resp, 0.5, 2.0, 5.0)
    assert m2.overshoot_pct == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), abs=0.1)
    # A response that stays off the target has a steady-state error and never settles.
    m3 = step_metrics(t, 0.9 * y, 0.5, 0.9, 5.0)
    assert m3.steady_state_error_n == pytest.approx(0.5, abs=1e-6)
    assert np.isnan(m3.settling_time_s)


def test_step_metrics_bad_input():
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ValueError, match="one length"):
        step_metrics(t, t[:-1], 0.5, 0.0, 1.0)
    with pytest.raises(ValueError, match="zero"):
        step_metrics(t, t, 0.5, 1.0, 1.0)
    with pytest.raises(ValueError, match="fewer than 2"):
        step_metrics(t, t, 5.0, 0.0, 1.0)


@pytest.mark.parametrize("bad", [[float("nan")] * N_TENDONS, [float("inf")] * N_TENDONS, [0.3] * 5])
def test_a_stream_of_refused_activations_is_no_sign_of_life(bad):
    c = make_controller()
    c.set_tension(np.zeros(N_TENDONS))
    t = 0.0
    for _ in range(10):
        assert c.set_activation(np.full(N_TENDONS, 0.3), t)
        c.command(t)
        t += DT
    zero_at = None
    for _ in range(30):  # 0.3 s of refused messages at the control rate
        assert not c.set_activation(bad, t)
        u = c.command(t)
        if zero_at is None and not u.any():
            zero_at = t
        t += DT
    # The last good activation came at 0.09 s: zero volts once 0.1 s passed without another.
    assert zero_at is not None and zero_at - 0.09 <= 0.1 + DT + 1e-9
    assert c.counters.watchdog_trips == 1
    assert c.counters.refused_since_good == 30 and c.counters.activations_rejected == 30
    assert c.set_activation(np.full(N_TENDONS, 0.3), t)
    assert c.counters.refused_since_good == 0


def test_stale_stamps_are_refused_and_no_sign_of_life():
    c = make_controller()
    c.set_tension(np.zeros(N_TENDONS))
    assert c.set_activation(np.full(N_TENDONS, 0.3), 5.0, stamp_s=5.0)
    assert np.all(c.command(5.0, 5.0) > 0)
    # Stamped 0.15 s before the clock: older than the 0.1 s watchdog timeout.
    for k in range(1, 30):
        t = 5.0 + k * DT
        assert not c.set_activation(np.full(N_TENDONS, 0.3), t, stamp_s=t - 0.15)
    assert c.counters.activations_stale == 29
    assert "old" in c.counters.last_error
    np.testing.assert_array_equal(c.command(5.29), np.zeros(N_TENDONS))
    # A zero stamp is unstamped, not stale.
    assert c.set_activation(np.full(N_TENDONS, 0.3), 5.3, stamp_s=0.0)
    # Sim-time stamps read on wall time: refused, with a hint.
    assert not c.set_activation(np.full(N_TENDONS, 0.3), 1.8e9, stamp_s=12.0)
    assert "use_sim_time" in c.counters.last_error


def _integral_after(stamps: list[float], times: list[float]) -> tuple[np.ndarray, int]:
    c = make_controller()
    c.set_tension(np.zeros(N_TENDONS))  # a constant error: the integral grows by ki * e * dt
    for stamp, t in zip(stamps, times, strict=True):
        assert c.set_activation(np.full(N_TENDONS, 0.2), t, stamp_s=stamp)
        c.command(t, stamp)
    return c.pi.integral_v.copy(), c.counters.stamps_unusable


@pytest.mark.parametrize("kind", ["zero", "repeated", "backwards"])
def test_unusable_stamps_take_the_step_from_the_clock_and_are_counted(kind):
    times = [1.0 + k * DT for k in range(20)]
    stamped, n_stamped = _integral_after(times, times)
    assert n_stamped == 0
    # Every other message repeats the stamp before it, or goes back two ticks from its own time.
    stamps = {"zero": [0.0] * 20, "repeated": [times[k - k % 2] for k in range(20)],
              "backwards": [t - 2 * DT * (k % 2) for k, t in enumerate(times)]}[kind]
    unstamped, n_unusable = _integral_after(stamps, times)
    np.testing.assert_allclose(unstamped, stamped)  # the integral still integrates
    assert n_unusable == (19 if kind == "zero" else 10)  # a first zero stamp is a simulation's first tick


def test_a_stamp_stream_from_zero_steps_on_the_stamps_whatever_the_clock_says():
    """A simulation's ticks are stamped 0, 0.01, ...; the node's /clock may lag behind them."""
    stamps = [k * DT for k in range(20)]
    reference, _ = _integral_after(stamps, stamps)
    lagging, n_unusable = _integral_after(stamps, [0.0] * 5 + stamps[5:])  # no /clock yet for 5 ticks
    np.testing.assert_allclose(lagging, reference)
    assert n_unusable == 0
