"""The short-lived node each fallback ``ros2`` invocation uses, and graph look-ups.

Every invocation makes one hidden node (name ``_ros2cli_<purpose>_<pid>``) on a fresh rclpy
context, spins it only while it waits for something, and tears everything down on exit; no
daemon is involved. Discovery under Fast DDS is not instantaneous: measured here with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a new participant sees an existing one after
10 ms about half the time and after up to ~3 s otherwise (it waits for the peer's periodic
announcement). Hence:

- listings (``node list``, ``topic list``, ``service list``) spin for ``--spin-time``
  (default :func:`list_spin_time_s`: a bit more than the 3 s announcement period with
  localhost-only discovery, 1 s with multicast discovery), and on while the graph is still changing (until it
  has been still for :data:`SETTLE_QUIET_S`, at most :data:`SETTLE_MAX_EXTRA_S` more), then
  print what was discovered; a node whose discovery is still pending can be missing;
- commands aimed at one named node, topic or service poll until it appears (bounded by the
  command's timeout), so they return as soon as discovery is done.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSPresetProfiles, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

LOCALHOST_LIST_SPIN_TIME_S = 3.2
"""Listing spin with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: just over Fast DDS's 3 s
participant announcement period (measured: 2 s found a just-started node in 80% of 12 tries,
3.2 s in 12 of 12)."""

MULTICAST_LIST_SPIN_TIME_S = 1.0
"""Listing spin with multicast discovery (measured here: peers found within 10-30 ms)."""

SETTLE_QUIET_S = 0.5
"""A listing ends once the graph has not changed for this long (after the spin time)."""

SETTLE_MAX_EXTRA_S = 2.0
"""At most this much longer than the spin time does a listing wait for the graph to settle."""

DISCOVERY_TIMEOUT_S = 5.0
"""Default bound on waiting for one named node or topic to be discovered."""

SPIN_STEP_S = 0.1
HIDDEN_PREFIX = "_"


def list_spin_time_s() -> float:
    """Default discovery spin of a listing for this environment's discovery range."""
    discovery = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper()
    localhost_only = os.environ.get("ROS_LOCALHOST_ONLY") == "1"
    if discovery in ("LOCALHOST", "OFF") or localhost_only or os.environ.get("ROS_STATIC_PEERS"):
        return LOCALHOST_LIST_SPIN_TIME_S
    return MULTICAST_LIST_SPIN_TIME_S


def print_line(text: str, end: str = "\n") -> None:
    """Write ``text`` to stdout and flush, so a script reading the output sees each line at once."""
    sys.stdout.write(text + end)
    sys.stdout.flush()


def print_listing(entries: list[tuple[str, list[str]]], count_only: bool, show_types: bool) -> None:
    """Print ``ros2 topic list`` / ``ros2 service list`` output: names, ``name [types]``, or the count."""
    if count_only:
        print_line(str(len(entries)))
        return
    for name, types in entries:
        print_line(f"{name} [{', '.join(types)}]" if show_types else name)


def add_node_arguments(parser: argparse.ArgumentParser, spin_time_s: float | None = None) -> None:
    """The options every graph command of ros2cli accepts (``--spin-time``, ``-s``, ``--no-daemon``)."""
    if spin_time_s is None:
        spin_time_s = list_spin_time_s()
    parser.add_argument(
        "--spin-time", type=float, default=spin_time_s, metavar="SPIN_TIME",
        help=f"Spin time in seconds to wait for discovery (default: {spin_time_s})")
    parser.add_argument(
        "-s", "--use-sim-time", action="store_true",
        help="Enable ROS simulation time (the node's clock follows /clock)")
    parser.add_argument(
        "--no-daemon", action="store_true",
        help="Do not spawn nor use an already running daemon (always the case here)")


