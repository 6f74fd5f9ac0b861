"""The simulated quadruped as a robot backend: MuJoCo physics behind write / step / read.

:class:`QuadPlant` is the pure core of the sim driver (no rclpy): the ROS node, the DAQ
stand-in of the hardware bridge and in-process experiments all drive the same object::

    plant = QuadPlant(PlantConfig(seed=1))
    plant.write(np.full(12, 2.0))      # amplifier input volts, tendon order of docs/interfaces.md
    plant.step(0.01)                   # advance sim time by one control period
    state = plant.read()               # RobotState: encoder angles, velocity, tensions

What the plant adds to the rigid-body model (see model.py and the package README):

- Commands: voltages are clamped to the amplifier's range and reach the motors
  ``command_delay_s`` after ``write`` (to the nanosecond: when a command arrives inside a
  physics step, that step runs the one constant input after which the motors' first-order
  lag is where the two commands, switched at that instant, would leave it). The amplifier
  turns volts into current, the motor current into spool force with a first-order lag; the
  spool has the rotor's inertia and friction; the cable only pulls and stretches a little.
- Sensing: joint angles are quantised like an incremental encoder (``encoder_ppr`` pulses
  per revolution, x4 decoding) with optional noise; the velocity is the causal estimate a
  hardware bridge computes from those angles (``CausalDifferentiator`` sampled once per
  ``sample_period_s``), or the true velocity if ``true_velocity``. Tension is the cable's
  constraint force, as a load cell in the cable would measure it.
- Plant changes (mass, damping, friction, motor strength, command delay) apply at run time
  through :meth:`QuadPlant.set_config`.
- A diverging step (NaN state, MuJoCo warnings) raises :class:`PhysicsError`; the caller
  resets the plant.

For model-based baselines the plant also gives the legs' inverse dynamics and the tendon
moment-arm matrix at a pose (:meth:`QuadPlant.inverse_dynamics`, :meth:`QuadPlant.moment_arms`).
"""
from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from g2p_common.kinematics import CausalDifferentiator
from g2p_common.names import JOINT_NAMES, N_JOINTS, N_TENDONS, TENDON_NAMES
from g2p_common.robot import RobotBackend, RobotState
from g2p_common.validate import finite_array
from quad_sim_driver.model import MODEL_PATH, QuadDimensions

DIMENSIONS = QuadDimensions()
VOLTAGE_RANGE_V: tuple[float, float] = DIMENSIONS.voltage_range_v
NEWTON_PER_VOLT = DIMENSIONS.newton_per_volt
"""Cable force per amplifier volt of a motor at strength 1 (N/V): 0.2 A/V * 0.026 N m/A / 5 mm."""
MAX_TENSION_N = 10.0
"""Maximal tendon tension (N), reached at activation 1.0 on ``/quad/activation``."""


class PhysicsError(RuntimeError):
    """The simulation diverged (non-finite state or MuJoCo warnings); reset the plant."""


def _dyn(doc: str, **extra) -> dict:
    return {"doc": doc, "dynamic": True, **extra}


@dataclass(frozen=True)
class PlantConfig:
    """Settings of the simulated plant. Fields marked dynamic may change at run time."""

    seed: int = field(default=0, metadata={"doc": "seed of every random choice (noise, initial jitter)"})
    physics_dt_s: float = field(default=DIMENSIONS.physics_dt_s, metadata={"doc": "physics time step (s)"})
    sample_period_s: float = field(
        default=0.01, metadata={"doc": "period at which read() is called, for the velocity estimate (s)"}
    )
    mass_scale: float = field(default=1.0, metadata=_dyn("factor on the leg segments' masses and inertias"))
    damping_scale: float = field(default=1.0, metadata=_dyn("factor on the joints' viscous damping"))
    friction_scale: float = field(default=1.0, metadata=_dyn("factor on joint and cable Coulomb friction"))
    motor_strength: tuple[float, ...] = field(
        default=(1.0,) * N_TENDONS, metadata=_dyn("per motor factor on its tension (12, fl_m0 to hr_m2)")
    )
    command_delay_s: float = field(default=0.003, metadata=_dyn("delay from a motor command to the motors (s)"))
    encoder_ppr: int = field(default=2048, metadata={"doc": "encoder pulses per revolution (x4 decoding)"})
    angle_noise_rad: float = field(default=0.0, metadata=_dyn("std of noise added to the angle before quantising"))
    tension_noise_n: float = field(default=0.02, metadata=_dyn("std of noise on the measured tensions (N)"))
    true_velocity: bool = field(default=False, metadata=_dyn("publish the true joint velocity, not the estimate"))
    velocity_cutoff_hz: float = field(default=20.0, metadata={"doc": "low-pass corner of the velocity estimate"})
    initial_jitter_rad: float = field(default=0.01, metadata={"doc": "std of the random initial joint angles"})


