"""``ros2 action list | info | send_goal`` with the arguments and output of the Jazzy ros2cli.

- ``list [-t] [-c]``: one action per line, ``/name [type]`` with ``-t``, or the count.
- ``info ACTION [-t] [-c]``: ``Action: /name``, ``Action clients: N`` and ``Action servers: N``,
  each followed by the nodes (``    /node [type]`` with ``-t``); polls until a node serving or
  using the action is discovered (bounded by ``--spin-time``).
- ``send_goal ACTION TYPE [GOAL] [-f/--feedback]``: fills the goal from YAML (errors are
  ``Failed to populate field: ...`` before anything is sent), prints ``Waiting for an action
  server to become available...``, ``Sending goal:`` and the goal, then ``Goal accepted with
  ID: <hex>`` (or ``Goal was rejected.``), each feedback as ``Feedback:`` and YAML with
  ``--feedback``, and at the end ``Result:``, the result and ``Goal finished with status:
  SUCCEEDED`` (or ``ABORTED``, ``CANCELED``). Ctrl-C or SIGTERM while the goal runs cancels
  it (``Canceling goal...``, ``Goal canceled.``), as ros2cli does.

Unlike ros2cli, ``send_goal`` exits with status 1 when the goal is rejected or finishes with
any status other than SUCCEEDED, so a script notices; a server that disappears while the goal
runs, or an action of another type under that name, ends the command with an error instead
of a wait forever.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from g2p_common.ros2cli.errors import CliError
from g2p_common.ros2cli.fill import build_message
from g2p_common.ros2cli.graph import CliNode, add_node_arguments, join_name, print_line, print_listing
from g2p_common.ros2cli.interfaces import load_action, type_name
from g2p_common.ros2cli.to_yaml import message_to_yaml

# A server gone from the graph this long while our goal runs is taken as dead.
SERVER_GONE_S = 3.0
# Only servers of another type seen this long: the goal would never be answered.
TYPE_MISMATCH_S = 2.0
# Waiting for the answer to a cancel request after Ctrl-C.
CANCEL_TIMEOUT_S = 10.0

# action_msgs/msg/GoalStatus values, as ros2cli names them.
STATUS_NAMES = {0: "UNKNOWN", 1: "ACCEPTED", 2: "EXECUTING", 3: "CANCELING", 4: "SUCCEEDED", 5: "CANCELED",
                6: "ABORTED"}
STATUS_SUCCEEDED = 4
STATUS_CANCEL_TAKEN = (3, 5)  # CANCELING, CANCELED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2 action", description="Various action related sub-commands")
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)

    p = verbs.add_parser("list", help="Output a list of action names")
    add_node_arguments(p)
    p.add_argument("-t", "--show-types", action="store_true", help="Additionally show the action type")
    p.add_argument("-c", "--count-actions", action="store_true",
                   help="Only display the number of actions discovered")

    p = verbs.add_parser("info", help="Print information about an action")
    add_node_arguments(p)
    p.add_argument("action_name", help="Name of the ROS action to get info (e.g. '/fibonacci')")
    p.add_argument("-t", "--show-types", action="store_true", help="Additionally show the action type")
    p.add_argument("-c", "--count", action="store_true",
                   help="Only display the number of action clients and action servers")

    p = verbs.add_parser("send_goal", help="Send an action goal")
    p.add_argument("action_name", help="Name of the ROS action (e.g. '/fibonacci')")
    p.add_argument("action_type", help="Type of the ROS action (e.g. 'example_interfaces/action/Fibonacci')")
    p.add_argument("goal", nargs="?", default="{}", help="Goal request values in YAML format (e.g. '{order: 10}')")
    p.add_argument("-f", "--feedback", action="store_true", help="Echo feedback messages for the goal")
    p.add_argument("-s", "--use-sim-time", action="store_true",
                   help="Enable ROS simulation time (for 'now' stamps in the goal)")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.verb == "list":
        return _list(args)
    if args.verb == "info":
        return _info(args)
    return _send_goal(args)


def _actions(cli: CliNode) -> list[tuple[str, list[str]]]:
    from rclpy.action.graph import get_action_names_and_types

    assert cli.node is not None
    return sorted((n, list(t)) for n, t in get_action_names_and_types(cli.node))


def _list(args: argparse.Namespace) -> int:
    with CliNode("action_list", use_sim_time=args.use_sim_time) as cli:
        cli.spin_for_discovery(args.spin_time)
        actions = _actions(cli)
    print_listing(actions, count_only=args.count_actions, show_types=args.show_types)
    return 0


def _clients_and_servers(cli: CliNode, action: str) -> tuple[list[tuple[str, list[str]]], list[tuple[str, list[str]]]]:
    from rclpy.action.graph import (
        get_action_client_names_and_types_by_node,
        get_action_server_names_and_types_by_node,
    )

    assert cli.node is not None
    clients, servers = [], []
    for name, ns in cli.node.get_node_names_and_namespaces():
        if name == cli.name:
            continue
        full = join_name(ns, name)
        for found, types in get_action_client_names_and_types_by_node(cli.node, name, ns):
            if found == action:
                clients.append((full, list(types)))
        for found, types in get_action_server_names_and_types_by_node(cli.node, name, ns):
            if found == action:
                servers.append((full, list(types)))
    return sorted(clients), sorted(servers)


def _info(args: argparse.Namespace) -> int:
    with CliNode("action_info", use_sim_time=args.use_sim_time) as cli:
        action = cli.expand(args.action_name)
        # The action's name is known before the nodes that serve it (node info comes separately).
        cli.spin_until(lambda: any(_clients_and_servers(cli, action)), args.spin_time)
        clients, servers = _clients_and_servers(cli, action)
    print_line(f"Action: {args.action_name}")
    for label, entries in (("Action clients", clients), ("Action servers", servers)):
        print_line(f"{label}: {len(entries)}")
        if args.count:
            continue
        for node_name, types in entries:
            print_line(f"    {node_name} [{', '.join(types)}]" if args.show_types else f"    {node_name}")
    return 0


def _spin_until_done(cli: CliNode, client: Any, action: str, future: Any, what: str) -> Any:
    """Spin until ``future`` is done; fail if the action server leaves the graph meanwhile."""
    gone_since: float | None = None
    while not future.done():
        cli.spin_once()
        if client.server_is_ready():
            gone_since = None
        elif gone_since is None:
            gone_since = time.monotonic()
        elif time.monotonic() - gone_since > SERVER_GONE_S:
            raise CliError(f"The action server of {action} went away {what} "
                           "(did the node exit? see its log)")
    exc = future.exception()
    if exc is not None:
        raise CliError(f"Exception {what}: {exc!r}")
    return future.result()


def _wait_for_server(cli: CliNode, client: Any, wanted: str, action: str) -> None:
    mismatch_since: float | None = None
    while not client.wait_for_server(timeout_sec=0.2):
        others = [t for n, ts in _actions(cli) if n == action for t in ts if t != wanted]
        if not others:
            mismatch_since = None
        elif mismatch_since is None:
            mismatch_since = time.monotonic()
        elif time.monotonic() - mismatch_since > TYPE_MISMATCH_S:
            raise CliError(f"The action {action} is of type {', '.join(others)}, not {wanted}: "
                           "send the goal with that type")


def _send_goal(args: argparse.Namespace) -> int:
    from rclpy.action import ActionClient

    action_type = load_action(args.action_type)
    goal, stampers, notes = build_message(action_type.Goal, args.goal)
    for note in notes:
        print(note, flush=True, file=sys.stderr)
    wanted = type_name(action_type)
    purpose = "send_goal_" + wanted.replace("/", "_")

    cancelling = []

    def on_feedback(msg: Any) -> None:
        if not cancelling:  # after Ctrl-C only the cancel's own lines
            print_line(f"Feedback:\n    {message_to_yaml(msg.feedback)}")

    with CliNode(purpose, use_sim_time=args.use_sim_time) as cli:
        assert cli.node is not None
        client = ActionClient(cli.node, action_type, args.action_name)
        action = cli.expand(args.action_name)
        goal_handle = None
        try:
            print_line("Waiting for an action server to become available...")
            _wait_for_server(cli, client, wanted, action)
            if stampers:
                clock = cli.node.get_clock()
                if args.use_sim_time:
                    cli.spin_until(lambda: clock.now().nanoseconds > 0, 5.0)
                for set_stamp in stampers:
                    set_stamp(clock.now().to_msg())
            print_line(f"Sending goal:\n     {message_to_yaml(goal)}")
            future = client.send_goal_async(goal, feedback_callback=on_feedback if args.feedback else None)
            handle = _spin_until_done(cli, client, action, future, "while sending the goal")
            if handle is None or not handle.accepted:
                print_line("Goal was rejected.")
                return 1
            goal_handle = handle
            print_line(f"Goal accepted with ID: {bytes(handle.goal_id.uuid).hex()}\n")
            result = _spin_until_done(cli, client, action, handle.get_result_async(), "while the goal ran")
            goal_handle = None
            print_line(f"Result:\n    {message_to_yaml(result.result)}")
            status = STATUS_NAMES.get(int(result.status), "UNKNOWN")
            print_line(f"Goal finished with status: {status}")
            return 0 if result.status == STATUS_SUCCEEDED else 1
        finally:
            if goal_handle is not None:
                cancelling.append(True)
                _cancel(cli, goal_handle)
            client.destroy()


def _cancel(cli: CliNode, goal_handle: Any) -> None:
    """Cancel a goal still under way (after Ctrl-C or SIGTERM), as ros2cli does on its way out.

    The server's answer to the cancel request can be lost when the server has not yet matched
    this client's reply reader (a client that cancels soon after it appeared, on a loaded
    machine); the goal's status, which the server publishes to all, then says whether the
    cancel was taken (CANCELING or CANCELED).
    """
    print_line("Canceling goal...")
    future = goal_handle.cancel_goal_async()
    cli.spin_until(lambda: future.done() or goal_handle.status in STATUS_CANCEL_TAKEN, CANCEL_TIMEOUT_S)
    if future.done():
        response = future.result()
        taken = response is not None and len(response.goals_canceling) > 0
    else:
        taken = goal_handle.status in STATUS_CANCEL_TAKEN
    if not taken:
        raise CliError("Failed to cancel goal")
    print_line("Goal canceled.")
