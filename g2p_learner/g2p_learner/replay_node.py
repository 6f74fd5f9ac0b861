"""``replay``: plays a bag back onto its topics with the original timing (parameters: docs/recording.md).

    ros2 run g2p_learner replay --ros-args -p bag:=runs/bag1 [-p rate:=2.0] [-p clock:=true]
        [-p topics:="[/quad/joint_states]"] [-p loop:=true] [-p delay:=1.0]

Plays bags written by the recorder and by rosbag2 (MCAP storage, folder or bare ``.mcap``),
including one whose recorder was killed (its files are read up to their last chunk; see
:mod:`g2p_learner.bag_reader`). Each message is published as recorded (serialized bytes, no
decoding) at its log time, scaled by ``rate``; topics are published with the reliability
and durability their publishers offered (latched topics stay latched). With ``clock`` the
node publishes ``rosgraph_msgs/Clock`` on ``/clock`` at ``clock_frequency`` Hz, carrying the
bag time (as ``ros2 bag play --clock``), and skips a ``/clock`` recorded in the bag.

The bag is read once before playing to check it: a truncated or corrupt bag, a missing
path, a topic of a type not installed here, a selection matching no topic: the node says why
and exits non-zero without publishing anything. When playing is done (without ``loop``) the
node waits (at most 5 s) until reliable subscribers have acknowledged every message, then
exits with status 0; if a bag turns out corrupt while playing, it stops with status 1.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from g2p_common.node_main import run_node
from g2p_common.params import ParamBinder
from g2p_common.timeutil import ns_to_stamp
from g2p_learner import msg_defs
from g2p_learner.bag_reader import Bag, BagError
from g2p_learner.playback import PlaybackClock, play_qos, select_topics

CLOCK_TOPIC = "/clock"
ACK_TIMEOUT_S = 5.0
"""Longest wait, when playing is done, for reliable subscribers to acknowledge every message."""


@dataclass(frozen=True)
class ReplayConfig:
    """Parameters of the replay (fixed at start), besides ``topics``.

    ``topics`` (string array, default: all) is declared by hand: rclpy cannot declare a
    statically typed string array with an empty default.
    """

    bag: str = field(default="", metadata={"doc": "bag folder (with metadata.yaml) or .mcap file"})
    rate: float = field(default=1.0, metadata={"doc": "playback speed factor"})
    clock: bool = field(default=False, metadata={"doc": "publish /clock with the bag time"})
    clock_frequency: float = field(default=40.0, metadata={"doc": "Hz of /clock when clock is on"})
    loop: bool = field(default=False, metadata={"doc": "play again from the start when done"})
    delay: float = field(default=0.0, metadata={"doc": "s to wait before playing (each loop)"})
    start_offset: float = field(default=0.0, metadata={"doc": "s of bag time to skip at the start"})
    wait_for_subscribers: bool = field(default=False, metadata={
        "doc": "before playing, wait until every played topic has a subscriber (at most wait_timeout)"})
    wait_timeout: float = field(default=10.0, metadata={"doc": "s, longest wait for subscribers"})


def validate_replay_config(cfg: ReplayConfig) -> None:
    """Raises ValueError with the reason for a bad setting."""
    if not cfg.bag:
        raise ValueError("no bag given: set the parameter bag to a bag folder or .mcap file")
    if not (cfg.rate > 0 and cfg.rate < 1e6):
        raise ValueError(f"rate must be > 0, got {cfg.rate}")
    if not 0.1 <= cfg.clock_frequency <= 10_000:
        raise ValueError(f"clock_frequency must be in [0.1, 10000] Hz, got {cfg.clock_frequency}")
    if cfg.delay < 0:
        raise ValueError(f"delay must be >= 0 s, got {cfg.delay}")
    if not 0 < cfg.wait_timeout <= 3600:
        raise ValueError(f"wait_timeout must be in (0, 3600] s, got {cfg.wait_timeout}")
    if cfg.start_offset < 0:
        raise ValueError(f"start_offset must be >= 0 s, got {cfg.start_offset}")


def _qos(profiles: list[dict]) -> QoSProfile:
    q = play_qos(profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=q.depth,
        reliability=ReliabilityPolicy.RELIABLE if q.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if q.durability == "transient_local"
        else DurabilityPolicy.VOLATILE)


class ReplayNode(Node):
    """Publish a bag's messages with their recorded timing.

    Args:
        parameter_overrides: parameters given in code (``ros2 bag play`` uses this).

    Raises:
        ValueError: on bad parameters or a bag that cannot be played (the message says why).
    """

    def __init__(self, parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__("replay", parameter_overrides=parameter_overrides or [])
        self._params = ParamBinder(self, ReplayConfig(), validate_replay_config)
        cfg = self.config = self._params.config
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            description="topics to play (not set: all)", read_only=True))
        try:
            wanted = [str(t) for t in self.get_parameter("topics").value or ()]
        except ParameterUninitializedException:
            wanted = []
        if self.get_parameter("use_sim_time").value:
            raise ValueError("the replay runs on wall time: start it without use_sim_time "
                             "(it publishes /clock itself with clock:=true)")
        try:
            self.bag = Bag(cfg.bag)
            check = self.bag.check()
        except BagError as exc:
            raise ValueError(str(exc)) from None
        for w in check.warnings:
            self.get_logger().warning(w)
        meta = check.metadata
        available = [t.name for t in meta.topics if t.message_count > 0]
        topics, missing = select_topics(available, wanted)
        if missing:
            self.get_logger().warning(f"not in the bag (or without messages): {', '.join(missing)}")
        if cfg.clock and CLOCK_TOPIC in topics:
            topics.remove(CLOCK_TOPIC)
            self.get_logger().warning("the bag holds /clock; with clock:=true the replay publishes its own "
                                      "/clock from the bag time and does not play the recorded one")
        if not topics:
            raise ValueError(f"nothing to play from {cfg.bag}: "
                             + (f"none of {wanted} is in the bag" if wanted else "the bag holds no "
                                "messages") + f" (its topics: {', '.join(available) or 'none'})")
        unknown = []
        self._players: dict[str, Any] = {}
        classes = {}
        for name in topics:
            info = meta.topic(name)
            try:
                classes[name] = (msg_defs.import_message_type(info.type), info)
            except msg_defs.UnknownTypeError as exc:
                unknown.append(f"{name} ({exc})")
        if unknown:
            raise ValueError("cannot play topics of message types not installed here: " + "; ".join(unknown)
                             + ". Leave them out with the topics parameter (--topics), or source the workspace "
                               "that builds those types")
        for name, (cls, info) in classes.items():
            self._players[name] = self.create_publisher(cls, name, _qos(info.offered_qos_profiles))
        self.topics = topics
        self._start_ns = meta.starting_time_ns + round(cfg.start_offset * 1e9)
        self._end_ns = meta.starting_time_ns + meta.duration_ns
        self._expected = sum(meta.topic(t).message_count for t in topics)
        self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10) if cfg.clock else None
        self._play_clock: PlaybackClock | None = None
        self._clock_lock = threading.Lock()
        if self._clock_pub is not None:
            self.create_timer(1.0 / cfg.clock_frequency, self._publish_clock)
        self.played = 0
        self.exit_status = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, name="replay", daemon=True)
        # Start playing once the executor spins (playing may end, and shut down, at once).
        self._starter = self.create_timer(0.001, self._start)
        self.get_logger().info(f"playing {self._expected} messages on {len(topics)} topics from {cfg.bag} "
                               f"at rate {cfg.rate:g}{' with /clock' if cfg.clock else ''}"
                               f"{' in a loop' if cfg.loop else ''}")

    # ------------------------------------------------------------------ playing
    def _start(self) -> None:
        self._starter.cancel()
        if not self._thread.is_alive() and not self._stop.is_set():
            self._thread.start()

    def _sleep_until(self, wall_s: float) -> bool:
        """Sleep until a monotonic time; False if asked to stop meanwhile."""
        while True:
            left = wall_s - time.monotonic()
            if left <= 0:
                return not self._stop.is_set()
            if self._stop.wait(min(left, 0.1)):
                return False

    def _wait_for_subscribers(self) -> bool:
        """Wait for a subscriber on every played topic, at most wait_timeout; False if stopped."""
        deadline = time.monotonic() + self.config.wait_timeout
        while not self._stop.is_set():
            lonely = [t for t, p in self._players.items() if p.get_subscription_count() == 0]
            if not lonely:
                return True
            if time.monotonic() > deadline:
                self.get_logger().warning(f"no subscriber after {self.config.wait_timeout:g} s on "
                                          f"{', '.join(lonely)}; playing anyway")
                return True
            self._stop.wait(0.05)
        return False

    def _play(self) -> None:
        cfg = self.config
        try:
            if cfg.wait_for_subscribers and not self._wait_for_subscribers():
                return
            while not self._stop.is_set():
                if cfg.delay > 0 and not self._sleep_until(time.monotonic() + cfg.delay):
                    return
                clock = PlaybackClock(self._start_ns, time.monotonic(), cfg.rate, self._end_ns)
                self._play_clock = clock
                self._publish_clock()
                for msg in self.bag.messages(self.topics):
                    if msg.log_time_ns < self._start_ns:
                        continue
                    if not self._sleep_until(clock.due_wall_s(msg.log_time_ns)):
                        return
                    self._players[msg.topic].publish(msg.data)
                    self.played += 1
                if not cfg.loop:
                    break
            unacked = self._wait_for_acks(ACK_TIMEOUT_S)
            if unacked:
                self.get_logger().warning(f"{', '.join(unacked)}: not every subscriber acknowledged every message "
                                          f"within {ACK_TIMEOUT_S:g} s")
            self.get_logger().info(f"done: played {self.played} messages")
        except BagError as exc:
            self.exit_status = 1
            self.get_logger().error(f"stopped after {self.played} messages: {exc}")
        except Exception as exc:  # a publish after shutdown (Ctrl-C while playing) ends playing quietly
            if self.context.ok():
                self.exit_status = 1
                self.get_logger().error(f"stopped after {self.played} messages: {type(exc).__name__}: {exc}")
        finally:
            if not self._stop.is_set() and self.context.ok():
                # Done: end the process (run_node's spin returns when the context shuts down).
                self.context.try_shutdown()

    def _wait_for_acks(self, timeout_s: float) -> list[str]:
        """Before exiting, let reliable subscribers acknowledge what was sent; the topics that did not."""
        deadline = time.monotonic() + timeout_s
        late = []
        for name, pub in self._players.items():
            left = max(0.0, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                late.append(name)
        return late

    def _publish_clock(self) -> None:
        clock = self._play_clock
        if self._clock_pub is None or not self.context.ok():
            return
        with self._clock_lock:  # the timer and the player thread publish; keep /clock in order
            now_ns = clock.bag_time_ns(time.monotonic()) if clock is not None else self._start_ns
            try:
                self._clock_pub.publish(Clock(clock=ns_to_stamp(now_ns)))
            except Exception:  # the context went down between the check and the publish
                pass

    def close(self) -> None:
        """Stop playing."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)


def main(args: list[str] | None = None) -> int:
    nodes: list[ReplayNode] = []

    def make() -> ReplayNode:
        nodes.append(ReplayNode())
        return nodes[-1]

    status = run_node(make, args)
    return status or (nodes[0].exit_status if nodes else 0)


if __name__ == "__main__":
    raise SystemExit(main())