def _sigterm_to_exit(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


class CliNode:
    """A hidden node on its own context, for one command; use as a context manager.

    Args:
        purpose: a word for the node name (letters, digits, underscores).
        use_sim_time: let the node's clock follow ``/clock``.
        node_name: an explicit (visible) node name instead of the hidden default.
    """

    def __init__(self, purpose: str, *, use_sim_time: bool = False, node_name: str | None = None) -> None:
        safe = re.sub(r"[^A-Za-z0-9_]", "_", purpose)
        self.name = node_name or f"{HIDDEN_PREFIX}ros2cli_{safe}_{os.getpid()}"
        self.use_sim_time = use_sim_time
        self.context: Context | None = None
        self.node: Node | None = None
        self.executor: SingleThreadedExecutor | None = None

    def __enter__(self) -> CliNode:
        # SIGINT stays Python's (KeyboardInterrupt); SIGTERM ends the command cleanly too.
        signal.signal(signal.SIGTERM, _sigterm_to_exit)
        self.context = Context()
        rclpy.init(args=["ros2"], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = Node(
                self.name,
                context=self.context,
                start_parameter_services=False,
                enable_rosout=False,
                parameter_overrides=[Parameter("use_sim_time", value=self.use_sim_time)],
                automatically_declare_parameters_from_overrides=True,
            )
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
            self.executor = None
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
            self.context = None

    # --- spinning ------------------------------------------------------------------------

    def spin_once(self, timeout_s: float = SPIN_STEP_S) -> None:
        assert self.executor is not None
        self.executor.spin_once(timeout_sec=timeout_s)

    def spin_for(self, duration_s: float) -> None:
        """Process callbacks for ``duration_s`` seconds of wall time."""
        deadline = time.monotonic() + max(0.0, duration_s)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.spin_once(min(SPIN_STEP_S, left))

    def spin_until(self, predicate: Callable[[], Any], timeout_s: float | None) -> Any:
        """Spin until ``predicate()`` is truthy (return it) or the timeout passes (return None).

        ``timeout_s=None`` waits until interrupted.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            value = predicate()
            if value:
                return value
            if deadline is not None and time.monotonic() >= deadline:
                return None
            self.spin_once()

    def spin_for_discovery(self, spin_time_s: float) -> None:
        """Spin ``spin_time_s``, and on until the graph has settled (bounded); for listings."""
        start = time.monotonic()
        last = self.graph_signature()
        changed = start
        while True:
            self.spin_once()
            now = time.monotonic()
            signature = self.graph_signature()
            if signature != last:
                last, changed = signature, now
            if now - start >= spin_time_s and (
                now - changed >= SETTLE_QUIET_S or now - start >= spin_time_s + SETTLE_MAX_EXTRA_S
            ):
                return

    def graph_signature(self) -> tuple:
        """Everything a listing shows, to tell whether discovery is still adding to it."""
        return (tuple(self.node_names(include_hidden=True)), tuple(
            (n, tuple(t)) for n, t in self.topics(include_hidden=True)), tuple(
            (n, tuple(t)) for n, t in self.services(include_hidden=True)))

    # --- graph ---------------------------------------------------------------------------

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Full names (``/ns/name``) of the nodes discovered so far, this one excluded."""
        assert self.node is not None
        names = []
        for name, ns in self.node.get_node_names_and_namespaces():
            if name == self.name and ns in ("/", ""):
                continue
            if not include_hidden and name.startswith(HIDDEN_PREFIX):
                continue
            names.append(join_name(ns, name))
        return names

    def topics(self, include_hidden: bool = False) -> list[tuple[str, list[str]]]:
        assert self.node is not None
        found = self.node.get_topic_names_and_types()
        return sorted((n, t) for n, t in found if include_hidden or not topic_or_service_is_hidden(n))

    def services(self, include_hidden: bool = False) -> list[tuple[str, list[str]]]:
        assert self.node is not None
        found = self.node.get_service_names_and_types()
        return sorted((n, t) for n, t in found if include_hidden or not topic_or_service_is_hidden(n))

    def topic_types(self, topic: str) -> list[str]:
        """Types of ``topic`` (a full name) in the graph so far; empty if unknown."""
        for name, types in self.topics(include_hidden=True):
            if name == topic:
                return list(types)
        return []

    def expand(self, topic: str) -> str:
        """A topic or service name made absolute, as this node resolves it."""
        from rclpy.expand_topic_name import expand_topic_name

        assert self.node is not None
        return expand_topic_name(topic, self.node.get_name(), self.node.get_namespace())


def join_name(namespace: str, name: str) -> str:
    if not namespace or namespace == "/":
        return f"/{name}"
    return f"{namespace.rstrip('/')}/{name}"


def absolute_node_name(name: str) -> str:
    return name if name.startswith("/") else f"/{name}"


def subscription_qos(node: Node, topic: str, base: str = "sensor_data") -> QoSProfile:
    """QoS that connects to every publisher of ``topic`` (what ros2cli's echo picks).

    Starts from the ``base`` preset and asks for reliable (transient local) delivery only when
    every discovered publisher offers it; with no publisher discovered, the preset itself.
    """
    profile = preset(base)
    infos = node.get_publishers_info_by_topic(topic)
    if not infos:
        return profile
    reliable = sum(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = sum(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    if reliable == len(infos):
        profile.reliability = ReliabilityPolicy.RELIABLE
    else:
        if reliable:
            print("Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. Falling back "
                  "to QoSReliabilityPolicy.BEST_EFFORT as it will connect to all publishers")
        profile.reliability = ReliabilityPolicy.BEST_EFFORT
    if latched == len(infos):
        profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    else:
        if latched:
            print("Some, but not all, publishers are offering QoSDurabilityPolicy.TRANSIENT_LOCAL. Falling "
                  "back to QoSDurabilityPolicy.VOLATILE as it will connect to all publishers")
        profile.durability = DurabilityPolicy.VOLATILE
    return profile


def add_qos_arguments(
    parser: argparse.ArgumentParser, entity: str, default_profile: str | None, default_text: str = ""
) -> None:
    """The ``--qos-*`` options of ros2cli's topic verbs."""
    from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSReliabilityPolicy

    parser.add_argument(
        "--qos-profile", choices=QoSPresetProfiles.short_keys(), default=default_profile,
        help=f"Quality of service preset profile to {entity} with (default: {default_text or default_profile})")
    parser.add_argument("--qos-depth", metavar="N", type=int, default=None,
                        help=f"Queue size setting to {entity} with (overrides the preset)")
    parser.add_argument("--qos-history", choices=QoSHistoryPolicy.short_keys(), default=None,
                        help=f"History of samples setting to {entity} with (overrides the preset)")
    parser.add_argument("--qos-reliability", choices=QoSReliabilityPolicy.short_keys(), default=None,
                        help=f"Quality of service reliability setting to {entity} with (overrides the preset)")
    parser.add_argument("--qos-durability", choices=QoSDurabilityPolicy.short_keys(), default=None,
                        help=f"Quality of service durability setting to {entity} with (overrides the preset)")


def qos_overridden(args: argparse.Namespace) -> bool:
    return any(getattr(args, k) is not None for k in ("qos_depth", "qos_history", "qos_reliability",
                                                      "qos_durability"))


def apply_qos_overrides(profile: QoSProfile, args: argparse.Namespace) -> QoSProfile:
    """``profile`` with the ``--qos-*`` options applied."""
    from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSReliabilityPolicy

    if args.qos_reliability is not None:
        profile.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_durability is not None:
        profile.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_history is not None:
        profile.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
    if args.qos_depth is not None and args.qos_depth >= 0:
        profile.depth = args.qos_depth
    return profile


def preset(name: str) -> QoSProfile:
    """A modifiable copy of a QoS preset."""
    p = QoSPresetProfiles.get_from_short_key(name)
    return QoSProfile(history=p.history, depth=p.depth, reliability=p.reliability, durability=p.durability)
