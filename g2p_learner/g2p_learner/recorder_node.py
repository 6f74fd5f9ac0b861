"""``recorder``: records topics to a rosbag2 bag (MCAP) that rosbag2, rosbags and Foxglove read.

    ros2 run g2p_learner recorder --ros-args -p output:=runs/bag1 [-p topics:="[/a, /b]"] [-p all_topics:=true]

The graph's topics (docs/interfaces.md) and ``/parameter_events`` are subscribed to at start,
with the types and QoS docs/interfaces.md gives them (``g2p_common.qos``), as every node of the graph does: the recorder
is then matched with a publisher as early as they are and records from the first tick, even
in lockstep, where the graph does not wait for it. Any other selected topic is found as
``ros2 bag record`` finds it: the graph is polled every ``discovery_period`` s and the topic
subscribed to once a publisher is seen, with that publisher's reliability and durability (a
latched topic is received as latched). Every subscription has a deep history
(``queue_depth``); a topic's ``offered_qos_profiles`` are its publishers' when its first
message comes.
Messages are taken as serialized bytes (no deserialization) and handed to a
:class:`g2p_learner.bag_writer.BagWriter`, whose own thread writes the chunks, so taking
never waits for the disk.

Taking: the recorded topics' subscriptions belong to the node but not to its executor. A
thread of their own (``recorder-take``) waits on one rcl wait set over them (and a guard
condition that wakes it for a topic found later and for the stop) and takes every message
that is ready, without the executor's work per wake-up (most of the recorder's CPU when
every message went through rclpy's Python wait sets). The executor,
:class:`g2p_common.executor.SlicedEventsExecutor`, keeps the parameters, the timers
(discovery, status) and, under ``use_sim_time``, the TimeSource's ``/clock``. The thread
starts with the first turn of the executor and owns the per-topic counters and the
writer's ``write`` until it is stopped: in ``before_shutdown`` (before the context goes
down: a thread waiting in a wait set while the context shuts down can crash the process),
in ``close`` or in ``destroy_node``; what is left is then taken by the caller. The
subscriptions' events (message lost, incompatible QoS or type) are read by the thread every
``_EVENT_POLL_S``.

Times, as rosbag2 (Jazzy) stamps them: log time = receive time, publish time = the
publisher's send time (DDS source timestamp). The receive time is the middleware's receive
time stamp (system clock) normally, and the sim time when the node runs with
``use_sim_time`` (``ros2 bag record --use-sim-time``): the time of the last ``/clock``
message the recorder took (``/clock`` is taken first of the messages waiting together), or
the node clock where ``/clock`` is not recorded. Under sim time, messages that arrive before
the first ``/clock`` are held and stamped with the first sim time seen, so that a bag's
times never jump from 0.

Drops are counted three ways and reported at close, in the periodic status line and in
``metadata.yaml`` ``custom_data``: messages the writer queue refused (``max_queue``, disk too
slow), messages DDS reported lost (message-lost event), and gaps in the publication sequence
numbers of topics with a single publisher.

In lockstep the graph does not wait for the recorder: messages a publisher sends before DDS
has matched it with the recorder (typically well under a second of wall time after the
publisher appears) are not recorded, as with any subscriber. To record a run from its first
tick, start it once the recorder has logged ``first message on TOPIC`` (one line per topic)
for every per-tick topic: /quad/joint_states, /quad/activation, /quad/motor_command.

SIGINT or SIGTERM closes the bag (summary, footer, final metadata). After ``kill -9`` the
file holds every chunk closed so far (``flush_period`` bounds the loss) and
``metadata.yaml`` the counts of the last rewrite; :mod:`g2p_learner.bag_reader` reads it,
and ``ros2 bag reindex`` (:mod:`g2p_learner.bag_reindex`) makes it whole for every reader.
Started again on the folder of such an unfinished bag, the recorder reindexes it, logs what
the bag holds, and refuses to record (exit status 1, the bag left complete and untouched
otherwise): a bag folder is written by one recorder run, as with ``ros2 bag record``, and a
new run needs another ``output``.
"""
from __future__ import annotations