# Ranges checked by validate_config: field -> (low, high), inclusive.
_LIMITS: dict[str, tuple[float, float]] = {
    "physics_dt_s": (1e-4, 0.005),
    "sample_period_s": (1e-4, 1.0),
    "mass_scale": (0.1, 10.0),
    "damping_scale": (0.0, 50.0),
    "friction_scale": (0.0, 50.0),
    "command_delay_s": (0.0, 0.2),
    "encoder_ppr": (1, 1_000_000),
    "angle_noise_rad": (0.0, 0.1),
    "tension_noise_n": (0.0, 5.0),
    "initial_jitter_rad": (0.0, 0.2),
}
_MOTOR_STRENGTH_RANGE = (0.0, 2.0)


def validate_config(cfg: PlantConfig) -> None:
    """Check a configuration.

    Raises:
        ValueError: naming the first field out of range and its allowed range.
    """
    for name, (lo, hi) in _LIMITS.items():
        value = getattr(cfg, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
            raise ValueError(f"{name}={value!r} is out of range: it must be in [{lo:g}, {hi:g}]")
    if len(cfg.motor_strength) != N_TENDONS:
        raise ValueError(f"motor_strength needs {N_TENDONS} values (one per motor), got {len(cfg.motor_strength)}")
    lo, hi = _MOTOR_STRENGTH_RANGE
    for name, s in zip(TENDON_NAMES, cfg.motor_strength, strict=True):
        if not (math.isfinite(s) and lo <= s <= hi):
            raise ValueError(f"motor_strength of {name} is {s!r}: it must be in [{lo:g}, {hi:g}]")
    nyquist = 0.5 / cfg.sample_period_s
    if not 0 < cfg.velocity_cutoff_hz < nyquist:
        raise ValueError(
            f"velocity_cutoff_hz={cfg.velocity_cutoff_hz} must be in (0, {nyquist:g}) "
            f"for sample_period_s={cfg.sample_period_s}"
        )
    ratio = cfg.sample_period_s / cfg.physics_dt_s
    if abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(
            f"sample_period_s={cfg.sample_period_s} must be a whole number of physics steps of {cfg.physics_dt_s} s"
        )


_RESTART_FIELDS = ("physics_dt_s", "sample_period_s", "encoder_ppr", "velocity_cutoff_hz", "seed",
                   "initial_jitter_rad")


class QuadPlant(RobotBackend):
    """MuJoCo model of the quadruped with the actuation and sensing of the hardware.

    Args:
        config: plant settings (validated).
        model_path: the MJCF file; the packaged model by default.

    Raises:
        ValueError: on a bad configuration.
        FileNotFoundError: if the model file is missing.
    """

    def __init__(self, config: PlantConfig | None = None, model_path: Path | str | None = None) -> None:
        cfg = config or PlantConfig()
        validate_config(cfg)
        path = Path(model_path) if model_path is not None else MODEL_PATH
        if not path.is_file():
            raise FileNotFoundError(f"MuJoCo model {path} not found; reinstall quad_sim_driver (scripts/setup.sh)")
        self.model = mujoco.MjModel.from_xml_path(str(path))
        self.model.opt.timestep = cfg.physics_dt_s
        self.data = mujoco.MjData(self.model)
        self._warnings = self.data.warning.number  # a view into self.data, read every step
        m = self.model
        self._joint_qadr = np.array([m.joint(n).qposadr[0] for n in JOINT_NAMES])
        self._joint_dof = np.array([m.joint(n).dofadr[0] for n in JOINT_NAMES])
        self._spool_qadr = np.array([m.joint(f"{n}_spool").qposadr[0] for n in TENDON_NAMES])
        self._spool_dof = np.array([m.joint(f"{n}_spool").dofadr[0] for n in TENDON_NAMES])
        self._tendon_id = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, n) for n in TENDON_NAMES])
        self._actuator_id = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in TENDON_NAMES])
        self._sensor_adr = np.array(
            [m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_tension")] for n in TENDON_NAMES]
        )
        if np.any(self._tendon_id < 0) or np.any(self._actuator_id < 0):
            raise ValueError(f"model {path} lacks tendons/actuators named as in g2p_common.names")
        leg_bodies = [m.body(f"{leg}_{seg}").id for leg in ("fl", "fr", "hl", "hr") for seg in ("thigh", "shank")]
        self._leg_bodies = np.array(leg_bodies)
        # Nominal values that the plant-change factors scale.
        self._mass0 = m.body_mass[self._leg_bodies].copy()
        self._inertia0 = m.body_inertia[self._leg_bodies].copy()
        self._damping0 = m.dof_damping[self._joint_dof].copy()
        self._jfriction0 = m.dof_frictionloss[self._joint_dof].copy()
        self._tfriction0 = m.tendon_frictionloss[self._tendon_id].copy()
        self._gain0 = m.actuator_gainprm[self._actuator_id, 0].copy()
        self.joint_range = m.jnt_range[[m.joint(n).id for n in JOINT_NAMES]].copy()
        """Hard stops (8 x 2, rad), joint order of docs/interfaces.md."""
        self.cable_length_m = m.tendon_range[self._tendon_id, 1].copy()
        # A second model without constraints for inverse dynamics (torques the tendons must give).
        self._oracle_model = mujoco.MjModel.from_xml_path(str(path))
        self._oracle_model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self._oracle_data = mujoco.MjData(self._oracle_model)
        self._jac = np.zeros((m.ntendon, m.nv))
        self._arm_index = np.ix_(self._tendon_id, self._joint_dof)

        self._cfg = cfg
        self._rng = np.random.default_rng(cfg.seed)
        self._dt = cfg.physics_dt_s
        self._dt_ns = round(cfg.physics_dt_s * 1e9)
        self._steps = 0  # physics steps since construction; sim time = steps * dt, never reset
        # Commands on their way to the motors: (sim time due in ns, volts), in order.
        self._pending: collections.deque[tuple[int, np.ndarray]] = collections.deque()
        self._applied = np.zeros(N_TENDONS)
        self._lag_s = self._motor_lags(m)
        # Per pattern of arrival instants in a step: each piece's weight, then their sum.
        self._arrival_weights: dict[tuple[int, ...], list[np.ndarray]] = {}
        self._q_buf = np.empty(N_JOINTS)
        self._effort_buf = np.empty(m.nv)
        self._tension_scratch = np.empty(N_TENDONS)
        self._diff = CausalDifferentiator(N_JOINTS, cfg.sample_period_s, cfg.velocity_cutoff_hz)
        self._encoder_res = 2.0 * math.pi / (4 * cfg.encoder_ppr)
        self._last_read: RobotState | None = None
        self._apply_dynamic(cfg)
        self.reset()

    # --- configuration -------------------------------------------------------------------
    @property
    def config(self) -> PlantConfig:
        return self._cfg

    def set_config(self, cfg: PlantConfig) -> None:
        """Apply a new configuration at run time (plant changes take effect at the next step).

        Raises:
            ValueError: if the configuration is out of range, or changes a field that only
                applies at construction (physics_dt_s, sample_period_s, encoder_ppr,
                velocity_cutoff_hz, seed, initial_jitter_rad): build a new plant for those.
        """
        validate_config(cfg)
        for name in _RESTART_FIELDS:
            if getattr(cfg, name) != getattr(self._cfg, name):
                raise ValueError(f"{name} cannot change at run time; create a new QuadPlant for it")
        self._apply_dynamic(cfg)
        self._cfg = cfg

    def _apply_dynamic(self, cfg: PlantConfig) -> None:
        for model in (self.model, self._oracle_model):
            model.body_mass[self._leg_bodies] = self._mass0 * cfg.mass_scale
            model.body_inertia[self._leg_bodies] = self._inertia0 * cfg.mass_scale
            model.dof_damping[self._joint_dof] = self._damping0 * cfg.damping_scale
            model.dof_frictionloss[self._joint_dof] = self._jfriction0 * cfg.friction_scale
            model.tendon_frictionloss[self._tendon_id] = self._tfriction0 * cfg.friction_scale
            model.actuator_gainprm[self._actuator_id, 0] = self._gain0 * np.asarray(cfg.motor_strength)
        # Derived constants (subtree masses, constraint weights) follow the new masses.
        # mj_setConst works in the data it is given: keep the state, then recompute from it.
        d = self.data
        kept = [(name, getattr(d, name).copy()) for name in ("qpos", "qvel", "act", "ctrl", "qacc_warmstart")]
        time_s = d.time
        mujoco.mj_setConst(self.model, d)
        for name, value in kept:
            getattr(d, name)[:] = value
        d.time = time_s
        mujoco.mj_forward(self.model, d)
        mujoco.mj_setConst(self._oracle_model, self._oracle_data)

    # --- RobotBackend ----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Sim time (s); monotonic, also across reset()."""
        return self._steps * self._dt_ns / 1e9

    @property
    def time_ns(self) -> int:
        """Sim time in whole nanoseconds (exact, for message stamps)."""
        return self._steps * self._dt_ns

    def write(self, voltage: np.ndarray) -> None:
        """Command 12 amplifier voltages (V, tendon order of docs/interfaces.md); clamped to the amplifier's range.

        The command reaches the motors ``command_delay_s`` later (to the nanosecond, also
        inside a physics step).

        Raises:
            BadArrayError: on a wrong length or a NaN/inf value (nothing is applied).
        """
        v = np.array(voltage, dtype=np.float64)
        if v.shape != (N_TENDONS,) or not np.isfinite(v).all():
            v = finite_array(voltage, N_TENDONS, "motor command voltage")  # raises with the reason
        v.clip(*VOLTAGE_RANGE_V, out=v)
        delay_ns = round(self._cfg.command_delay_s * 1e9)
        due_ns = self.time_ns + delay_ns
        # A later write never overtakes an earlier one (the link keeps order).
        if self._pending and self._pending[-1][0] > due_ns:
            due_ns = self._pending[-1][0]
        if delay_ns == 0 and not self._pending:
            self._set_ctrl(v)
        else:
            self._pending.append((due_ns, v))

    def step(self, duration_s: float) -> None:
        """Advance the physics by ``duration_s`` (rounded to whole steps).

        Raises:
            ValueError: for a negative duration.
            PhysicsError: if the state diverged; the plant must be reset before going on.
        """
        if not duration_s >= 0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        n = round(duration_s / self._dt)
        end = self._steps + n
        m, d, dt_ns, pending = self.model, self.data, self._dt_ns, self._pending
        warnings_before = self._warning_count()
        while self._steps < end:
            now_ns = self._steps * dt_ns
            while pending and pending[0][0] <= now_ns:
                self._set_ctrl(pending.popleft()[1])
            if pending and pending[0][0] < now_ns + dt_ns:
                self._step_with_arrivals(now_ns)
                continue
            chunk = end - self._steps
            if pending:
                chunk = min(chunk, (pending[0][0] - now_ns) // dt_ns)
            mujoco.mj_step(m, d, chunk)
            self._steps += chunk
        now_ns = self._steps * dt_ns
        while pending and pending[0][0] <= now_ns:
            self._set_ctrl(pending.popleft()[1])
        # One sum is non-finite if any entry is (cheaper than three isfinite passes).
        add = np.add.reduce
        if self._warning_count() != warnings_before or not math.isfinite(
            float(add(d.qpos)) + float(add(d.qvel)) + float(add(d.act))
        ):
            raise PhysicsError(
                f"simulation diverged at t={self.time_s:.3f} s ({self._warning_text()}); call reset()"
            )

    def read(self) -> RobotState:
        """The state as the hardware would report it (call once per ``sample_period_s``).

        A second call at the same sim time returns the same sample.
        """
        if self._last_read is not None and self._last_read.time_s == self.time_s:
            return self._last_read
        d, cfg = self.data, self._cfg
        q = self._q_buf
        np.take(d.qpos, self._joint_qadr, out=q)
        if cfg.angle_noise_rad > 0:
            q += self._rng.normal(0.0, cfg.angle_noise_rad, N_JOINTS)
        q /= self._encoder_res
        np.floor(q, out=q)
        q *= self._encoder_res
        q_est, v_est, _ = self._diff.update(q)
        velocity = d.qvel[self._joint_dof] if cfg.true_velocity else v_est
        tension = d.sensordata[self._sensor_adr]
        np.abs(tension, out=tension)  # the limit force is reported with the constraint's sign
        if cfg.tension_noise_n > 0:
            tension += self._rng.normal(0.0, cfg.tension_noise_n, N_TENDONS)
        # Joint torques from the tensions: minus the tendon Jacobian's transpose, on the leg dofs.
        m = self.model
        mujoco.mju_sparse2dense(self._jac, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        self._tension_scratch[self._tendon_id] = tension  # model tendon order, the Jacobian's rows
        np.dot(self._tension_scratch, self._jac, out=self._effort_buf)
        effort = np.take(self._effort_buf, self._joint_dof)
        np.negative(effort, out=effort)
        self._last_read = RobotState(
            time_s=self.time_s, position=q_est, velocity=velocity, effort=effort,
            tension=tension, command=self._applied.copy(),
        )
        return self._last_read

    def reset(self, q0: np.ndarray | None = None) -> None:
        """Legs back to their initial pose, motors off, cables just taut (1 mm slack).

        Args:
            q0: joint angles to start from (8, rad, within the hard stops); by default the
                legs hang straight down, each angle jittered by ``initial_jitter_rad``.

        Sim time keeps running (a ROS clock never goes back); pending commands are dropped.

        Raises:
            BadArrayError: if ``q0`` is not 8 finite angles.
        """
        m, d = self.model, self.data
        if q0 is None:
            jitter = self._cfg.initial_jitter_rad
            q0 = self._rng.normal(0.0, jitter, N_JOINTS) if jitter > 0 else np.zeros(N_JOINTS)
        else:
            q0 = finite_array(q0, N_JOINTS, "initial joint angles")
        q0 = np.clip(q0, self.joint_range[:, 0], self.joint_range[:, 1])
        mujoco.mj_resetData(m, d)
        d.time = self.time_s
        d.qpos[self._joint_qadr] = q0
        # Spools where each cable is 1 mm short of taut (path length grows 1:1 with reel-in).
        d.qpos[self._spool_qadr] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        path = d.ten_length[self._tendon_id]
        d.qpos[self._spool_qadr] = self.cable_length_m - path - 0.001
        mujoco.mj_forward(m, d)
        self._pending.clear()
        self._set_ctrl(np.zeros(N_TENDONS))
        self._diff.reset()
        self._last_read = None
        d.warning.number[:] = 0

    def physics_state(self) -> np.ndarray:
        """The full integration state (MuJoCo's mjSTATE_INTEGRATION: qpos, qvel, act, ctrl, warm start...).

        Models with the same bodies, joints and actuators (quad.xml and quad_reference.xml)
        share its layout, so a state taken from one can start the other.
        """
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def set_physics_state(self, state: np.ndarray) -> None:
        """Continue from a state of :meth:`physics_state` (pending commands are dropped).

        The state's motor commands become the applied ones; sim time keeps running; the
        velocity estimate starts afresh.

        Raises:
            BadArrayError: if ``state`` has the wrong size or non-finite values.
        """
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = finite_array(state, mujoco.mj_stateSize(self.model, spec), "physics state")
        time_s = self.data.time
        mujoco.mj_setState(self.model, self.data, state, spec)
        self.data.time = time_s
        mujoco.mj_forward(self.model, self.data)
        self._pending.clear()
        self._applied = self.data.ctrl[self._actuator_id].copy()
        self._diff.reset()
        self._last_read = None

    def reseed_noise(self, seed: int) -> None:
        """Draw the sensor noise (and reset()'s jitter) from a new stream, seeded ``seed``, from now on.

        Two copies of a plant that differ only in this stream show how much a run depends on
        the noise alone (bench/bench_open_loop.py).
        """
        self._rng = np.random.default_rng(int(seed))

    def close(self) -> None:
        """Motors off."""
        self._pending.clear()
        self._set_ctrl(np.zeros(N_TENDONS))

    # --- model-based helpers (for baselines that know the model) ----------------------------
    def moment_arms_now(self) -> np.ndarray:
        """Tendon moment arms at the current simulated pose (12 x 8, m).

        Entry (i, j) is the torque on joint j per newton of tension in tendon i (positive:
        the tendon flexes the joint), i.e. minus d(length_i)/d(q_j).
        """
        m = self.model
        mujoco.mju_sparse2dense(self._jac, self.data.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        return -self._jac[self._arm_index]

    def moment_arms(self, q: np.ndarray) -> np.ndarray:
        """Tendon moment arms (12 x 8, m) at the joint angles ``q`` (8, rad).

        Raises:
            BadArrayError: on a wrong length or non-finite angles.
        """
        q = finite_array(q, N_JOINTS, "joint angles")
        m, d = self._oracle_model, self._oracle_data
        d.qpos[:] = self.data.qpos
        d.qpos[self._joint_qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        jac = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(jac, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        return -jac[self._arm_index]

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques (8, N m) the tendons must supply for angles, velocities, accelerations.

        Rigid-body dynamics with gravity and the joints' viscous damping at the current plant
        settings (mass_scale, damping_scale); Coulomb friction and the hard stops are left
        out (they are constraints, not functions of the state).

        Raises:
            BadArrayError: on a wrong length or non-finite values.
        """
        q = finite_array(q, N_JOINTS, "joint angles")
        qd = finite_array(qd, N_JOINTS, "joint velocities")
        qdd = finite_array(qdd, N_JOINTS, "joint accelerations")
        m, d = self._oracle_model, self._oracle_data
        d.qpos[:] = self.data.qpos
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        d.qpos[self._joint_qadr] = q
        d.qvel[self._joint_dof] = qd
        d.qacc[self._joint_dof] = qdd
        mujoco.mj_inverse(m, d)
        return d.qfrc_inverse[self._joint_dof].copy()

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth joint angles and velocities (8 each), for tests and diagnostics."""
        return self.data.qpos[self._joint_qadr].copy(), self.data.qvel[self._joint_dof].copy()

    # --- internals -----------------------------------------------------------------------
    def _set_ctrl(self, v: np.ndarray) -> None:
        self.data.ctrl[self._actuator_id] = v
        self._applied = v

    @staticmethod
    def _motor_lags(m: mujoco.MjModel) -> np.ndarray | None:
        """Each actuator's first-order lag (s), or None unless all are exact filters with a lag."""
        exact = int(mujoco.mjtDyn.mjDYN_FILTEREXACT)
        if m.nu == 0 or not np.all(m.actuator_dyntype == exact) or not np.all(m.actuator_dynprm[:, 0] > 0):
            return None
        return m.actuator_dynprm[:, 0].copy()

    def _step_with_arrivals(self, now_ns: int) -> None:
        """One physics step from ``now_ns`` during which pending commands reach the motors.

        The step runs the constant input that leaves each motor's lag state (an exact
        first-order filter) where the piecewise-constant commands would leave it:
        u = sum_i c_i (exp(-(T - e_i)/tau) - exp(-(T - s_i)/tau)) / (1 - exp(-h/tau)) over the
        pieces [s_i, e_i) of the step [T - h, T]. Without exact filters in the model, the
        command present for the larger part of the step runs it.
        """
        d, h_ns, pending = self.data, self._dt_ns, self._pending
        end_ns = now_ns + h_ns
        pieces = [(now_ns, self._applied)]
        while pending and pending[0][0] < end_ns:
            pieces.append(pending.popleft())
        bounds = [t for t, _ in pieces[1:]] + [end_ns]
        if self._lag_s is None:
            longest = max(range(len(pieces)), key=lambda i: bounds[i] - pieces[i][0])
            u = pieces[longest][1]
        else:
            # The weights depend only on where in the step the commands arrive: kept per pattern.
            key = tuple(t - now_ns for t in bounds[:-1])
            weights = self._arrival_weights.get(key)
            if weights is None:
                tau_ns = self._lag_s[self._actuator_id] * 1e9
                starts = [now_ns, *bounds[:-1]]
                weights = [np.exp(-(end_ns - stop) / tau_ns) - np.exp(-(end_ns - start) / tau_ns)
                           for start, stop in zip(starts, bounds, strict=True)]
                weights.append(1.0 - np.exp(-h_ns / tau_ns))  # the sum of the pieces' weights
                if len(self._arrival_weights) < 64:
                    self._arrival_weights[key] = weights
            u = pieces[0][1] * weights[0]
            for w, (_, c) in zip(weights[1:-1], pieces[1:], strict=True):
                u += c * w
            u /= weights[-1]
        d.ctrl[self._actuator_id] = u
        mujoco.mj_step(self.model, d)
        self._steps += 1
        self._set_ctrl(pieces[-1][1])

    def _warning_count(self) -> int:
        return int(np.add.reduce(self._warnings))

    def _warning_text(self) -> str:
        names = [mujoco.mjtWarning(i).name for i, n in enumerate(self._warnings) if n]
        return "MuJoCo warnings: " + ", ".join(names) if names else "non-finite state"


def replace(cfg: PlantConfig, **changes) -> PlantConfig:
    """``dataclasses.replace`` for PlantConfig (tuples for array fields)."""
    if "motor_strength" in changes:
        changes["motor_strength"] = tuple(float(s) for s in changes["motor_strength"])
    return dataclasses.replace(cfg, **changes)
