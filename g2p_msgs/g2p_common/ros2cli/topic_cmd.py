"""``ros2 topic list | echo | pub | hz`` with the arguments and output of the Jazzy ros2cli.

- ``list [-t] [-c] [-a]``: one topic per line, ``/name [type]`` with ``-t``.
- ``echo TOPIC [TYPE] [--once] [--timeout S] [--field F] ...``: each message as a YAML document
  followed by ``---``. The QoS asks for reliable / transient-local delivery only when every
  publisher offers it, so latched topics (``/trajectory/cycle``) and best-effort streams both
  work. Without TYPE, waits (at most ``--spin-time``, default 5 s) for the topic to be discovered.
- ``pub TOPIC TYPE [YAML] [-r RATE | --once | -t TIMES] [-w N] ...``: prints
  ``publisher: beginning loop`` then ``publishing #N: <message>``; ``--once`` and ``--times``
  first wait for one matching subscription, as ros2cli does. ``header: auto`` and ``stamp: now``
  are stamped from the node's clock (simulation time with ``-s``).
- ``hz TOPIC [--window N] [--wall-time] [-s]``: prints an ``average rate:`` block once per second
  of the clock until interrupted (simulation time with ``-s``, else wall time).
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from rclpy.clock import Clock, ClockType

from g2p_common.ros2cli.errors import CliError
from g2p_common.ros2cli.fill import build_message
from g2p_common.ros2cli.graph import (
    DISCOVERY_TIMEOUT_S,
    CliNode,
    add_node_arguments,
    add_qos_arguments,
    apply_qos_overrides,
    preset,
    print_line,
    print_listing,
    qos_overridden,
    subscription_qos,
)
from g2p_common.ros2cli.interfaces import load_message
from g2p_common.ros2cli.rates import DEFAULT_WINDOW_SIZE, RateMeter
from g2p_common.ros2cli.to_yaml import DEFAULT_TRUNCATE_LENGTH, message_to_yaml


def _positive_float(text: str) -> float:
    value = float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError("value must be positive")
    return value


def _nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError("value must be a non-negative integer")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError("value must be a positive integer")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2 topic", description="Various topic related sub-commands")
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)

    p = verbs.add_parser("list", help="Output a list of available topics")
    add_node_arguments(p)
    p.add_argument("-t", "--show-types", action="store_true", help="Additionally show the topic type")
    p.add_argument("-c", "--count-topics", "--count", action="store_true",
                   help="Only display the number of topics discovered")
    p.add_argument("--include-hidden-topics", "-a", "--all", action="store_true",
                   help="Consider hidden topics as well")

    p = verbs.add_parser("echo", help="Output messages from a topic")
    add_node_arguments(p, spin_time_s=DISCOVERY_TIMEOUT_S)
    p.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument("message_type", nargs="?", help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    add_qos_arguments(p, "subscribe", "sensor_data")
    p.add_argument("--field", default=None, help="Echo a selected field of a message ('.' for sub-fields)")
    p.add_argument("--full-length", "-f", action="store_true",
                   help="Output all elements for arrays, bytes, and strings (no truncation)")
    p.add_argument("--truncate-length", "-l", type=_nonnegative_int, default=DEFAULT_TRUNCATE_LENGTH,
                   help=f"The length to truncate arrays, bytes, and strings to (default: {DEFAULT_TRUNCATE_LENGTH})")
    p.add_argument("--no-arr", action="store_true", help="Don't print array fields of messages")
    p.add_argument("--no-str", action="store_true", help="Don't print string fields of messages")
    p.add_argument("--flow-style", action="store_true", help="Print collections in the flow style")
    p.add_argument("--once", action="store_true", help="Print the first message received and then exit.")
    p.add_argument("--timeout", metavar="N", type=_positive_float, default=None,
                   help="Set a timeout in seconds for waiting")

    p = verbs.add_parser("pub", help="Publish a message to a topic")
    add_node_arguments(p, spin_time_s=0.5)
    p.add_argument("topic_name", help="Name of the ROS topic to publish to (e.g. '/chatter')")
    p.add_argument("message_type", help="Type of the ROS message (e.g. 'std_msgs/String')")
    p.add_argument("values", nargs="?", default="{}",
                   help="Values to fill the message with in YAML format (e.g. 'data: Hello World')")
    p.add_argument("-r", "--rate", metavar="N", type=_positive_float, default=1.0,
                   help="Publishing rate in Hz (default: 1)")
    p.add_argument("-p", "--print", metavar="N", type=int, default=1,
                   help="Only print every N-th published message (default: 1)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("-1", "--once", action="store_true", help="Publish one message and exit")
    group.add_argument("-t", "--times", type=_nonnegative_int, default=0,
                       help="Publish this number of times and then exit")
    p.add_argument("-w", "--wait-matching-subscriptions", type=_nonnegative_int, default=None,
                   help='Wait until finding the specified number of matching subscriptions. '
                        'Defaults to 1 when using "-1"/"--once"/"--times", otherwise defaults to 0.')
    p.add_argument("--keep-alive", metavar="N", type=_positive_float, default=0.1,
                   help="Keep publishing node alive for N seconds after the last msg (default: 0.1)")
    p.add_argument("-n", "--node-name", help="Name of the created publishing node")
    add_qos_arguments(p, "publish", None, "reliable, transient local, depth 1")

    p = verbs.add_parser("hz", help="Print the average receiving rate to screen")
    add_node_arguments(p, spin_time_s=DISCOVERY_TIMEOUT_S)
    p.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument("--window", "-w", dest="window_size", type=_positive_int, default=DEFAULT_WINDOW_SIZE,
                   help=f"window size, in # of messages, for calculating rate (default: {DEFAULT_WINDOW_SIZE})")
    p.add_argument("--wall-time", dest="use_wtime", action="store_true",
                   help="calculates rate using wall time (helpful when clock is not published during simulation)")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return {"list": _list, "echo": _echo, "pub": _pub, "hz": _hz}[args.verb](args)


# --- list ----------------------------------------------------------------------------------


def _list(args: argparse.Namespace) -> int:
    with CliNode("topic_list", use_sim_time=args.use_sim_time) as cli:
        cli.spin_for_discovery(args.spin_time)
        topics = cli.topics(include_hidden=args.include_hidden_topics)
    print_listing(topics, count_only=args.count_topics, show_types=args.show_types)
    return 0


# --- echo ----------------------------------------------------------------------------------


def _echo(args: argparse.Namespace) -> int:
    msg_type = load_message(args.message_type) if args.message_type else None
    fields = None
    if args.field is not None:
        fields = [f for f in args.field.split(".") if f]
        if not fields:
            raise CliError(f"Invalid field value '{args.field}'")
    truncate = None if args.full_length else args.truncate_length

    with CliNode("echo", use_sim_time=args.use_sim_time) as cli:
        assert cli.node is not None
        topic = cli.expand(args.topic_name)
        # Wait for the publishers: they give the type (if not given) and the QoS to ask for.
        types = cli.spin_until(lambda: cli.topic_types(topic), args.spin_time) or []
        if msg_type is None:
            if not types:
                raise CliError(
                    "Could not determine the type for the passed topic "
                    f"(no publisher of {topic} discovered within {args.spin_time:g} s; "
                    "give the type, e.g. ros2 topic echo /topic pkg/msg/Type, to wait for one)"
                )
            if len(types) > 1:
                raise CliError(
                    f"Cannot echo topic '{topic}', as it contains more than one type: [{', '.join(types)}]"
                )
            msg_type = load_message(types[0])
        if qos_overridden(args):
            qos = apply_qos_overrides(preset(args.qos_profile), args)
        else:
            qos = subscription_qos(cli.node, topic, args.qos_profile)

        done = {"stop": False}

        def on_message(msg: Any) -> None:
            sub = msg
            if fields is not None:
                for f in fields:
                    try:
                        sub = getattr(sub, f)
                    except AttributeError:
                        raise CliError(f"Invalid field '{'.'.join(fields)}': {type(sub).__name__} has no "
                                       f"field '{f}'") from None
            if hasattr(sub, "get_fields_and_field_types"):
                print_line(message_to_yaml(sub, truncate_length=truncate, no_arr=args.no_arr, no_str=args.no_str,
                                     flow_style=args.flow_style), end="---\n")
            else:
                print_line(str(sub), end="\n---\n")
            if args.once:
                done["stop"] = True

        cli.node.create_subscription(msg_type, topic, on_message, qos)
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        while not done["stop"]:
            if deadline is not None and time.monotonic() >= deadline:
                break
            cli.spin_once()
    return 0


# --- pub -----------------------------------------------------------------------------------


def _pub(args: argparse.Namespace) -> int:
    msg_type = load_message(args.message_type)
    msg, stampers, notes = build_message(msg_type, args.values)
    for note in notes:
        print(note, file=sys.stderr)
    times = 1 if args.once else args.times
    wait_subs = args.wait_matching_subscriptions
    if wait_subs is None:
        wait_subs = int(times != 0)
    qos = preset(args.qos_profile) if args.qos_profile is not None else _default_pub_qos()
    qos = apply_qos_overrides(qos, args)

    with CliNode("pub", use_sim_time=args.use_sim_time, node_name=args.node_name) as cli:
        assert cli.node is not None
        node = cli.node
        pub = node.create_publisher(msg_type, args.topic_name, qos)
        last_note = None
        while pub.get_subscription_count() < wait_subs:
            now = time.monotonic()
            if last_note is None or now - last_note >= 1.0:
                print_line(f"Waiting for at least {wait_subs} matching subscription(s)...")
                last_note = now
            cli.spin_once()
        if stampers and args.use_sim_time:
            _wait_for_clock(cli)
        print_line("publisher: beginning loop")
        count = 0

        def publish_once() -> None:
            nonlocal count
            stamp = node.get_clock().now().to_msg()
            for set_stamp in stampers:
                set_stamp(stamp)
            count += 1
            if args.print and count % args.print == 0:
                print_line(f"publishing #{count}: {msg!r}\n")
            pub.publish(msg)

        publish_once()
        if times != 1:
            timer = node.create_timer(1.0 / args.rate, publish_once)
            while times == 0 or count < times:
                cli.spin_once()
            node.destroy_timer(timer)
        # Give the last message time to reach the wire before the node goes.
        cli.spin_for(args.keep_alive)
    return 0


def _default_pub_qos() -> Any:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    # What ros2cli's `topic pub` offers by default: reliable, transient local, depth 1.
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _wait_for_clock(cli: CliNode, timeout_s: float = DISCOVERY_TIMEOUT_S) -> None:
    assert cli.node is not None
    clock = cli.node.get_clock()
    if not cli.spin_until(lambda: clock.now().nanoseconds > 0, timeout_s):
        print(f"warning: no /clock received within {timeout_s:g} s; stamps are 0", file=sys.stderr)


# --- hz ------------------------------------------------------------------------------------


def _hz(args: argparse.Namespace) -> int:
    with CliNode("hz", use_sim_time=args.use_sim_time) as cli:
        assert cli.node is not None
        topic = cli.expand(args.topic_name)
        types = cli.spin_until(lambda: cli.topic_types(topic), args.spin_time)
        if not types:
            print_line(f"WARNING: topic [{topic}] does not appear to be published yet")
            types = cli.spin_until(lambda: cli.topic_types(topic), None)
        msg_type = load_message(types[0])
        clock = Clock(clock_type=ClockType.SYSTEM_TIME) if args.use_wtime else cli.node.get_clock()
        meter = RateMeter(args.window_size)

        def on_message(_raw: bytes) -> None:
            t_ns = clock.now().nanoseconds
            if t_ns == 0:
                return  # simulation time not received yet
            if meter.add(t_ns):
                print_line("time has reset, resetting counters")

        cli.node.create_subscription(msg_type, topic, on_message, subscription_qos(cli.node, topic), raw=True)
        while True:
            cli.spin_once()
            report = meter.report()
            if report is not None:
                print_line(report.format())
