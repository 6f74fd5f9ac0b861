"""``sim_driver``: the simulated quadruped behind the robot's topics, services and /clock.

The node wraps a :class:`quad_sim_driver.plant.QuadPlant`. Per control tick it publishes
``/quad/tendon_state``, then ``/quad/joint_states`` (both stamped with the sim time of the
state), then ``/clock``; it applies the ``/quad/motor_command`` it receives.

Clock modes (parameter ``clock_mode``, fixed at start):

- ``lockstep`` (default): as fast as the graph answers. After publishing the state of tick
  k (time t_k) the driver waits for the MotorCommand stamped t_k, applies it (after
  ``command_delay``) for the physics steps from t_k to t_k+1, and publishes tick k+1. Older
  stamps are dropped and counted; when no matching command comes within
  ``lockstep_timeout`` (wall seconds) the last command is held, the tick advances and a
  warning is counted and logged. While no node publishes on /quad/motor_command the driver
  waits without advancing (a graph that is still starting stays deterministic).
- ``realtime``: paced by the wall clock like the hardware; commands are applied when they
  arrive.

Safety as on the hardware: malformed commands (wrong length, NaN, inf) are rejected and
counted, the last good one held; so are stale ones (lockstep: stamped before the awaited tick;
realtime: a non-zero stamp more than ``watchdog_timeout`` behind the sim time; a zero stamp is
an unstamped command and taken). Only good commands feed the watchdog: after
``watchdog_timeout`` of sim time without one the motors drop to zero, however many refused
commands came meanwhile (the warning says how many). A diverging simulation is reset, logged
as an error and never published. Services: ``/quad/reset`` (std_srvs/Trigger), ``/quad/pause``
(std_srvs/SetBool), ``/quad/step`` (std_srvs/Trigger, one tick while paused). Counters are
published on ``/diagnostics``. The topics, the command checks and the services are the shared
:class:`g2p_common.driver_front.DriverFront`; this node is its backend.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from g2p_common import qos
from g2p_common.driver_front import CommandWatchdog, DriverFront, is_stale
from g2p_common.executor import SlicedEventsExecutor
from g2p_common.names import N_TENDONS
from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_common.timeutil import NS_PER_S, stamp_to_ns
from g2p_common.validate import BadArrayError
from g2p_msgs.msg import MotorCommand
from quad_sim_driver.plant import PhysicsError, PlantConfig, QuadPlant, validate_config

CLOCK_MODES = ("lockstep", "realtime")


def _dyn(doc: str) -> dict:
    return {"doc": doc, "dynamic": True}


@dataclass(frozen=True)
class DriverConfig:
    """Parameters of sim_driver (names as in docs/interfaces.md where it names them)."""

    seed: int = field(default=0, metadata={"doc": "seed of noise and initial jitter"})
    clock_mode: str = field(default="lockstep", metadata={"doc": "lockstep | realtime"})
    control_rate: float = field(default=100.0, metadata={"doc": "control ticks per second of sim time (Hz)"})
    physics_rate: float = field(default=1000.0, metadata={"doc": "physics steps per second of sim time (Hz)"})
    lockstep_timeout: float = field(
        default=0.5, metadata=_dyn("wall seconds to wait for a tick's motor command before holding the last one")
    )
    watchdog_timeout: float = field(
        default=0.1, metadata=_dyn("sim seconds without a good motor command after which the motors go to 0 V")
    )
    mass_scale: float = field(default=1.0, metadata=_dyn("factor on the leg segments' masses"))
    damping_scale: float = field(default=1.0, metadata=_dyn("factor on joint damping"))
    friction_scale: float = field(default=1.0, metadata=_dyn("factor on joint and cable friction"))
    motor_strength: tuple[float, ...] = field(
        default=(1.0,) * N_TENDONS, metadata=_dyn("12 factors on the motors' tensions (fl_m0 to hr_m2)")
    )
    command_delay: float = field(default=0.003, metadata=_dyn("delay from a motor command to the motors (s)"))
    encoder_ppr: int = field(default=2048, metadata={"doc": "encoder pulses per revolution (x4 decoding)"})
    angle_noise: float = field(default=0.0, metadata=_dyn("std of encoder angle noise (rad)"))
    tension_noise: float = field(default=0.02, metadata=_dyn("std of tension sensor noise (N)"))
    true_velocity: bool = field(default=False, metadata=_dyn("publish true joint velocities, not the estimate"))
    velocity_cutoff: float = field(default=20.0, metadata={"doc": "low-pass corner of the velocity estimate (Hz)"})
    initial_jitter: float = field(default=0.01, metadata={"doc": "std of the random initial joint angles (rad)"})
    start_paused: bool = field(default=False, metadata={"doc": "start paused (advance with /quad/step)"})
    diagnostics_period: float = field(default=1.0, metadata={"doc": "wall seconds between /diagnostics messages"})


def plant_config(cfg: DriverConfig) -> PlantConfig:
    """The plant settings that a driver configuration implies."""
    return PlantConfig(
        seed=cfg.seed,
        physics_dt_s=1.0 / cfg.physics_rate,
        sample_period_s=1.0 / cfg.control_rate,
        mass_scale=cfg.mass_scale,
        damping_scale=cfg.damping_scale,
        friction_scale=cfg.friction_scale,
        motor_strength=tuple(cfg.motor_strength),
        command_delay_s=cfg.command_delay,
        encoder_ppr=cfg.encoder_ppr,
        angle_noise_rad=cfg.angle_noise,
        tension_noise_n=cfg.tension_noise,
        true_velocity=cfg.true_velocity,
        velocity_cutoff_hz=cfg.velocity_cutoff,
        initial_jitter_rad=cfg.initial_jitter,
    )


def validate_driver_config(cfg: DriverConfig) -> None:
    """Check a driver configuration.

    Raises:
        ValueError: naming the bad parameter and what it must be.
    """
    if cfg.clock_mode not in CLOCK_MODES:
        raise ValueError(f"clock_mode={cfg.clock_mode!r}: must be one of {', '.join(CLOCK_MODES)}")
    if not (math.isfinite(cfg.control_rate) and 1.0 <= cfg.control_rate <= 2000.0):
        raise ValueError(f"control_rate={cfg.control_rate}: must be in [1, 2000] Hz")
    if not (math.isfinite(cfg.physics_rate) and 200.0 <= cfg.physics_rate <= 10000.0):
        raise ValueError(f"physics_rate={cfg.physics_rate}: must be in [200, 10000] Hz")
    ratio = cfg.physics_rate / cfg.control_rate
    if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(
            f"physics_rate={cfg.physics_rate} must be a whole multiple of control_rate={cfg.control_rate}"
        )
    if not (math.isfinite(cfg.lockstep_timeout) and 0.001 <= cfg.lockstep_timeout <= 60.0):
        raise ValueError(f"lockstep_timeout={cfg.lockstep_timeout}: must be in [0.001, 60] s")
    if not (math.isfinite(cfg.watchdog_timeout) and 0.0 < cfg.watchdog_timeout <= 10.0):
        raise ValueError(f"watchdog_timeout={cfg.watchdog_timeout}: must be in (0, 10] s")
    if not (math.isfinite(cfg.diagnostics_period) and 0.05 <= cfg.diagnostics_period <= 3600.0):
        raise ValueError(f"diagnostics_period={cfg.diagnostics_period}: must be in [0.05, 3600] s")
    try:
        validate_config(plant_config(cfg))
    except ValueError as exc:
        # Speak of the node's parameter names, not the plant's fields.
        text = str(exc)
        for plant_name, param in _PARAM_OF_PLANT_FIELD.items():
            text = text.replace(plant_name, param)
        raise ValueError(text) from None


_PARAM_OF_PLANT_FIELD = {
    "command_delay_s": "command_delay", "angle_noise_rad": "angle_noise", "tension_noise_n": "tension_noise",
    "velocity_cutoff_hz": "velocity_cutoff", "initial_jitter_rad": "initial_jitter",
    "sample_period_s": "1/control_rate", "physics_dt_s": "1/physics_rate",
}


class SimDriverNode(Node):
    """The simulated robot as a ROS node (see the module docstring)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("sim_driver", **node_kwargs)
        self._params = ParamBinder(self, DriverConfig(), validate_driver_config, self._on_config)
        cfg = self._params.config
        if self.get_parameter("use_sim_time").value:
            raise ValueError("sim_driver publishes /clock and must run with use_sim_time:=false")
        self.plant = QuadPlant(plant_config(cfg))
        self._lockstep = cfg.clock_mode == "lockstep"
        steps_per_tick = round(cfg.physics_rate / cfg.control_rate)
        self._period_s = steps_per_tick / cfg.physics_rate
        self._watchdog = CommandWatchdog(round(cfg.watchdog_timeout * NS_PER_S))
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)

        self.front = DriverFront(self, self, (
            "ticks", "commands", "stale_commands", "future_commands", "rejected_commands", "lockstep_timeouts",
            "watchdog_trips", "physics_resets", "missed_deadlines"))
        self._counts = self.front.counts
        self._pub_joints = self.front.pub_joints  # tests wait on its subscriptions
        self._pub_clock = self.create_publisher(ClockMsg, "/clock", qos.CONTROL)

        self._paused = cfg.start_paused
        self._started = False  # lockstep: first tick published
        self._await_ns = -1  # lockstep: stamp of the tick whose command we wait for
        self._have_command = False  # lockstep: the awaited command arrived (while paused)
        self._published_wall = time.monotonic()
        self._start_wall = time.monotonic()
        self._start_sim_s = self.plant.time_s
        # Per-tick wall time: the driver's own work, and (lockstep) the wait for the graph.
        self._busy_s = 0.0
        self._wait_s = 0.0
        self._timed_ticks = 0
        self._timed_waits = 0

        if self._lockstep:
            poll_s = min(0.02, cfg.lockstep_timeout / 4)
            self._poll_timer = self.create_timer(poll_s, self._lockstep_poll, clock=self._wall)
        else:
            self._next_deadline = time.monotonic() + self._period_s
            self._tick_timer = self.create_timer(self._period_s, self._realtime_tick, clock=self._wall)
            self._publish(self.plant.read())
        self.create_timer(cfg.diagnostics_period, self._publish_diagnostics, clock=self._wall)
        self.get_logger().info(
            f"sim_driver up: {cfg.clock_mode}, control {cfg.control_rate:g} Hz, physics {cfg.physics_rate:g} Hz, "
            f"seed {cfg.seed}, command delay {cfg.command_delay * 1e3:g} ms"
            + (", paused" if self._paused else "")
        )

    # --- configuration -------------------------------------------------------------------
    def _on_config(self, cfg: DriverConfig) -> None:
        self.plant.set_config(plant_config(cfg))
        self._watchdog.timeout_ns = round(cfg.watchdog_timeout * NS_PER_S)
        self.get_logger().info(
            f"plant changed: mass x{cfg.mass_scale:g}, damping x{cfg.damping_scale:g}, "
            f"friction x{cfg.friction_scale:g}, motor strength {list(cfg.motor_strength)}, "
            f"command delay {cfg.command_delay * 1e3:g} ms"
        )

    # --- ticks -----------------------------------------------------------------------------
    def _publish(self, state) -> None:
        t_ns = self.plant.time_ns
        stamp = self.front.publish_state(state, t_ns)
        self._pub_clock.publish(ClockMsg(clock=stamp))
        self._await_ns = t_ns
        self._have_command = False
        self._started = True
        self._published_wall = time.monotonic()

    def _advance(self) -> None:
        """Step the physics one control period with the commands written so far; publish."""
        t0 = time.monotonic()
        self._advance_untimed()
        self._busy_s += time.monotonic() - t0
        self._timed_ticks += 1

    def _advance_untimed(self) -> None:
        now_ns = self.plant.time_ns
        if self._watchdog.expired(now_ns):
            self.plant.write(np.zeros(N_TENDONS))
            self._counts["watchdog_trips"] += 1
            refused_n = self.front.refused_since_good
            refused = f", {refused_n} refused or stale since the last good one" if refused_n else ""
            silent_s = (now_ns - self._watchdog.last_good_ns) / NS_PER_S
            self.get_logger().warning(
                f"no good motor command for {silent_s:.3f} s of sim time{refused}: "
                f"motors off (trip #{self._counts['watchdog_trips']})",
                throttle_duration_sec=2.0,
            )
        try:
            self.plant.step(self._period_s)
            state = self.plant.read()
        except PhysicsError as exc:
            self._counts["physics_resets"] += 1
            self.get_logger().error(f"{exc}; resetting the simulation (this state is not published)")
            self._reset_plant()
            return
        self._counts["ticks"] += 1
        self._publish(state)

    def _reset_plant(self) -> None:
        """Reset the plant and publish a fresh tick (sim time goes on; motors off)."""
        self.plant.reset()
        self._watchdog.disarm(self.plant.time_ns)
        self.plant.step(self._period_s)  # a new stamp for the new state
        self._counts["ticks"] += 1
        self._publish(self.plant.read())

    def _lockstep_poll(self) -> None:
        if self._paused:
            return
        if self._started and time.monotonic() - self._published_wall < self._params.config.lockstep_timeout:
            return  # the awaited command is not late yet (the graph is not asked: that costs)
        if self.count_publishers("/quad/motor_command") == 0 or (
            not self._started and self.front.pub_joints.get_subscription_count() == 0
        ):
            # Nobody commands (or nobody listens yet): wait without advancing sim time.
            self._published_wall = time.monotonic()
            return
        if not self._started:
            self._publish(self.plant.read())
            return
        # Started, and the awaited command is late (checked above): hold the last one and go on.
        self._counts["lockstep_timeouts"] += 1
        self.get_logger().warning(
            f"no motor command for t={self._await_ns / NS_PER_S:.3f} s within "
            f"{self._params.config.lockstep_timeout:g} s: holding the last command "
            f"({self._counts['lockstep_timeouts']} timeouts so far)",
            throttle_duration_sec=2.0,
        )
        self._advance()

    def _realtime_tick(self) -> None:
        if self._paused:
            return
        now = time.monotonic()
        if now - self._next_deadline > self._period_s:
            self._counts["missed_deadlines"] += 1
            self._next_deadline = now
        self._next_deadline += self._period_s
        self._advance()

    # --- commands (the front's backend) --------------------------------------------------------
    def command_rejected(self, msg: MotorCommand, exc: BadArrayError) -> None:
        """A malformed command (counted by the front): log it; the last good command holds."""
        self.get_logger().warning(
            f"motor command rejected ({exc}); {self._holding()} "
            f"({self._counts['rejected_commands']} rejected so far)",
            throttle_duration_sec=2.0,
        )
        # A malformed command for the awaited tick still settles it: the last good one holds.
        if (self._lockstep and self._started and not self._have_command
                and stamp_to_ns(msg.header.stamp) == self._await_ns):
            self._command_settled()

    def command(self, stamp_ns: int, voltage: np.ndarray) -> None:
        """A well-formed command: refused if stale (or, in lockstep, not for the awaited tick)."""
        if not self._lockstep and is_stale(stamp_ns, self.plant.time_ns, self._watchdog.timeout_ns):
            self.front.refuse("stale_commands")
            self.get_logger().warning(
                f"motor command stamped {stamp_ns / NS_PER_S:.3f} s is older than watchdog_timeout "
                f"(sim time {self.plant.time_s:.3f} s): refused; {self._holding()} "
                f"({self._counts['stale_commands']} stale so far)",
                throttle_duration_sec=2.0,
            )
            return
        if self._lockstep:
            if not self._started or stamp_ns < self._await_ns or self._have_command:
                self.front.refuse("stale_commands")
                return
            if stamp_ns > self._await_ns:
                self._counts["future_commands"] += 1
                self.get_logger().warning(
                    f"motor command stamped {stamp_ns / NS_PER_S:.3f} s is ahead of the sim ("
                    f"{self._await_ns / NS_PER_S:.3f} s): dropped; is another driver running?",
                    throttle_duration_sec=2.0,
                )
                return
        self._accept(voltage)
        if self._lockstep:
            self._wait_s += time.monotonic() - self._published_wall
            self._timed_waits += 1
            self._command_settled()

    def _accept(self, voltage: np.ndarray) -> None:
        self.plant.write(voltage)
        self._counts["commands"] += 1
        self._watchdog.feed(self.plant.time_ns)
        self.front.good_command()

    def _holding(self) -> str:
        return ("holding the last good command until the watchdog trips" if self._watchdog.driven
                else "motors stay off")

    def _command_settled(self) -> None:
        """Lockstep: the awaited tick has its command (or holds the last one); go on unless paused."""
        self._have_command = True
        if not self._paused:
            self._advance()

    # --- services (the front's backend) --------------------------------------------------------
    def reset(self) -> tuple[bool, str]:
        """/quad/reset: the plant back to its initial state; sim time goes on."""
        self._reset_plant()
        return True, f"reset at t={self.plant.time_s:.3f} s (sim time goes on); motors off"

    def pause(self, paused: bool) -> tuple[bool, str]:
        """/quad/pause: stop or resume sim time."""
        was = self._paused
        self._paused = paused
        message = f"{'paused' if self._paused else 'running'} at t={self.plant.time_s:.3f} s"
        if was and not self._paused:
            self._published_wall = time.monotonic()
            if self._lockstep and self._have_command:
                self._advance()
            elif not self._lockstep:
                self._next_deadline = time.monotonic() + self._period_s
        return True, message

    def step(self) -> tuple[bool, str]:
        """/quad/step: one tick while paused."""
        if not self._paused:
            return False, "not paused: pause first with /quad/pause (data: true)"
        if self._lockstep and not self._started:
            self._publish(self.plant.read())
        else:
            self._advance()
        return True, f"stepped to t={self.plant.time_s:.3f} s"

    # --- diagnostics ---------------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """A copy of the event counters (with ``refused_since_good``)."""
        return self.front.counters()

    def _publish_diagnostics(self) -> None:
        wall = time.monotonic() - self._start_wall
        sim = self.plant.time_s - self._start_sim_s
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK, name="sim_driver", hardware_id="mujoco",
            message="paused" if self._paused else self._params.config.clock_mode,
        )
        values = {"sim_time_s": f"{self.plant.time_s:.3f}",
                  "real_time_factor": f"{sim / wall:.2f}" if wall > 0 else "0",
                  "tick_work_ms": f"{1e3 * self._busy_s / max(self._timed_ticks, 1):.3f}",
                  "command_wait_ms": f"{1e3 * self._wait_s / max(self._timed_waits, 1):.3f}"}
        self._busy_s = self._wait_s = 0.0
        self._timed_ticks = self._timed_waits = 0
        if any(self._counts[k] for k in ("rejected_commands", "lockstep_timeouts", "physics_resets")):
            status.level = DiagnosticStatus.WARN
        self.front.publish_diagnostics(status, values, self.plant.time_ns)

    def close(self) -> None:
        """Motors off; log the counters."""
        self.plant.close()
        self.get_logger().info(f"sim_driver stopping at t={self.plant.time_s:.3f} s: {self._counts}")


def main(args: list[str] | None = None) -> int:
    return run_node(SimDriverNode, args, executor_factory=SlicedEventsExecutor)


if __name__ == "__main__":
    raise SystemExit(main())
