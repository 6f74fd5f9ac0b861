"""The ROS front that both robot drivers (``sim_driver`` and ``hw_bridge``) share.

A driver node owns one :class:`DriverFront` and hands it a :class:`DriverBackend` (in practice
the node itself): the front makes the shared endpoints, the backend says what they do on its
robot.

- Out: ``/quad/tendon_state`` then ``/quad/joint_states`` (:meth:`DriverFront.publish_state`),
  ``/diagnostics`` (:meth:`DriverFront.publish_diagnostics`: the counters, then the driver's
  own values).
- In: ``/quad/motor_command``. A malformed command (wrong length, NaN, inf) is counted as
  ``rejected_commands`` and handed to :meth:`DriverBackend.command_rejected`; a well-formed
  one goes to :meth:`DriverBackend.command`, which refuses it (:meth:`DriverFront.refuse`,
  e.g. stale by :func:`is_stale`) or takes it (:meth:`DriverFront.good_command`).
  ``refused_since_good`` counts the refusals since the last good command.
- Services: ``/quad/reset`` (std_srvs/Trigger), ``/quad/pause`` (std_srvs/SetBool) and
  ``/quad/step`` (std_srvs/Trigger), answered by the backend's ``reset``, ``pause`` and ``step``
  (a backend without pause or step answers with a refusal).

:class:`CommandWatchdog` is the pure rule "motors off after a timeout without a good command"
for a driver that drives the motors itself (the simulation; the hardware's watchdog sits on the
DAQ side).
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from g2p_common import qos
from g2p_common.messages import joint_state_msg, parse_motor_command, tendon_state_msg
from g2p_common.robot import RobotState
from g2p_common.timeutil import ns_to_stamp
from g2p_common.validate import BadArrayError
from g2p_msgs.msg import MotorCommand, TendonState

TENDON_STATE_TOPIC = "/quad/tendon_state"
JOINT_STATES_TOPIC = "/quad/joint_states"
MOTOR_COMMAND_TOPIC = "/quad/motor_command"
DIAGNOSTICS_TOPIC = "/diagnostics"
RESET_SERVICE = "/quad/reset"
PAUSE_SERVICE = "/quad/pause"
STEP_SERVICE = "/quad/step"


class DriverBackend(Protocol):
    """What a driver's robot does behind the shared front."""

    def command(self, stamp_ns: int, voltage: np.ndarray) -> None:
        """A well-formed motor command (12 finite voltages, V; stamp in ns, 0 = unstamped)."""

    def command_rejected(self, msg: MotorCommand, exc: BadArrayError) -> None:
        """A malformed motor command, already counted; log it (and settle what waits on it)."""

    def reset(self) -> tuple[bool, str]:
        """Put the robot back in its initial state, motors off. Returns (success, message)."""

    def pause(self, paused: bool) -> tuple[bool, str]:
        """Stop (True) or resume (False) robot time. Returns (success, message)."""

    def step(self) -> tuple[bool, str]:
        """Advance one control tick while paused. Returns (success, message)."""


def is_stale(stamp_ns: int, now_ns: int, max_age_ns: int) -> bool:
    """Whether a command stamped ``stamp_ns`` is more than ``max_age_ns`` behind ``now_ns``.

    A zero stamp is an unstamped command and never stale.
    """
    return stamp_ns > 0 and now_ns - stamp_ns > max_age_ns


class CommandWatchdog:
    """Motors off after ``timeout_ns`` (robot time) without a good command.

    Args:
        timeout_ns: robot time without a good command after which the motors must stop (ns).
    """

    def __init__(self, timeout_ns: int) -> None:
        self.timeout_ns = timeout_ns
        self.driven = False  # the motors got a good command since the start, a reset or a trip
        self.last_good_ns = 0

    def feed(self, now_ns: int) -> None:
        """A good command was applied at ``now_ns``."""
        self.last_good_ns = now_ns
        self.driven = True

    def disarm(self, now_ns: int) -> None:
        """The motors were turned off at ``now_ns`` (a reset): nothing to trip until fed again."""
        self.driven = False
        self.last_good_ns = now_ns

    def expired(self, now_ns: int) -> bool:
        """True once per silence: the motors are driven and no good command came for the timeout.

        The caller turns the motors off; the watchdog is then not driven until fed again.
        """
        if self.driven and now_ns - self.last_good_ns >= self.timeout_ns:
            self.driven = False
            return True
        return False


