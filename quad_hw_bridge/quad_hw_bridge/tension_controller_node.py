"""The ``tension_controller`` node: PI control of the twelve tendon tensions.

Subscribes ``/quad/activation`` (g2p_msgs/Activation, 12 values, each a fraction of the
tendon's maximal tension) and ``/quad/tendon_state`` (g2p_msgs/TendonState); publishes
``/quad/motor_command`` (g2p_msgs/MotorCommand, amplifier volts). All on g2p_common.qos.CONTROL.

Lockstep rule: exactly one MotorCommand per received Activation, stamped with the
Activation's ``header.stamp``, computed from the latest TendonState. The work per message is
a few numpy operations on 12 values.

Watchdog: when no *good* activation arrived for ``watchdog_timeout`` seconds of node time (sim
time under ``use_sim_time``), one MotorCommand of zero volts is published (stamped with the
node's time) and the integrators are reset; outputs stay zero until a good activation arrives.
Refused activations do not count as a sign of life: a stream of them after good ones holds the
last good activation for at most ``watchdog_timeout``, then the outputs are zero.

Bad input: activations outside [0, 1] are clipped and counted; activations with NaN, inf or the
wrong length, or stale (a non-zero stamp more than ``watchdog_timeout`` older than the node's
clock), are refused and counted and the last good one is held until the watchdog trips (a
command is still published, so a lockstep tick never stalls); tendon states with bad tensions
or names in another order are refused and counted. Warnings are rate-limited; counters are
logged every ``report_period`` seconds when they changed, and at shutdown.

Stamps: the PI's step is the difference of the activations' stamps while they move forward (in
lockstep, exactly one control period). An activation stamped zero (a bare ``ros2 topic pub``),
with the stamp of the one before, or with an older one, is still used, but its step is taken
from the node's clock; such stamps are counted and logged (rate-limited).

Parameters: the PI's (see :class:`quad_hw_bridge.tension_pi.TensionPIConfig`: ``kp_v_per_n``,
``ki_v_per_n_s``, ``feedforward_v_per_n``, ``pretension_n``, ``max_tension_n``,
``min_voltage_v``, ``max_voltage_v``, ``slew_rate_v_per_s``, ``max_dt_s``, ``reference_lag_s``,
``response_delay_steps``; all settable at run time), ``watchdog_timeout`` (s, run time too),
``control_rate`` (Hz, the expected activation rate, used for the first step after a start),
``report_period`` (s).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from rclpy.node import Node

from g2p_common.names import TENDON_NAMES
from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_common.qos import CONTROL
from g2p_common.timeutil import stamp_to_ns
from g2p_msgs.msg import Activation, MotorCommand, TendonState
from quad_hw_bridge.tension_pi import ControllerCounters, TensionController, TensionPIConfig

_PI = TensionPIConfig()
_WARN_THROTTLE_S = 2.0
_STAMP_WARN_THROTTLE_S = 10.0


def _dyn(doc: str) -> dict:
    return {"doc": doc, "dynamic": True}


@dataclass(frozen=True)
class TensionControllerConfig:
    """The node's parameters; the PI's fields mirror TensionPIConfig."""

    kp_v_per_n: float = field(default=_PI.kp_v_per_n, metadata=_dyn("proportional gain (V/N)"))
    ki_v_per_n_s: float = field(default=_PI.ki_v_per_n_s, metadata=_dyn("integral gain (V/(N s))"))
    feedforward_v_per_n: float = field(default=_PI.feedforward_v_per_n,
                                       metadata=_dyn("static feed-forward (V/N); 0 disables it"))
    pretension_n: float = field(default=_PI.pretension_n,
                                metadata=_dyn("tension at activation 0, and the command floor (N)"))
    max_tension_n: float = field(default=_PI.max_tension_n, metadata=_dyn("tension at activation 1 (N)"))
    min_voltage_v: float = field(default=_PI.min_voltage_v, metadata=_dyn("amplifier input low end (V)"))
    max_voltage_v: float = field(default=_PI.max_voltage_v, metadata=_dyn("amplifier input high end (V)"))
    slew_rate_v_per_s: float = field(default=_PI.slew_rate_v_per_s, metadata=_dyn("command slew limit (V/s); 0 = off"))
    max_dt_s: float = field(default=_PI.max_dt_s, metadata=_dyn("longest control step integrated (s)"))
    reference_lag_s: float = field(default=_PI.reference_lag_s,
                                   metadata=_dyn("lag of the modelled drive response the feedback compares with (s)"))
    response_delay_steps: int = field(default=_PI.response_delay_steps,
                                      metadata=_dyn("control steps from a command to its first measured effect"))
    watchdog_timeout: float = field(default=0.1, metadata=_dyn("activation silence that zeroes the outputs (s)"))
    control_rate: float = field(default=100.0, metadata={"doc": "expected activation rate (Hz)"})
    report_period: float = field(default=10.0, metadata={"doc": "how often changed counters are logged (s)"})

    def pi_config(self) -> TensionPIConfig:
        """The PI core's configuration.

        Raises:
            ValueError: if the gains or limits are not acceptable.
        """
        names = {f.name for f in dataclasses.fields(TensionPIConfig)}
        return TensionPIConfig(**{k: v for k, v in dataclasses.asdict(self).items() if k in names})


def validate(cfg: TensionControllerConfig) -> None:
    """Raise ValueError with the reason if ``cfg`` is not acceptable."""
    cfg.pi_config()
    for name in ("watchdog_timeout", "control_rate", "report_period"):
        value = getattr(cfg, name)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be > 0, got {value}")


class TensionControllerNode(Node):
    """Activation in, motor command out, one per activation; zero volts when activations stop."""

    def __init__(self) -> None:
        super().__init__("tension_controller")
        self._params = ParamBinder(self, TensionControllerConfig(), validate=validate, on_change=self._reconfigure)
        cfg = self._params.config
        self.core = TensionController(cfg.pi_config(), cfg.watchdog_timeout, 1.0 / cfg.control_rate)
        self._tendon_names = list(TENDON_NAMES)
        self._tension_stamp_ns = -1
        self._pub = self.create_publisher(MotorCommand, "/quad/motor_command", CONTROL)
        self._cmd_msg = MotorCommand()
        self.create_subscription(TendonState, "/quad/tendon_state", self._on_tendon_state, CONTROL)
        self.create_subscription(Activation, "/quad/activation", self._on_activation, CONTROL)
        self._watchdog_timer = self.create_timer(cfg.watchdog_timeout / 4.0, self._on_watchdog)
        self._report_timer = self.create_timer(cfg.report_period, self._report)
        self._reported = dataclasses.replace(self.core.counters)
        self._stopped_cleanly = False
        self.get_logger().info(
            f"tension PI: kp {cfg.kp_v_per_n:g} V/N, ki {cfg.ki_v_per_n_s:g} V/(N s), "
            f"feed-forward {cfg.feedforward_v_per_n:.4g} V/N, tension {cfg.pretension_n:g}..{cfg.max_tension_n:g} N, "
            f"output [{self.core.pi.config.floor_v:.3f}, {cfg.max_voltage_v:g}] V, watchdog {cfg.watchdog_timeout:g} s"
        )

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_tendon_state(self, msg: TendonState) -> None:
        if list(msg.names) != self._tendon_names and len(msg.names) > 0:
            self.core.counters.tensions_rejected += 1
            self.get_logger().warning(
                f"tendon_state refused: names must be {', '.join(TENDON_NAMES)} in that order, got {list(msg.names)}",
                throttle_duration_sec=_WARN_THROTTLE_S,
            )
            return
        if self.core.set_tension(msg.tension):
            self._tension_stamp_ns = stamp_to_ns(msg.header.stamp)
        else:
            self.get_logger().warning(
                f"tendon_state refused ({self.core.counters.tensions_rejected} so far): "
                f"{self.core.counters.last_error}; holding the last good tensions",
                throttle_duration_sec=_WARN_THROTTLE_S,
            )

    def _on_activation(self, msg: Activation) -> None:
        now_s = self._now_s()
        c = self.core.counters
        clipped_before, unusable_before = c.activations_clipped, c.stamps_unusable
        stamp_ns = stamp_to_ns(msg.header.stamp)
        accepted = self.core.set_activation(msg.activation, now_s, stamp_ns * 1e-9)
        if not accepted:
            held = "zero volts" if self.core.tripped else "holding the last good activation until the watchdog trips"
            self.get_logger().warning(
                f"activation refused ({c.activations_rejected} so far, {c.refused_since_good} since the last "
                f"good one): {c.last_error}; {held}",
                throttle_duration_sec=_WARN_THROTTLE_S,
            )
        elif c.activations_clipped != clipped_before:
            self.get_logger().warning(
                f"activation outside [0, 1] clipped ({c.activations_clipped} messages so far)",
                throttle_duration_sec=_WARN_THROTTLE_S,
            )
        if stamp_ns > self._tension_stamp_ns:
            c.tensions_late += 1
        trips_before = c.watchdog_trips
        # A refused message steps the PI on the node's clock: its stamp is not to be trusted.
        voltage = self.core.command(now_s, stamp_ns * 1e-9 if accepted else None)
        if c.stamps_unusable != unusable_before:
            self.get_logger().warning(
                f"activation stamped {stamp_ns * 1e-9:.3f} s (zero, repeated or going backwards; "
                f"{c.stamps_unusable} so far): the PI's step is taken from the node's clock",
                throttle_duration_sec=_STAMP_WARN_THROTTLE_S,
            )
        if c.watchdog_trips != trips_before:
            self._log_trip()
        out = self._cmd_msg  # one message, refilled every tick (publish copies it out)
        out.header.stamp = msg.header.stamp
        out.header.frame_id = msg.header.frame_id
        out.voltage = voltage.tolist()
        self._pub.publish(out)

    def _on_watchdog(self) -> None:
        if self.core.watchdog(self._now_s()):
            out = MotorCommand()
            out.header.stamp = self.get_clock().now().to_msg()
            out.voltage = [0.0] * len(TENDON_NAMES)
            self._pub.publish(out)
            self._log_trip()

    def _log_trip(self) -> None:
        c = self.core.counters
        refused = f", {c.refused_since_good} refused since the last good one" if c.refused_since_good else ""
        self.get_logger().warning(
            f"no good activation for {self.core.watchdog_timeout_s:g} s{refused}: motor commands set to 0 V "
            f"(trip #{c.watchdog_trips})"
        )

    def _reconfigure(self, cfg: TensionControllerConfig) -> None:
        self.core.pi.set_config(cfg.pi_config())
        if cfg.watchdog_timeout != self.core.watchdog_timeout_s:
            self.core.watchdog_timeout_s = cfg.watchdog_timeout
            self._watchdog_timer.cancel()
            self.destroy_timer(self._watchdog_timer)
            self._watchdog_timer = self.create_timer(cfg.watchdog_timeout / 4.0, self._on_watchdog)
        self.get_logger().info(f"reconfigured: {cfg}")

    def _counters_line(self) -> str:
        c: ControllerCounters = self.core.counters
        return (f"counters: {c.commands} commands, {c.activations_clipped} activations clipped, "
                f"{c.activations_rejected} refused ({c.activations_stale} stale), "
                f"{c.stamps_unusable} stepped on the node clock, {c.tensions_rejected} tendon states refused, "
                f"{c.watchdog_trips} watchdog trips, {c.tensions_late} answered with an older tension")

    def _report(self) -> None:
        c = self.core.counters
        keys = ("activations_clipped", "activations_rejected", "stamps_unusable", "tensions_rejected",
                "watchdog_trips")
        if any(getattr(c, k) != getattr(self._reported, k) for k in keys):
            self.get_logger().info(self._counters_line())
            self._reported = dataclasses.replace(c)

    def before_shutdown(self) -> None:
        """On SIGINT or SIGTERM, with the graph still up: publish zero volts once, log the counters."""
        out = MotorCommand()
        out.header.stamp = self.get_clock().now().to_msg()
        out.voltage = [0.0] * len(TENDON_NAMES)
        self._pub.publish(out)
        self.get_logger().info(f"stopping, motor commands set to 0 V; {self._counters_line()}")
        self._stopped_cleanly = True

    def close(self) -> None:
        """Log the counters if :meth:`before_shutdown` did not (the context went down first)."""
        if not self._stopped_cleanly:
            self.get_logger().info(self._counters_line())


def _executor():
    # The events executor dispatches each message with far less Python work than the
    # SingleThreadedExecutor (two messages per control tick here, plus /clock).
    from g2p_common.executor import SlicedEventsExecutor

    return SlicedEventsExecutor()


def main(args: list[str] | None = None) -> int:
    return run_node(TensionControllerNode, args, executor_factory=_executor)


if __name__ == "__main__":
    raise SystemExit(main())
