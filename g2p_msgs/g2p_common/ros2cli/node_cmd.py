"""``ros2 node list [-a] [-c]`` with the output of the Jazzy ros2cli: sorted full node names."""
from __future__ import annotations

import argparse
import sys

from g2p_common.ros2cli.graph import CliNode, add_node_arguments


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2 node", description="Various node related sub-commands")
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)
    p = verbs.add_parser("list", help="Output a list of available nodes")
    add_node_arguments(p)
    p.add_argument("-a", "--all", action="store_true", help="Display all nodes even hidden ones")
    p.add_argument("-c", "--count-nodes", action="store_true", help="Only display the number of nodes discovered")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    with CliNode("node_list", use_sim_time=args.use_sim_time) as cli:
        cli.spin_for_discovery(args.spin_time)
        names = sorted(cli.node_names(include_hidden=args.all))
    if args.count_nodes:
        print(len(names), flush=True)
        return 0
    if len(set(names)) != len(names):
        print("WARNING: Be aware that there are nodes in the graph that share an exact name, which can have "
              "unintended side effects.", file=sys.stderr)
    for name in names:
        print(name)
    sys.stdout.flush()
    return 0
