"""``hw_bridge``: the real robot (or the DAQ-side simulation) behind the sim driver's ROS names.

Publishes ``/quad/joint_states`` and ``/quad/tendon_state`` once per STATE frame from the
DAQ side (stamps = DAQ sample time mapped to this computer's clock; wall time, no
``use_sim_time``), forwards ``/quad/motor_command`` to the DAQ side at once (voltage and
slew limits first), serves ``/quad/reset``, ``/quad/estop`` (latching; ``data: false``
releases) and answers ``/quad/pause`` and ``/quad/step`` with a refusal (a real robot
cannot be paused), and publishes the link's statistics on ``/diagnostics`` once a second.

A silent commander needs no watchdog here: a COMMAND frame is sent only for a good received
MotorCommand, so silence reaches the DAQ side, whose watchdog stops the motors. Refused
commands are not forwarded either, so a commander that sends only refused ones is silent to
the DAQ side: malformed ones (wrong length, NaN, inf) and stale ones (a non-zero stamp more
than ``max_command_age`` behind this computer's clock; a zero stamp is an unstamped command
and forwarded). Each kind is counted (``rejected_commands``, ``stale_commands``, and
``refused_since_good`` in ``/diagnostics``) and logged at most once a second with the count.
The topics, the command checks and the services are the shared
:class:`g2p_common.driver_front.DriverFront`; this node is its backend.
"""
from __future__ import annotations

import collections
import math
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import SetBool

from g2p_common.driver_front import DriverFront, is_stale
from g2p_common.names import N_JOINTS, N_TENDONS
from g2p_common.node_main import run_node, spin_until_shutdown
from g2p_common.params import ParamBinder
from g2p_common.validate import BadArrayError
from g2p_msgs.msg import MotorCommand
from quad_hw_bridge.bridge_core import DaqClockMap, StateDecoder
from quad_hw_bridge.calibration import EncoderCalibration
from quad_hw_bridge.daq_config import DEFAULT_COMMAND_ENDPOINT, DEFAULT_STATE_ENDPOINT
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.protocol import Counter, Fault, Request, StateFrame
from quad_hw_bridge.realtime import RealtimeRequest, RealtimeState, apply_realtime, realtime_context
from quad_hw_bridge.safety import VoltageLimiter, VoltageLimits
from quad_hw_bridge.tension_pi import MOTOR_NM_PER_A, SPOOL_RADIUS_M
from quad_hw_bridge.transport import ClientCurve


def _doc(text: str) -> dict:
    return {"doc": text}


@dataclass(frozen=True)
class BridgeConfig:
    """Parameters of ``hw_bridge`` (all read-only after start)."""

    state_endpoint: str = field(default=DEFAULT_STATE_ENDPOINT, metadata=_doc("the DAQ side's state address"))
    command_endpoint: str = field(default=DEFAULT_COMMAND_ENDPOINT, metadata=_doc("the DAQ side's command address"))
    control_rate: float = field(default=100.0, metadata=_doc("expected DAQ frame rate (Hz); the DAQ's own rules"))
    counts_per_rev: int = field(default=8192, metadata=_doc("decoded encoder counts per revolution"))
    zero_offset_counts: tuple[int, ...] = field(default=(0,) * N_JOINTS, metadata=_doc("count at each joint's zero"))
    direction: tuple[int, ...] = field(default=(1,) * N_JOINTS, metadata=_doc("+1/-1 per joint so flexion is +"))
    velocity_cutoff_hz: float = field(default=20.0, metadata=_doc("low-pass corner of the velocity estimate (Hz)"))
    max_voltage: float = field(default=10.0, metadata=_doc("|amplifier input| limit (V)"))
    slew_rate: float = field(default=2000.0, metadata=_doc("largest voltage change per second (V/s)"))
    silence_timeout: float = field(default=0.2, metadata=_doc("no state for this long: link down (s)"))
    reconnect_after: float = field(default=2.0, metadata=_doc("rebuild the sockets after this long silent (s)"))
    request_timeout: float = field(default=1.0, metadata=_doc("how long reset/e-stop wait for the DAQ (s)"))
    max_command_age: float = field(default=0.1, metadata=_doc(
        "a command stamped longer ago than this is stale: refused, not forwarded (s)"))
    diagnostics_period: float = field(default=1.0, metadata=_doc("period of /diagnostics (s)"))
    motor_nm_per_a: float = field(default=MOTOR_NM_PER_A, metadata=_doc("torque constant, for current sensing"))
    spool_radius_m: float = field(default=SPOOL_RADIUS_M, metadata=_doc("spool radius, for current sensing (m)"))
    rt_priority: int = field(default=70, metadata=_doc("SCHED_FIFO priority 1-99 of the link thread; 0 = off"))
    rt_cpu: int = field(default=-1, metadata=_doc("pin the link thread to this CPU; -1 = any"))
    gc_freeze: bool = field(default=True, metadata=_doc("no automatic gc; young objects collected by the link "
                                                        "thread between frames"))
    gil_switch_interval: float = field(default=0.0005, metadata=_doc(
        "sys.setswitchinterval (s): how long the link thread may wait for the GIL held by another thread"))
    curve_enabled: bool = field(default=False, metadata=_doc("encrypt and authenticate the link with CURVE"))
    curve_client_secret_file: str = field(default="", metadata=_doc("this client's .key_secret certificate"))
    curve_server_public_file: str = field(default="", metadata=_doc("the DAQ server's public .key certificate"))