import dataclasses
import re
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.event_handler import QoSSubscriptionEventType, UnsupportedEventTypeError
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_policy_name_from_kind
from rclpy.type_support import check_is_valid_msg_type

from g2p_common import qos
from g2p_common.executor import SlicedEventsExecutor
from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_learner import bag_format, bag_reindex, msg_defs
from g2p_learner.bag_reader import BagError
from g2p_learner.bag_writer import COMPRESSIONS, BagWriteError, BagWriter, WriterConfig

GRAPH_TOPICS = (
    "/quad/joint_states", "/quad/tendon_state", "/quad/activation", "/quad/motor_command",
    "/trajectory/cycle", "/g2p/desired", "/g2p/trial_result", "/clock",
)
DEFAULT_TOPICS = (*GRAPH_TOPICS, "/parameter_events")
"""The graph's topics (docs/interfaces.md), plus /parameter_events (run-time plant changes, for the report)."""

_PARAMETER_EVENTS_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                   durability=DurabilityPolicy.VOLATILE)
GRAPH_TOPIC_QOS: dict[str, tuple[str, QoSProfile]] = {
    "/quad/joint_states": ("sensor_msgs/msg/JointState", qos.CONTROL),
    "/quad/tendon_state": ("g2p_msgs/msg/TendonState", qos.CONTROL),
    "/quad/activation": ("g2p_msgs/msg/Activation", qos.CONTROL),
    "/quad/motor_command": ("g2p_msgs/msg/MotorCommand", qos.CONTROL),
    "/trajectory/cycle": ("trajectory_msgs/msg/JointTrajectory", qos.LATCHED),
    "/g2p/desired": ("g2p_msgs/msg/QuadKinematics", qos.CONTROL),
    "/g2p/trial_result": ("g2p_msgs/msg/TrialResult", qos.EVENTS),
    "/clock": ("rosgraph_msgs/msg/Clock", qos.CONTROL),
    "/parameter_events": ("rcl_interfaces/msg/ParameterEvent", _PARAMETER_EVENTS_QOS),
}
"""Type and QoS of the topics the recorder subscribes to at start (as docs/interfaces.md gives them)."""

_WAIT_NS = 100_000_000
"""Longest wait of the take thread (ns): it checks the context and polls the events at least this often."""
_EVENT_POLL_S = 0.1
"""Wall time between two reads of the subscriptions' events by the take thread (s)."""
_EVENT_TYPES = (
    ("message_lost", QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST),
    ("incompatible_qos", QoSSubscriptionEventType.RCL_SUBSCRIPTION_REQUESTED_INCOMPATIBLE_QOS),
    ("incompatible_type", QoSSubscriptionEventType.RCL_SUBSCRIPTION_INCOMPATIBLE_TYPE),
)
"""The subscription events read, as rclpy's subscriptions read them by default (plus message lost)."""


@dataclass(frozen=True)
class RecorderConfig:
    """Parameters of the recorder (all fixed at start)."""

    output: str = field(default="", metadata={"doc": "bag folder to create (must not exist); empty: "
                                              "rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory"})
    topics: tuple[str, ...] = field(default=DEFAULT_TOPICS, metadata={"doc": "topics to record"})
    all_topics: bool = field(default=False, metadata={"doc": "record every topic of the graph"})
    regex: str = field(default="", metadata={"doc": "also record topics whose name matches this regex"})
    exclude_regex: str = field(default="", metadata={"doc": "never record topics whose name matches this"})
    storage: str = field(default="mcap", metadata={"doc": "storage format (only mcap)"})
    compression: str = field(default="zstd", metadata={"doc": "MCAP chunk compression: zstd, lz4 or none"})
    chunk_size: int = field(default=786_432, metadata={"doc": "bytes of messages per chunk"})
    flush_period: float = field(default=1.0, metadata={"doc": "s (wall) after which a chunk is written "
                                                       "however small; bounds what kill -9 loses"})
    queue_depth: int = field(default=10_000, metadata={"doc": "history depth of each subscription (messages)"})
    max_queue: int = field(default=100_000, metadata={"doc": "messages waiting for the disk before drops"})
    discovery_period: float = field(default=0.1, metadata={"doc": "s between polls of the graph for topics"})
    status_period: float = field(default=10.0, metadata={"doc": "s between status lines in the log (0: none)"})


