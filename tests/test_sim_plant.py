"""Pure tests of the simulated plant (no ROS): model, actuation, sensing, plant changes."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from g2p_common.names import JOINT_NAMES, TENDON_NAMES, leg_joint_indices, leg_tendon_indices
from g2p_common.validate import BadArrayError
from quad_sim_driver.model import MODEL_PATH, build_mjcf
from quad_sim_driver.plant import NEWTON_PER_VOLT, PhysicsError, PlantConfig, QuadPlant, replace

# docs/interfaces.md: m0 extends the hip and flexes the knee; m1 flexes the hip only; m2 extends both.
DIRECTIONS = {"m0": (-1, +1), "m1": (+1, 0), "m2": (-1, -1)}
MID_POSE = np.tile([0.0, 0.8], 4)


def _run(plant: QuadPlant, voltage: np.ndarray, duration_s: float, period_s: float = 0.01) -> None:
    for _ in range(round(duration_s / period_s)):
        plant.write(voltage)
        plant.step(period_s)


def test_model_loads_with_the_documented_names():
    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    for name in JOINT_NAMES:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0, name
    for name in TENDON_NAMES:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, name) >= 0, name
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) >= 0, name
    assert model.opt.timestep == pytest.approx(0.002)


def test_committed_model_matches_generator():
    assert MODEL_PATH.read_text() == build_mjcf(), (
        "assets/quad.xml is out of date: run  python -m quad_sim_driver.model --write"
    )


def test_hard_stops_as_documented():
    plant = QuadPlant()
    for leg in ("fl", "fr", "hl", "hr"):
        hip, knee = leg_joint_indices(leg)
        assert plant.joint_range[hip] == pytest.approx([-0.9, 0.9])
        assert plant.joint_range[knee] == pytest.approx([-0.05, 1.8])


@pytest.mark.parametrize("pose", [(0.0, 0.0), (0.0, 0.8), (0.5, 1.3), (-0.5, 0.3), (0.9, 1.8), (-0.9, -0.05)])
def test_moment_arm_signs_follow_the_documented_directions(pose):
    plant = QuadPlant()
    arms = plant.moment_arms(np.tile(pose, 4))
    for leg in ("fl", "fr", "hl", "hr"):
        hip, knee = leg_joint_indices(leg)
        for m, t in zip(("m0", "m1", "m2"), leg_tendon_indices(leg), strict=True):
            sign_hip, sign_knee = DIRECTIONS[m]
            assert np.sign(arms[t, hip]) == sign_hip, (leg, m, arms[t])
            assert abs(arms[t, hip]) >= 0.009  # at least about the wrap radius
            if sign_knee == 0:
                assert abs(arms[t, knee]) < 1e-9
            else:
                assert np.sign(arms[t, knee]) == sign_knee, (leg, m, arms[t])


def test_moment_arms_change_with_angle():
    plant = QuadPlant()
    a0 = plant.moment_arms(np.tile([0.0, 0.0], 4))
    a1 = plant.moment_arms(np.tile([0.0, 1.3], 4))
    m0, knee = leg_tendon_indices("fl")[0], leg_joint_indices("fl")[1]
    assert a1[m0, knee] > 1.5 * a0[m0, knee]  # the flexor leaves its wrap as the knee folds


@pytest.mark.parametrize("tendon", ["m0", "m1", "m2"])
def test_each_tendon_alone_moves_its_joints_the_documented_way(tendon):
    """Half a second of one tendon pulling, against the same half second with none pulling."""
    plant = QuadPlant(PlantConfig(seed=3, initial_jitter_rad=0.0))
    plant.reset(MID_POSE)
    _run(plant, np.zeros(12), 0.5)
    baseline = plant.true_state()[0]
    for leg in ("fl", "fr", "hl", "hr"):
        plant.reset(MID_POSE)
        t = leg_tendon_indices(leg)[("m0", "m1", "m2").index(tendon)]
        hip, knee = leg_joint_indices(leg)
        v = np.zeros(12)
        v[t] = 4.0
        _run(plant, v, 0.5)
        dq = plant.true_state()[0] - baseline
        sign_hip, sign_knee = DIRECTIONS[tendon]
        assert np.sign(dq[hip]) == sign_hip and abs(dq[hip]) > 0.1, (leg, tendon, dq)
        if sign_knee:
            assert np.sign(dq[knee]) == sign_knee and abs(dq[knee]) > 0.1, (leg, tendon, dq)
        others = [j for j in range(8) if j not in (hip, knee)]
        assert np.abs(dq[others]).max() < 1e-9, "a tendon moved another leg"


def test_hard_stops_hold_under_full_tension():
    plant = QuadPlant()
    for tendon, check in (("m0", lambda q: (q[0] > -0.93, q[1] < 1.83)), ("m1", lambda q: (q[0] < 0.93,)),
                          ("m2", lambda q: (q[0] > -0.93, q[1] > -0.08))):
        plant.reset()
        v = np.zeros(12)
        v[leg_tendon_indices("fl")[("m0", "m1", "m2").index(tendon)]] = 10.0
        worst = None
        for _ in range(100):
            plant.write(v)
            plant.step(0.01)
            q = plant.true_state()[0][:2]
            assert all(check(q)), f"{tendon} pushed fl past a stop: {q}"
            worst = q
        assert worst is not None


def test_tendons_only_pull():
    plant = QuadPlant(PlantConfig(tension_noise_n=0.0))
    plant.reset(MID_POSE)
    _run(plant, np.full(12, -10.0), 0.3)
    state = plant.read()
    assert np.all(state.tension < 1e-6)
    assert np.allclose(state.command, -10.0)


def test_tension_follows_voltage_after_delay_and_lag():
    cfg = PlantConfig(seed=0, command_delay_s=0.005)
    plant = QuadPlant(cfg)
    plant.reset(MID_POSE)
    v = np.zeros(12)
    v[leg_tendon_indices("fl")[1]] = 4.0  # fl_m1 into its hip flexion stop region
    plant.write(v)
    plant.step(0.004)
    assert plant.read().command[1] == 0.0, "the command reached the motor before the delay"
    plant.step(0.002)
    assert plant.read().command[1] == 4.0
    _run(plant, v, 1.0)
    tension = plant.read().tension[1]
    assert tension == pytest.approx(4.0 * NEWTON_PER_VOLT, abs=0.5)


@pytest.mark.parametrize("physics_dt_s", [0.001, 0.002])
@pytest.mark.parametrize("delay_s", [0.0, 0.003, 0.0045])
def test_motor_lag_exact_when_a_command_arrives_inside_a_step(physics_dt_s, delay_s):
    """The motors' first-order lag ends each tick where a switch at the exact arrival leaves it."""
    plant = QuadPlant(PlantConfig(seed=0, physics_dt_s=physics_dt_s, command_delay_s=delay_s))
    plant.reset(MID_POSE)
    m = plant.model
    lag_s = m.actuator_dynprm[0, 0]
    first, second = np.full(12, 3.0), np.linspace(0.0, 6.0, 12)
    plant.write(first)
    plant.step(0.01)
    expected = first * (1.0 - math.exp(-(0.01 - delay_s) / lag_s))
    assert np.allclose(plant.data.act[m.actuator_actadr[plant._actuator_id]], expected, rtol=1e-9, atol=1e-12)
    plant.write(second)
    plant.step(0.01)
    decay = math.exp(-(0.01 - delay_s) / lag_s)
    at_switch = first + (expected - first) * math.exp(-delay_s / lag_s)
    expected = second + (at_switch - second) * decay
    assert np.allclose(plant.data.act[m.actuator_actadr[plant._actuator_id]], expected, rtol=1e-9, atol=1e-12)
    assert np.array_equal(plant.read().command, second)