class DriverFront:
    """The shared topics and services of a robot driver node.

    Args:
        node: the node that publishes and takes the motor commands.
        backend: the robot behind the front (see :class:`DriverBackend`).
        counters: names of the driver's event counters, all starting at 0; the front counts
            ``rejected_commands`` and the kinds passed to :meth:`refuse` among them.
        service_node: the node that serves reset, pause and step (default ``node``); a driver
            whose services wait on its robot serves them from a node spun in another thread.
    """

    def __init__(self, node: Node, backend: DriverBackend, counters: Iterable[str],
                 service_node: Node | None = None) -> None:
        self._backend = backend
        self.counts: dict[str, int] = dict.fromkeys(counters, 0)
        self.refused_since_good = 0  # commands refused since the last good one
        self.pub_tendon = node.create_publisher(TendonState, TENDON_STATE_TOPIC, qos.CONTROL)
        self.pub_joints = node.create_publisher(JointState, JOINT_STATES_TOPIC, qos.CONTROL)
        self.pub_diag = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos.EVENTS)
        node.create_subscription(MotorCommand, MOTOR_COMMAND_TOPIC, self._on_command, qos.CONTROL)
        self._logger = node.get_logger()
        services = service_node or node
        services.create_service(Trigger, RESET_SERVICE, self._on_reset)
        services.create_service(SetBool, PAUSE_SERVICE, self._on_pause)
        services.create_service(Trigger, STEP_SERVICE, self._on_step)

    # --- state out ---------------------------------------------------------------------------
    def publish_state(self, state: RobotState, stamp_ns: int):
        """Publish ``state`` stamped ``stamp_ns``: tendon state first, then joint states.

        Returns:
            the stamp as a ``builtin_interfaces/Time`` (for more messages of the same tick).
        """
        stamp = ns_to_stamp(stamp_ns)
        self.pub_tendon.publish(tendon_state_msg(state, stamp))
        self.pub_joints.publish(joint_state_msg(state, stamp))
        return stamp

    def counters(self) -> dict[str, int]:
        """A copy of the event counters, with ``refused_since_good``."""
        return {**self.counts, "refused_since_good": self.refused_since_good}

    def publish_diagnostics(self, status: DiagnosticStatus, values: dict, stamp_ns: int) -> None:
        """Publish ``status`` on /diagnostics with the counters, then ``values``, as its key-values."""
        status.values = [KeyValue(key=k, value=str(v)) for k, v in {**self.counters(), **values}.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = ns_to_stamp(stamp_ns)
        self.pub_diag.publish(msg)

    # --- commands in ---------------------------------------------------------------------------
    def refuse(self, counter: str) -> None:
        """Count a refused command under ``counter`` (and in ``refused_since_good``)."""
        self.counts[counter] += 1
        self.refused_since_good += 1

    def good_command(self) -> None:
        """A good command was taken: ``refused_since_good`` starts again from 0."""
        self.refused_since_good = 0

    def _on_command(self, msg: MotorCommand) -> None:
        try:
            stamp_ns, voltage = parse_motor_command(msg)
        except BadArrayError as exc:
            self.refuse("rejected_commands")
            self._backend.command_rejected(msg, exc)
            return
        self._backend.command(stamp_ns, voltage)

    # --- services ------------------------------------------------------------------------------
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self._backend.reset()
        (self._logger.info if response.success else self._logger.error)(response.message)
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.success, response.message = self._backend.pause(bool(request.data))
        return response

    def _on_step(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self._backend.step()
        return response