def validate_bridge_config(cfg: BridgeConfig) -> None:
    """Raises ValueError naming the first bad parameter."""
    EncoderCalibration(cfg.counts_per_rev, tuple(cfg.zero_offset_counts), tuple(cfg.direction))
    VoltageLimits(cfg.max_voltage, cfg.slew_rate)
    if not 1.0 <= cfg.control_rate <= 5000.0:
        raise ValueError(f"control_rate must be in [1, 5000] Hz, got {cfg.control_rate}")
    if not 0 < cfg.velocity_cutoff_hz < cfg.control_rate / 2:
        raise ValueError(f"velocity_cutoff_hz must be in (0, control_rate/2), got {cfg.velocity_cutoff_hz}")
    for name in ("silence_timeout", "reconnect_after", "request_timeout", "diagnostics_period", "max_command_age"):
        if not getattr(cfg, name) > 0:
            raise ValueError(f"{name} must be > 0 s, got {getattr(cfg, name)}")
    if cfg.curve_enabled and not (cfg.curve_client_secret_file and cfg.curve_server_public_file):
        raise ValueError("curve_enabled needs curve_client_secret_file and curve_server_public_file "
                         "(make keys with python -m quad_hw_bridge.curve_keys DIR)")
    RealtimeRequest(cfg.rt_priority, cfg.rt_cpu).validate()
    if not 1e-5 <= cfg.gil_switch_interval <= 0.1:
        raise ValueError(f"gil_switch_interval must be in [1e-5, 0.1] s, got {cfg.gil_switch_interval}")
    if not (cfg.motor_nm_per_a > 0 and cfg.spool_radius_m > 0):
        raise ValueError("motor_nm_per_a and spool_radius_m must be > 0")


def _percentile_us(values: collections.deque, q: float) -> str:
    if not values:
        return "n/a"
    return f"{np.percentile(np.fromiter(values, dtype=np.float64), q) / 1e3:.0f}"