def test_voltage_clamped_and_bad_commands_refused():
    plant = QuadPlant()
    plant.write(np.full(12, 50.0))
    plant.step(0.01)
    assert np.allclose(plant.read().command, 10.0)
    with pytest.raises(BadArrayError):
        plant.write(np.full(11, 1.0))
    bad = np.ones(12)
    bad[3] = math.nan
    with pytest.raises(BadArrayError):
        plant.write(bad)
    plant.step(0.01)
    assert np.allclose(plant.read().command, 10.0), "a refused command changed the motors"


def test_encoder_quantisation_and_velocity_estimate():
    plant = QuadPlant(PlantConfig(seed=1))
    plant.reset(MID_POSE)
    res = 2 * math.pi / 8192
    v = np.zeros(12)
    v[leg_tendon_indices("fl")[0]] = 3.0
    for _ in range(20):
        plant.write(v)
        plant.step(0.01)
        state = plant.read()
        q_true, qd_true = plant.true_state()
        counts = state.position / res
        assert np.allclose(counts, np.round(counts), atol=1e-6), "angles are not whole encoder counts"
        assert np.all(np.abs(state.position - q_true) <= res + 1e-12)
    assert not np.allclose(state.velocity, qd_true), "the velocity should be an estimate, not the truth"
    plant.set_config(replace(plant.config, true_velocity=True))
    plant.step(0.01)
    assert np.allclose(plant.read().velocity, plant.true_state()[1])


