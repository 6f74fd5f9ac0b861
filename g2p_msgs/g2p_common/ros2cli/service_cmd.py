"""``ros2 service list | call`` with the arguments and output of the Jazzy ros2cli.

- ``list [-t] [-c] [--include-hidden-services]``: one service per line, ``/name [type]`` with ``-t``.
- ``call SERVICE TYPE [YAML] [-r RATE]``: fills the request from YAML (errors are
  ``Failed to populate field: ...`` before anything is sent), prints
  ``waiting for service to become available...`` if it is not there yet and waits for it,
  then ``requester: making request: <request>`` and ``response:\\n<response>``; with ``-r``
  repeats at RATE Hz until interrupted. A server that disappears while a call is pending, or
  a service of another type under that name, ends the command with an error instead of a
  wait forever (ros2cli would wait).
"""
from __future__ import annotations

import argparse
import sys
import time

from g2p_common.ros2cli.errors import CliError
from g2p_common.ros2cli.fill import build_message
from g2p_common.ros2cli.graph import CliNode, add_node_arguments, print_line, print_listing
from g2p_common.ros2cli.interfaces import load_service, type_name

# A server gone from the graph this long while our call is pending is taken as dead.
SERVER_GONE_S = 3.0
# Only servers of another type seen this long: the call would never be answered.
TYPE_MISMATCH_S = 2.0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2 service", description="Various service related sub-commands")
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)

    p = verbs.add_parser("list", help="Output a list of available services")
    add_node_arguments(p)
    p.add_argument("-t", "--show-types", action="store_true", help="Additionally show the service type")
    p.add_argument("-c", "--count-services", action="store_true",
                   help="Only display the number of services discovered")
    p.add_argument("--include-hidden-services", action="store_true", help="Consider hidden services as well")

    p = verbs.add_parser("call", help="Call a service")
    p.add_argument("service_name", help="Name of the ROS service to call to (e.g. '/add_two_ints')")
    p.add_argument("service_type", help="Type of the ROS service (e.g. 'std_srvs/srv/Empty')")
    p.add_argument("values", nargs="?", default="{}",
                   help="Values to fill the service request with in YAML format (e.g. '{a: 1, b: 2}'), "
                        "otherwise the service request will be published with default values")
    p.add_argument("-r", "--rate", metavar="N", type=float, default=None,
                   help="Repeat the call at a specific rate in Hz")
    p.add_argument("-s", "--use-sim-time", action="store_true",
                   help="Enable ROS simulation time (for 'now' stamps in the request)")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return _list(args) if args.verb == "list" else _call(args)


def _list(args: argparse.Namespace) -> int:
    with CliNode("service_list", use_sim_time=args.use_sim_time) as cli:
        cli.spin_for_discovery(args.spin_time)
        services = cli.services(include_hidden=args.include_hidden_services)
    print_listing(services, count_only=args.count_services, show_types=args.show_types)
    return 0


def _call(args: argparse.Namespace) -> int:
    if args.rate is not None and args.rate <= 0:
        raise CliError("rate must be greater than zero")
    period_s = 1.0 / args.rate if args.rate else None
    srv = load_service(args.service_type)
    request, stampers, notes = build_message(srv.Request, args.values)
    for note in notes:
        print(note, file=sys.stderr)
    pkg, _, name = type_name(srv).partition("/srv/")

    with CliNode(f"requester_{pkg}_{name}", use_sim_time=args.use_sim_time) as cli:
        assert cli.node is not None
        client = cli.node.create_client(srv, args.service_name)
        if not client.service_is_ready():
            print_line("waiting for service to become available...")
            wanted = type_name(srv)
            mismatch_since: float | None = None
            while not client.wait_for_service(timeout_sec=0.2):
                # A server of another type never matches: say so instead of waiting forever.
                # (The graph lists clients too, ours among them, hence "other than ours".)
                others = [t for n, ts in cli.services(include_hidden=True) if n == client.srv_name
                          for t in ts if t != wanted]
                if not others:
                    mismatch_since = None
                elif mismatch_since is None:
                    mismatch_since = time.monotonic()
                elif time.monotonic() - mismatch_since > TYPE_MISMATCH_S:
                    raise CliError(f"The service {client.srv_name} is of type {', '.join(others)}, not "
                                   f"{wanted}: call it with that type")
        if stampers and args.use_sim_time:
            clock = cli.node.get_clock()
            cli.spin_until(lambda: clock.now().nanoseconds > 0, 5.0)
        while True:
            stamp = cli.node.get_clock().now().to_msg()
            for set_stamp in stampers:
                set_stamp(stamp)
            print_line(f"requester: making request: {request!r}\n")
            started = time.monotonic()
            future = client.call_async(request)
            gone_since: float | None = None
            while not future.done():
                cli.spin_once()
                if client.service_is_ready():
                    gone_since = None
                elif gone_since is None:
                    gone_since = time.monotonic()
                elif time.monotonic() - gone_since > SERVER_GONE_S:
                    raise CliError(
                        f"The server of {client.srv_name} went away before answering "
                        "(did the node exit? see its log)"
                    )
            exc = future.exception()
            if exc is not None:
                raise CliError(f"Exception while calling service: {exc!r}")
            print_line(f"response:\n{future.result()!r}\n")
            if period_s is None:
                return 0
            left = started + period_s - time.monotonic()
            if left > 0:
                cli.spin_for(left)