class HwBridgeNode(Node):
    """ROS side of the robot link; the same topics and services as ``sim_driver``."""

    def __init__(self) -> None:
        super().__init__("hw_bridge")
        self._params = ParamBinder(self, BridgeConfig(), validate_bridge_config)
        cfg = self._params.config
        if self.get_parameter("use_sim_time").value:
            raise ValueError("hw_bridge runs on wall time: start it with use_sim_time:=false")
        self.calib = EncoderCalibration(cfg.counts_per_rev, tuple(cfg.zero_offset_counts), tuple(cfg.direction))
        self._calib_crc = self.calib.fingerprint()
        self.decoder = StateDecoder(self.calib, 1.0 / cfg.control_rate, cfg.velocity_cutoff_hz,
                                    cfg.motor_nm_per_a / cfg.spool_radius_m)
        self.clock_map = DaqClockMap()
        self._max_age_ns = round(cfg.max_command_age * 1e9)
        self.limiter = VoltageLimiter(VoltageLimits(cfg.max_voltage, cfg.slew_rate), max_dt_s=1.0 / cfg.control_rate)
        curve = ClientCurve(cfg.curve_client_secret_file, cfg.curve_server_public_file) if cfg.curve_enabled else None
        # The link's ZeroMQ I/O threads run at the link thread's priority (if permitted).
        self._zmq_ctx, self._ctx_refused = realtime_context(cfg.rt_priority, "hw_bridge ZeroMQ")
        self.link = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint, curve,
                                       cfg.silence_timeout, cfg.reconnect_after), ctx=self._zmq_ctx)
        self._estop = False
        self._by_stamp: collections.OrderedDict[int, StateFrame] = collections.OrderedDict()
        self._stamp_lock = threading.Lock()
        self._warned: set[str] = set()
        self._link_was_up = False
        self._last_log_s: dict[str, float] = {}

        # Services wait up to request_timeout for the DAQ side, so they and the diagnostics live
        # on a helper node spun in its own thread: the command path (this node) runs on an
        # events executor that never waits behind them.
        self._srv_node = Node("hw_bridge_services", context=self.context)
        self.front = DriverFront(self, self, ("states", "published", "commands", "rejected_commands",
                                              "stale_commands", "unmatched_commands", "daq_sessions", "link_downs",
                                              "rt_refused"), service_node=self._srv_node)
        self._counts = self.front.counts
        self._srv_node.create_service(SetBool, "/quad/estop", self._on_estop)
        self._srv_node.create_timer(cfg.diagnostics_period, self._publish_diagnostics)
        self._srv_executor = SingleThreadedExecutor(context=self.context)
        self._srv_executor.add_node(self._srv_node)
        self._srv_stop = threading.Event()
        self._srv_thread = threading.Thread(target=self._spin_services, name="hw_bridge_services", daemon=True)
        self._srv_thread.start()

        sys.setswitchinterval(cfg.gil_switch_interval)
        self._rt = RealtimeState()
        self._running = True
        self._thread = threading.Thread(target=self._receive_loop, name="daq_link", daemon=True)
        self._thread.start()
        self.get_logger().info(f"hw_bridge: DAQ states from {cfg.state_endpoint}, commands to {cfg.command_endpoint}"
                               f"{', CURVE on' if curve else ''}")

    def _spin_services(self) -> None:
        spin_until_shutdown(self._srv_executor, self.context, lambda text: self._log_limited("services", text),
                            self._srv_stop)

    # --- DAQ -> ROS -----------------------------------------------------------------------
    def _receive_loop(self) -> None:
        cfg = self._params.config
        self._rt = apply_realtime(RealtimeRequest(cfg.rt_priority, cfg.rt_cpu, gc_freeze=cfg.gc_freeze),
                                  "hw_bridge link thread")
        self._rt.refused += self._ctx_refused
        (self.get_logger().warning if self._rt.refused else self.get_logger().info)(
            f"link thread {self._rt.summary()}")
        self._counts["rt_refused"] = len(self._rt.refused)
        next_collect_s = time.monotonic()
        while self._running:
            now_s = time.monotonic()
            if now_s >= next_collect_s:  # between frames: the link's slack time
                self._rt.collect()
                next_collect_s = now_s + 0.1
            try:
                received = self.link.poll(0.05)
            except Exception as exc:  # a socket error must not kill the thread silently
                self._log_limited("poll", f"DAQ link poll failed: {type(exc).__name__}: {exc}")
                time.sleep(0.05)
                continue
            if not self.context.ok():
                return  # shutting down: the publishers are gone
            try:
                for r in received:
                    self._on_state(r)
            except Exception as exc:
                if not self.context.ok():
                    return
                self._log_limited("state", f"could not handle a DAQ state: {type(exc).__name__}: {exc}")
            up = self.link.link_up()
            if self._link_was_up and not up:
                self._counts["link_downs"] += 1
                self.get_logger().error(f"DAQ link down: no state for {self.link.silent_s():.2f} s; "
                                        "joint states paused until it returns")
            self._link_was_up = up

    def _on_state(self, r) -> None:
        f = r.frame
        self.link.send_heartbeat(f)  # first, so the round trip measures the link, not the publishing
        self._counts["states"] += 1
        if r.new_session:
            self._counts["daq_sessions"] += 1
            self.decoder.reset(f.period_ns * 1e-9 if f.period_ns else None)
            self.clock_map.reset()
            with self._stamp_lock:
                self._by_stamp.clear()
            self._warned.clear()
            self.get_logger().info(f"DAQ session {f.session:08x} ({'sim' if f.sim_backend else 'hardware'}, "
                                   f"{1e9 / f.period_ns:.0f} Hz, faults {f.faults!r})")
            if self._estop:
                self.link.request(Request.ESTOP)  # the latch outlives a DAQ restart
        if r.acked & Request.RESET:
            self.decoder.reset()
        self._check_consistency(f)
        ros_now_ns = self.get_clock().now().nanoseconds
        recv_ros_ns = ros_now_ns - (time.monotonic_ns() - r.recv_ns)
        stamp_ns = self.clock_map.map(f.sample_time_ns, recv_ros_ns)
        state = self.decoder.decode(f, r.skipped, stamp_ns * 1e-9)
        with self._stamp_lock:
            self._by_stamp[stamp_ns] = f
            while len(self._by_stamp) > 256:
                self._by_stamp.popitem(last=False)
        self.front.publish_state(state, stamp_ns)
        self._counts["published"] += 1

    def _check_consistency(self, f: StateFrame) -> None:
        if f.calib_crc != self._calib_crc and "calib" not in self._warned:
            self._warned.add("calib")
            self.get_logger().error("the DAQ side's encoder calibration differs from this bridge's "
                                    "(counts_per_rev, zero_offset_counts, direction): make them equal, or its "
                                    "joint-range trip checks other angles than the ones published")
        rate = self._params.config.control_rate
        if f.period_ns and abs(1e9 / f.period_ns - rate) > 1e-3 * rate and "rate" not in self._warned:
            self._warned.add("rate")
            self.get_logger().warning(f"the DAQ side runs at {1e9 / f.period_ns:g} Hz, control_rate says {rate:g} Hz;"
                                      " following the DAQ")

    # --- ROS -> DAQ (the front's backend) ---------------------------------------------------
    def command_rejected(self, msg: MotorCommand, exc: BadArrayError) -> None:
        """A malformed command (counted by the front): not forwarded."""
        self._log_refused("rejected_commands", f"motor command rejected: {exc}")

    def command(self, stamp_ns: int, voltage: np.ndarray) -> None:
        """A well-formed command: forwarded to the DAQ side (limited) unless stale."""
        now_ns = self.get_clock().now().nanoseconds
        if is_stale(stamp_ns, now_ns, self._max_age_ns):
            self.front.refuse("stale_commands")
            self._log_refused("stale_commands", f"motor command stamped {(now_ns - stamp_ns) * 1e-9:.3f} s ago "
                              f"(more than max_command_age {self._params.config.max_command_age:g} s) refused")
            return
        self.front.good_command()
        if self._estop:
            voltage = np.zeros(N_TENDONS)
        out = self.limiter.apply(voltage, time.monotonic())
        with self._stamp_lock:
            answering = self._by_stamp.get(stamp_ns)
        if answering is None:
            self._counts["unmatched_commands"] += 1
        if self.link.send_command(out, answering):
            self._counts["commands"] += 1

    def _log_refused(self, counter: str, text: str) -> None:
        self._log_limited(counter, f"{text}; not forwarded, the DAQ side's watchdog stops the motors "
                          f"({self._counts[counter]} so far, {self.front.refused_since_good} refused since "
                          "the last good command)")

    # --- services (reset, pause and step: the front's backend) ------------------------------
    def _request(self, req: Request) -> tuple[bool, str]:
        request_id = self.link.request(req)
        deadline = time.monotonic() + self._params.config.request_timeout
        while time.monotonic() < deadline:
            if self.link.acknowledged(request_id):
                return True, ""
            time.sleep(0.002)
        return False, (f"the DAQ side did not acknowledge within {self._params.config.request_timeout:g} s "
                       f"(link {'up' if self.link.link_up() else 'down'}); the request stays queued")

    def reset(self) -> tuple[bool, str]:
        """/quad/reset: ask the DAQ side to reset; the bridge's limiter starts again from 0 V."""
        ok, why = self._request(Request.RESET)
        self.limiter.zero(time.monotonic())
        return ok, "reset: motors off, robot in its initial state" if ok else f"reset failed: {why}"

    def _on_estop(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data:
            self._estop = True
            self.limiter.zero(time.monotonic())
            ok, why = self._request(Request.ESTOP)
            response.success = ok
            response.message = ("e-stop latched here and on the DAQ side; motors at zero until released"
                                if ok else f"e-stop latched here (commands forced to 0 V) but {why}")
            self.get_logger().error(response.message)
        else:
            ok, why = self._request(Request.RELEASE)
            if ok:
                self._estop = False
                self.limiter.zero(time.monotonic())
            response.success = ok
            response.message = "e-stop released" if ok else f"e-stop still latched: {why}"
            self.get_logger().warning(response.message)
        return response

    def pause(self, paused: bool) -> tuple[bool, str]:
        """/quad/pause: refused."""
        return False, "a real robot cannot be paused (hw_bridge); use /quad/estop to stop the motors"

    def step(self) -> tuple[bool, str]:
        """/quad/step: refused."""
        return False, "single-stepping exists only in simulation (sim_driver)"

    # --- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        f = self.link.last_state
        s = self.link.stats
        up = self.link.link_up()
        faults = f.faults if f is not None else Fault.NONE
        status = DiagnosticStatus(name="hw_bridge: DAQ link", hardware_id="sim" if f and f.sim_backend else "daq")
        if not up:
            status.level, status.message = DiagnosticStatus.ERROR, f"no DAQ state for {self.link.silent_s():.1f} s"
        elif faults & (Fault.ESTOP | Fault.RANGE | Fault.BACKEND) or self._estop:
            status.level, status.message = DiagnosticStatus.ERROR, f"motors stopped: {faults!r}"
        elif f is not None and f.calib_crc != self._calib_crc:
            status.level, status.message = DiagnosticStatus.WARN, "encoder calibration differs from the DAQ side's"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "idle (DAQ watchdog holds motors at zero)" if faults else "commanding"
        values = {
            "link_up": up, "estop_latched": self._estop or bool(faults & Fault.ESTOP),
            "daq_session": f"{self.link.session:08x}", "daq_faults": repr(faults),
            "frames_received": s.received, "frames_lost": s.lost, "frames_old": s.old, "frames_rejected": s.rejected,
            "frames_rejected_by_reason": repr(s.rejected_by_reason), "send_dropped": s.send_dropped,
            "reconnects": s.reconnects,
            "loss_ratio": f"{s.lost / max(1, s.lost + s.received):.4f}",
            "rtt_median_us": _percentile_us(self.link.rtt_ns, 50), "rtt_p99_us": _percentile_us(self.link.rtt_ns, 99),
            "rtt_max_us": _percentile_us(self.link.rtt_ns, 100),
            "loop_latency_median_us": _percentile_us(self.link.loop_latency_ns, 50),
            "loop_latency_p99_us": _percentile_us(self.link.loop_latency_ns, 99),
            "bridge_clamped": self.limiter.clamped, "bridge_slew_limited": self.limiter.slewed,
        }
        if f is not None:
            values.update({f"daq_{c.name.lower()}": int(f.counters[c]) for c in Counter})
        self.front.publish_diagnostics(status, values, self.get_clock().now().nanoseconds)

    def _log_limited(self, key: str, text: str, period_s: float = 1.0) -> None:
        now = time.monotonic()
        if now - self._last_log_s.get(key, -math.inf) >= period_s:
            self._last_log_s[key] = now
            self.get_logger().warning(text)

    def close(self) -> None:
        """Stop the receive thread and close the link (the DAQ watchdog then zeroes the motors)."""
        self._running = False
        self._thread.join(2.0)
        self._srv_stop.set()  # the service thread leaves its executor before the executor shuts down
        self._srv_thread.join(2.0)
        self._srv_executor.shutdown(timeout_sec=1.0)
        self._srv_node.destroy_node()
        self.link.close()
        self._zmq_ctx.term()
        self.get_logger().info(f"hw_bridge stopping: {self.front.counters()}, link {self.link.stats}")


def main(args: list[str] | None = None) -> int:
    from g2p_common.executor import SlicedEventsExecutor

    # The events executor: the least Python work per forwarded command (MultiThreadedExecutor
    # before: see the package README, "Measured").
    return run_node(HwBridgeNode, args, executor_factory=SlicedEventsExecutor)


if __name__ == "__main__":
    import sys

    sys.exit(main())