def validate_recorder_config(cfg: RecorderConfig) -> None:
    """Raises ValueError with the reason for a bad setting."""
    if cfg.storage != "mcap":
        raise ValueError(f"storage {cfg.storage!r} is not supported here: only mcap")
    if cfg.compression not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {cfg.compression!r}")
    if not (cfg.topics or cfg.all_topics or cfg.regex):
        raise ValueError("nothing to record: give topics, all_topics:=true or a regex")
    for name in ("regex", "exclude_regex"):
        try:
            re.compile(getattr(cfg, name))
        except re.error as exc:
            raise ValueError(f"{name} {getattr(cfg, name)!r} is not a valid regular expression: {exc}") from None
    for t in cfg.topics:
        if not t.startswith("/") or " " in t:
            raise ValueError(f"topic {t!r} must be an absolute topic name such as /quad/joint_states")
    if not 1 <= cfg.queue_depth <= 100_000:
        raise ValueError(f"queue_depth must be in [1, 100000], got {cfg.queue_depth}")
    if not 0.01 <= cfg.discovery_period <= 10:
        raise ValueError(f"discovery_period must be in [0.01, 10] s, got {cfg.discovery_period}")
    if cfg.status_period < 0:
        raise ValueError(f"status_period must be >= 0 s, got {cfg.status_period}")
    writer_config(cfg).check()


def writer_config(cfg: RecorderConfig) -> WriterConfig:
    return WriterConfig(chunk_size_bytes=cfg.chunk_size, flush_period_s=cfg.flush_period,
                        compression=cfg.compression, max_queue=cfg.max_queue)