def test_same_seed_same_trajectory_different_seed_differs():
    def trajectory(seed: int) -> np.ndarray:
        plant = QuadPlant(PlantConfig(seed=seed, angle_noise_rad=0.002, tension_noise_n=0.05))
        rng = np.random.default_rng(123)
        out = []
        for _ in range(100):
            plant.write(rng.uniform(-2, 8, 12))
            plant.step(0.01)
            s = plant.read()
            out.append(np.concatenate([s.position, s.velocity, s.tension]))
        return np.array(out)

    a, b, c = trajectory(7), trajectory(7), trajectory(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_reseed_noise_changes_only_the_noise_stream():
    """A deep copy runs the same to the bit; reseeding one copy changes its readings, not its physics."""
    import copy

    plant = QuadPlant(PlantConfig(seed=3, tension_noise_n=0.05))
    _run(plant, np.full(12, 3.0), 0.2)

    def readings(p: QuadPlant) -> tuple[np.ndarray, np.ndarray]:
        tensions = []
        for _ in range(20):
            p.write(np.full(12, 3.0))  # the same voltages: the physics cannot see the noise
            p.step(0.01)
            tensions.append(p.read().tension)
        return np.array(tensions), p.true_state()[0]

    a, b, c = plant, copy.deepcopy(plant), copy.deepcopy(plant)
    c.reseed_noise(99)
    (ta, qa), (tb, qb), (tc, qc) = readings(a), readings(b), readings(c)
    assert np.array_equal(ta, tb) and np.array_equal(qa, qb)
    assert not np.array_equal(ta, tc)
    assert np.array_equal(qa, qc)
    d = copy.deepcopy(c)
    d.reseed_noise(99)
    c.reseed_noise(99)
    assert np.array_equal(readings(c)[0], readings(d)[0])


def test_run_time_change_keeps_the_state():
    plant = QuadPlant(PlantConfig(seed=4))
    _run(plant, np.full(12, 3.0), 0.3)
    q, qd = plant.true_state()
    t = plant.time_s
    plant.set_config(replace(plant.config, mass_scale=1.7, friction_scale=0.5))
    q2, qd2 = plant.true_state()
    assert np.array_equal(q, q2) and np.array_equal(qd, qd2) and plant.time_s == t
    assert np.allclose(plant.moment_arms_now(), plant.moment_arms(q)), "derived quantities must follow the state"


def test_plant_changes_at_run_time():
    plant = QuadPlant()
    pose = np.tile([0.5, 0.8], 4)
    tau = plant.inverse_dynamics(pose, np.zeros(8), np.zeros(8))
    assert np.all(tau[0::2] > 0), "holding a flexed hip against gravity needs flexion torque"
    plant.set_config(replace(plant.config, mass_scale=2.0))
    assert plant.inverse_dynamics(pose, np.zeros(8), np.zeros(8)) == pytest.approx(2 * tau)
    qd = np.full(8, 1.0)
    plant.set_config(replace(plant.config, mass_scale=1.0))
    tau_moving = plant.inverse_dynamics(pose, qd, np.zeros(8))
    plant.set_config(replace(plant.config, damping_scale=3.0))
    extra = plant.inverse_dynamics(pose, qd, np.zeros(8)) - tau_moving
    assert extra == pytest.approx(np.full(8, 2 * 0.002), rel=1e-6)  # two more joint dampings

    # Weaker motors give proportionally less tension.
    tensions = []
    for strength in (1.0, 0.5):
        plant.set_config(replace(plant.config, motor_strength=[strength] * 12))
        plant.reset(MID_POSE)
        _run(plant, np.full(12, 5.0), 1.0)
        tensions.append(plant.read().tension)
    assert np.median(tensions[1] / tensions[0]) == pytest.approx(0.5, abs=0.06)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"mass_scale": -1.0}, "mass_scale"),
        ({"friction_scale": math.nan}, "friction_scale"),
        ({"command_delay_s": 5.0}, "command_delay_s"),
        ({"motor_strength": [1.0] * 11}, "12 values"),
        ({"motor_strength": [1.0] * 11 + [3.0]}, "hr_m2"),
    ],
)
def test_bad_plant_changes_refused_with_reason(change, words):
    plant = QuadPlant()
    with pytest.raises(ValueError, match=words):
        plant.set_config(replace(plant.config, **change))
    with pytest.raises(ValueError, match="cannot change at run time"):
        plant.set_config(replace(plant.config, seed=5))


def test_divergence_raises_physics_error_and_reset_recovers():
    plant = QuadPlant()
    plant.data.qvel[:] = 1e12  # blows up the integration
    with pytest.raises(PhysicsError):
        plant.step(0.01)
    t = plant.time_s
    plant.reset()
    plant.step(0.01)
    state = plant.read()
    assert np.all(np.isfinite(state.position)) and plant.time_s > t


def test_missing_model_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"scripts/setup\.sh"):
        QuadPlant(model_path=tmp_path / "nope.xml")