def default_output(now: float | None = None) -> str:
    """rosbag2's default bag name, ``rosbag2_YYYY_MM_DD-HH_MM_SS``."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S", time.localtime(now))


def offered_qos(profile: QoSProfile) -> dict[str, Any]:
    """A publisher's QoS profile (as the graph reports it) as rosbag2 metadata."""
    return bag_format.qos_dict(
        history=int(profile.history), depth=int(profile.depth), reliability=int(profile.reliability),
        durability=int(profile.durability), deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds, liveliness=int(profile.liveliness),
        liveliness_lease_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def _clock_first(topics) -> list:
    """The topics with /clock first: its time stamps the messages taken with it under sim time."""
    return sorted(topics, key=lambda t: t.name != "/clock")

def clock_message_ns(data: bytes) -> int:
    """The time (ns) in a serialized ``rosgraph_msgs/msg/Clock`` (CDR: a 4-byte header, then sec, nanosec)."""
    sec, nanosec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


@dataclass
class _Topic:
    """A recorded topic: its subscription and its loss counters."""

    name: str
    type_name: str
    cls: Any
    qos: QoSProfile
    sub: Any = None          # the rcl subscription (not on the executor: the take thread takes it)
    events: list = field(default_factory=list)  # (kind, rcl event handle)
    registered: bool = False
    single_publisher: bool = True
    last_seq: int = 0
    seq_gaps: int = 0
    dds_lost: int = 0
    received: int = 0


class RecorderNode(Node):
    """Subscribe to the selected topics as they appear and write them to a bag.

    Args:
        parameter_overrides: parameters given in code (``ros2 bag record`` uses this).
        topics: if given, the topics to record instead of the ``topics`` parameter (may be
            empty, which a ROS string-array parameter cannot be).

    Raises:
        ValueError: on bad parameters or an output folder that exists (nothing is touched).
    """

    def __init__(self, parameter_overrides: list[Parameter] | None = None,
                 topics: list[str] | None = None) -> None:
        super().__init__("recorder", parameter_overrides=parameter_overrides or [])
        self._params = ParamBinder(self, RecorderConfig(), validate_recorder_config)
        cfg = self._params.config
        if topics is not None:
            cfg = dataclasses.replace(cfg, topics=tuple(topics))
            validate_recorder_config(cfg)
        self.config = cfg
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._regex = re.compile(cfg.regex) if cfg.regex else None
        self._exclude = re.compile(cfg.exclude_regex) if cfg.exclude_regex else None
        output = Path(cfg.output or default_output()).expanduser()
        if output.is_dir() and bag_reindex.needs_reindex(output):
            self._reindex_and_refuse(output)
        try:
            self.writer = BagWriter(output, writer_config(cfg), custom_data={
                "g2p_recorder_time": "sim" if self._sim_time else "receive"})
        except BagWriteError as exc:
            raise ValueError(str(exc)) from None
        self._topics: dict[str, _Topic] = {}
        self._refused: set[str] = set()     # topics not recorded, already warned about
        self._pending: list[tuple[str, bytes, int]] = []  # received before the first /clock
        self._sim_clock_ns = 0  # under sim time: the last /clock taken (0: none yet, the node clock then)
        self._clock = self.get_clock()
        self._closed = False
        self._start_wall = time.monotonic()
        self._last_status = (self._start_wall, 0)
        self._status_timer = None
        # The take thread (see the module docstring): it takes the topics of ``_taking``, a list
        # the executor's thread appends to under ``_taking_lock`` before triggering ``_wake``.
        self._taking: list[_Topic] = []
        self._taking_lock = threading.Lock()
        self._taking_changed = True
        self._wake = _rclpy.GuardCondition(self.context.handle)
        self._stop_taking = threading.Event()
        self._take_thread: threading.Thread | None = None
        # Wall-clock timers: under sim time the node clock stands still until /clock comes.
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        for name in cfg.topics:
            if name in GRAPH_TOPIC_QOS and self._wanted(name):
                self._subscribe_graph_topic(name)
        self._discovery = self.create_timer(cfg.discovery_period, self._discover, clock=steady)
        # The take thread starts with the executor's first turn: a node that never spins (or
        # whose start is interrupted) never leaves a thread waiting in a wait set.
        self._starter = self.create_timer(0.0, self._start_taking, clock=steady)
        if cfg.status_period > 0:
            self._status_timer = self.create_timer(cfg.status_period, self._log_status, clock=steady)
        what = "all topics" if cfg.all_topics else ", ".join(cfg.topics) + (f" + /{cfg.regex}/" if cfg.regex else "")
        self.get_logger().info(f"recording {what} to {output} ({'sim' if self._sim_time else 'receive'} time)")

    def _reindex_and_refuse(self, output: Path) -> None:
        """Make the unfinished bag in ``output`` whole, then refuse to record into it."""
        try:
            report = bag_reindex.reindex(output)
        except BagError as exc:
            raise ValueError(f"output folder {output} holds a bag that was not closed, and reindexing it failed: "
                             f"{exc}; nothing was recorded: choose another output") from None
        for line in report.text().splitlines():
            self.get_logger().warning(f"reindex {output}: {line}")
        raise ValueError(
            f"output folder {output} held a bag that was not closed (its recorder was killed?): reindexed it "
            f"({report.message_count} messages, readable by rosbag2, rosbags and mcap now); nothing was recorded: "
            f"choose another output to record")

    # ------------------------------------------------------------------ discovery
    def _wanted(self, name: str) -> bool:
        cfg = self.config
        if self._exclude is not None and self._exclude.search(name):
            return False
        return cfg.all_topics or name in cfg.topics or bool(self._regex and self._regex.search(name))

    def _discover(self) -> None:
        if self._closed:
            return
        for name, types in self.get_topic_names_and_types():
            known = self._topics.get(name)
            if known is not None:
                known.single_publisher = self.count_publishers(name) <= 1
                if known.type_name not in types and name not in self._refused:
                    self._refused.add(name)
                    self.get_logger().warning(f"{name} is published as {', '.join(types)}; recording it as "
                                              f"{known.type_name} (its type in docs/interfaces.md) only")
                continue
            if name in self._refused or not self._wanted(name):
                continue
            if len(types) != 1:
                self._refuse(name, f"it has several types ({', '.join(types)}); record it with one type only")
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # only subscribers so far: wait for a publisher (for its QoS)
            self._subscribe(name, types[0], publishers)

    def _refuse(self, name: str, why: str) -> None:
        self._refused.add(name)
        self.get_logger().warning(f"not recording {name}: {why}")

    def _subscribe(self, name: str, type_name: str, publishers: list) -> None:
        """Subscribe to a discovered topic with its publishers' reliability and durability."""
        profiles = [p.qos_profile for p in publishers]
        reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
        latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
        self._create(name, type_name, reliable, latched, publishers)

    def _subscribe_graph_topic(self, name: str) -> None:
        """Subscribe at start to one of the graph's topics, with its type and QoS (docs/interfaces.md).

        The graph's nodes do the same, so the recorder is matched with a publisher as early
        as they are, and records from the first tick even in lockstep (where the graph does
        not wait for the recorder).
        """
        type_name, profile = GRAPH_TOPIC_QOS[name]
        self._create(name, type_name, profile.reliability == ReliabilityPolicy.RELIABLE,
                     profile.durability == DurabilityPolicy.TRANSIENT_LOCAL, None)

    def _create(self, name: str, type_name: str, reliable: bool, latched: bool, publishers: list | None) -> None:
        try:
            cls = msg_defs.import_message_type(type_name)
            msg_defs.message_definition(type_name)
        except msg_defs.UnknownTypeError as exc:
            self._refuse(name, f"unknown message type: {exc}")
            return
        profile = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.config.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        topic = _Topic(name=name, type_name=type_name, cls=cls, qos=profile)
        if publishers is not None:
            self._register(topic, publishers)
        # A subscription of this node that its executor does not know: the take thread takes it.
        check_is_valid_msg_type(cls)
        with self.handle:
            topic.sub = _rclpy.Subscription(self.handle, cls, name, profile.get_c_qos_profile())
        for kind, event_type in _EVENT_TYPES:
            try:
                topic.events.append((kind, _rclpy.EventHandle(topic.sub, event_type)))
            except UnsupportedEventTypeError:
                pass  # a middleware without this event: record without it
        self._topics[name] = topic
        with self._taking_lock:
            self._taking.append(topic)
            self._taking_changed = True
        self._wake.trigger_guard_condition()
        self.get_logger().info(f"subscribed to {name} [{type_name}] "
                               f"({'reliable' if reliable else 'best effort'}{', latched' if latched else ''})")

    def _register(self, topic: _Topic, publishers: list | None = None) -> None:
        """Declare the topic to the bag, with the QoS its publishers offer (looked up if not given)."""
        if publishers is None:
            publishers = self.get_publishers_info_by_topic(topic.name)
        profiles = [offered_qos(p.qos_profile) for p in publishers] or [offered_qos(topic.qos)]
        hashes = {str(p.topic_type_hash) for p in publishers} - {"INVALID"}
        self.writer.add_topic(topic.name, topic.type_name, profiles, type_hash=hashes.pop() if len(hashes) == 1 else "")
        topic.single_publisher = len(publishers) <= 1
        topic.registered = True

    # ------------------------------------------------------------------ messages
    def _record(self, topic: _Topic, data: bytes, info: dict) -> None:
        if not topic.registered:
            self._register(topic)  # a graph topic's first message: its publishers are known now
        topic.received += 1
        if topic.received == 1:
            # Scripts may wait for this line before starting a run (see the module docstring).
            self.get_logger().info(f"first message on {topic.name}")
        seq = info.get("publication_sequence_number", 0)
        if seq:
            if topic.single_publisher and topic.last_seq and seq > topic.last_seq + 1:
                topic.seq_gaps += seq - topic.last_seq - 1
            topic.last_seq = seq
        publish_ns = info.get("source_timestamp", 0)
        if self._sim_time:
            if topic.name == "/clock":
                self._sim_clock_ns = clock_message_ns(data)
            log_ns = self._sim_clock_ns or self._clock.now().nanoseconds
            if log_ns == 0:
                self._pending.append((topic.name, data, publish_ns))
                return
            if self._pending:
                self._flush_pending(log_ns)
        else:
            log_ns = info.get("received_timestamp", 0) or time.time_ns()
        self.writer.write(topic.name, data, log_ns, publish_ns)

    def _flush_pending(self, log_ns: int) -> None:
        for name, data, publish_ns in self._pending:
            self.writer.write(name, data, log_ns, publish_ns)
        self._pending.clear()

    def _take_all(self, topic: _Topic) -> None:
        sub = topic.sub
        while True:
            got = sub.take_message(topic.cls, True)
            if got is None:
                return
            self._record(topic, got[0], got[1])

    def _drain(self) -> None:
        """Take every message already waiting on any subscription (the caller owns taking: no take thread runs)."""
        for topic in _clock_first(self._topics.values()):
            if topic.sub is not None:
                self._take_all(topic)
        self._read_events()

    def _read_events(self, topics: list[_Topic] | None = None) -> None:
        """Read the subscriptions' events: count lost messages, warn of incompatible publishers."""
        for topic in list(self._topics.values()) if topics is None else topics:
            for kind, handle in topic.events:
                status = handle.take_event()
                if status is None or not status.total_count_change:
                    continue
                if kind == "message_lost":
                    topic.dds_lost += int(status.total_count_change)
                elif kind == "incompatible_qos":
                    self.get_logger().warning(
                        f"New publisher discovered on topic '{topic.name}', offering incompatible QoS. No messages "
                        f"will be received from it. Last incompatible policy: "
                        f"{qos_policy_name_from_kind(status.last_policy_kind)}")
                else:
                    self.get_logger().warning(
                        f"Incompatible type on topic '{topic.name}', no messages will be sent to it.")

    # ------------------------------------------------------------------ take thread
    def _start_taking(self) -> None:
        self._starter.cancel()
        if self._take_thread is None and not self._closed:
            self._take_thread = threading.Thread(target=self._take_loop, name="recorder-take")
            self._take_thread.start()

    def _take_loop(self) -> None:
        """Wait on the subscriptions and take what is ready, until stopped (the take thread)."""
        context = self.context
        wait_set = None
        taking: list[_Topic] = []
        by_pointer: dict[int, _Topic] = {}
        next_events = time.monotonic() + _EVENT_POLL_S
        try:
            while not self._stop_taking.is_set() and context.ok():
                if self._taking_changed:
                    with self._taking_lock:
                        # /clock first: under sim time its message stamps those taken in the same turn.
                        taking = _clock_first(self._taking)
                        self._taking_changed = False
                    wait_set = _rclpy.WaitSet(len(taking), 1, 0, 0, 0, 0, context.handle)
                    by_pointer = {t.sub.pointer: t for t in taking}
                wait_set.clear_entities()
                for topic in taking:
                    wait_set.add_subscription(topic.sub)
                wait_set.add_guard_condition(self._wake)
                wait_set.wait(_WAIT_NS)
                if self._stop_taking.is_set():
                    break
                for pointer in wait_set.get_ready_entities("subscription"):
                    self._take_all(by_pointer[pointer])
                now = time.monotonic()
                if now >= next_events:
                    next_events = now + _EVENT_POLL_S
                    self._read_events(taking)
        except Exception as exc:
            if context.ok() and not self._stop_taking.is_set():
                self.get_logger().error(f"the take thread stopped: {type(exc).__name__}: {exc}; "
                                        f"messages are no longer recorded")

    def _stop_take_thread(self) -> None:
        """Stop and join the take thread; the calling thread owns taking from then on."""
        self._stop_taking.set()
        thread = self._take_thread
        if thread is not None and thread is not threading.current_thread():
            self._wake.trigger_guard_condition()
            thread.join()

    def before_shutdown(self) -> None:
        """Stop the take thread while the context is up, and take what is still waiting."""
        self._stop_take_thread()
        try:
            self._drain()
        except Exception as exc:  # close() takes again and reports what was recorded
            self.get_logger().warning(f"taking the last messages before shutdown failed: {type(exc).__name__}: {exc}")

    # ------------------------------------------------------------------ reporting
    def counters(self) -> dict[str, int]:
        """Messages received, written, and lost by cause, over all topics.

        ``lost`` is what the queue dropped plus what never arrived; the middleware's
        message-lost events and the sequence gaps see the same transport losses, so per topic
        the larger of the two counts.
        """
        queue_dropped = self.writer.dropped
        transport = sum(max(t.dds_lost, t.seq_gaps) for t in self._topics.values())
        return {
            "received": sum(t.received for t in self._topics.values()),
            "written": self.writer.written,
            "queue_dropped": queue_dropped,
            "dds_lost": sum(t.dds_lost for t in self._topics.values()),
            "sequence_gaps": sum(t.seq_gaps for t in self._topics.values()),
            "lost": queue_dropped + transport,
        }

    def _log_status(self) -> None:
        c = self.counters()
        now = time.monotonic()
        t0, n0 = self._last_status
        rate = (c["received"] - n0) / max(now - t0, 1e-9)
        self._last_status = (now, c["received"])
        self._publish_counters(c)
        lost = c["lost"]
        line = (f"{c['received']} messages on {len(self._topics)} topics ({rate:.0f}/s), {c['written']} in the file, "
                f"{lost} lost")
        if lost:
            self.get_logger().warning(line + f" (queue {c['queue_dropped']}, DDS {c['dds_lost']}, "
                                      f"sequence gaps {c['sequence_gaps']})")
        else:
            self.get_logger().info(line)

    def _publish_counters(self, c: dict[str, int]) -> None:
        for key in ("received", "queue_dropped", "dds_lost", "sequence_gaps", "lost"):
            self.writer.set_custom_data(f"g2p_recorder_{key}", str(c[key]))

    def close(self) -> None:
        """Take what is waiting, write it, close the bag; log what was recorded and lost."""
        if self._closed:
            return
        self._closed = True
        self._stop_take_thread()
        try:
            self._drain()
        except Exception as exc:  # the context may be shut down already (signal): nothing more to take
            self.get_logger().debug(f"final drain skipped: {exc}")
        if self._pending:
            self._flush_pending(0)
        c = self.counters()
        self._publish_counters(c)
        summary = self.writer.close()
        never = [t for t in self.config.topics if t not in self._topics and t not in self._refused]
        lost = c["lost"]
        text = (f"bag {summary.folder} closed: {summary.message_count} messages on {len(summary.per_topic)} topics, "
                f"{summary.bytes / 1e6:.2f} MB, {summary.chunks} chunks; lost {lost} (queue {c['queue_dropped']}, "
                f"DDS {c['dds_lost']}, sequence gaps {c['sequence_gaps']})")
        if never and not self.config.all_topics:
            text += f"; never published: {', '.join(never)}"
        if summary.error:
            text += f"; WRITE ERROR: {summary.error}"
        if self.context.ok():
            log = self.get_logger()
            (log.error if summary.error else log.warning if lost else log.info)(text)
        else:
            # Shut down by a signal: rosout is gone, say it on stderr.
            print(f"[{'ERROR' if summary.error else 'WARN' if lost else 'INFO'}] [recorder]: {text}",
                  file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        """Stop the take thread and destroy the subscriptions it took from, then the node."""
        self._stop_take_thread()
        for topic in self._topics.values():
            for _, handle in topic.events:
                handle.destroy_when_not_in_use()
            topic.events = []
            if topic.sub is not None:
                topic.sub.destroy_when_not_in_use()
                topic.sub = None
        self._wake.destroy_when_not_in_use()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    # No subscription of the recorder's is on its executor but the TimeSource's /clock: the
    # events executor dispatches it and the timers with less Python per wake-up.
    return run_node(RecorderNode, args, executor_factory=SlicedEventsExecutor)


if __name__ == "__main__":
    raise SystemExit(main())

