"""``ros2 param get NODE NAME`` and ``ros2 param set NODE NAME VALUE``, as the Jazzy ros2cli.

``get`` prints ``<Type> value is: <value>`` (``Double value is: 1.0``; arrays:
``Double values are: array('d', [1.0, 2.0])``), or only the value with ``--hide-type``.
``set`` guesses the type from VALUE as YAML (``1`` is an integer, ``1.0`` a double,
``[1.0, 0.5]`` a double array) and prints ``Set parameter successful`` or, on stderr,
``Setting parameter failed: <the node's reason>`` (read-only parameter, wrong type, a value
the node's validator refused). Unlike ros2cli, a refused ``set`` exits with status 1, so a
script notices. Both wait up to ``--timeout`` seconds for the node to be discovered.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters

from g2p_common.ros2cli.errors import CliError
from g2p_common.ros2cli.graph import DISCOVERY_TIMEOUT_S, CliNode, absolute_node_name

SERVICE_TIMEOUT_S = 5.0

_LABELS = {
    ParameterType.PARAMETER_BOOL: ("Boolean value is:", "bool_value"),
    ParameterType.PARAMETER_INTEGER: ("Integer value is:", "integer_value"),
    ParameterType.PARAMETER_DOUBLE: ("Double value is:", "double_value"),
    ParameterType.PARAMETER_STRING: ("String value is:", "string_value"),
    ParameterType.PARAMETER_BYTE_ARRAY: ("Byte values are:", "byte_array_value"),
    ParameterType.PARAMETER_BOOL_ARRAY: ("Boolean values are:", "bool_array_value"),
    ParameterType.PARAMETER_INTEGER_ARRAY: ("Integer values are:", "integer_array_value"),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ("Double values are:", "double_array_value"),
    ParameterType.PARAMETER_STRING_ARRAY: ("String values are:", "string_array_value"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2 param", description="Various param related sub-commands")
    verbs = parser.add_subparsers(dest="verb", metavar="Commands", required=True)
    for verb, text in (("get", "Get parameter"), ("set", "Set parameter")):
        p = verbs.add_parser(verb, help=text)
        p.add_argument("node_name", help="Name of the ROS node")
        p.add_argument("parameter_name", help="Name of the parameter")
        if verb == "set":
            p.add_argument("value", help="Value of the parameter")
        else:
            p.add_argument("--hide-type", action="store_true", help="Hide the type information")
        p.add_argument("--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well")
        p.add_argument("--timeout", metavar="N", type=float, default=DISCOVERY_TIMEOUT_S,
                       help=f"Wait for N seconds until node becomes available (default {DISCOVERY_TIMEOUT_S:g} sec)")
        p.add_argument("-s", "--use-sim-time", action="store_true", help="Enable ROS simulation time")
        p.add_argument("--spin-time", type=float, default=None, help="Accepted for compatibility; see --timeout")
        p.add_argument("--no-daemon", action="store_true", help="Accepted for compatibility (no daemon here)")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    node_name = absolute_node_name(args.node_name)
    with CliNode(f"param_{args.verb}", use_sim_time=args.use_sim_time) as cli:
        found = cli.spin_until(lambda: node_name in cli.node_names(include_hidden=args.include_hidden_nodes),
                               args.timeout)
        if not found:
            raise CliError("Node not found")
        if args.verb == "get":
            return _get(cli, node_name, args)
        return _set(cli, node_name, args)


def _call(cli: CliNode, srv_type: Any, name: str, request: Any) -> Any:
    assert cli.node is not None
    client = cli.node.create_client(srv_type, name)
    if not cli.spin_until(client.service_is_ready, SERVICE_TIMEOUT_S):
        raise CliError("Wait for service timed out")
    future = client.call_async(request)
    if not cli.spin_until(future.done, SERVICE_TIMEOUT_S):
        raise CliError(f"Exception while calling service of node '{name.rsplit('/', 1)[0]}': no answer within "
                       f"{SERVICE_TIMEOUT_S:g} s")
    if future.exception() is not None:
        raise CliError(f"Exception while calling service of node '{name.rsplit('/', 1)[0]}': {future.exception()}")
    return future.result()


def _get(cli: CliNode, node_name: str, args: argparse.Namespace) -> int:
    response = _call(cli, GetParameters, f"{node_name}/get_parameters",
                     GetParameters.Request(names=[args.parameter_name]))
    if not response.values:
        raise CliError("Parameter not set")
    value = response.values[0]
    if value.type == ParameterType.PARAMETER_NOT_SET:
        print("None" if args.hide_type else "Parameter not set.", flush=True)
        return 0
    if value.type not in _LABELS:
        raise CliError(f"Unknown parameter type '{value.type}'")
    label, attr = _LABELS[value.type]
    shown = getattr(value, attr)
    print(shown if args.hide_type else f"{label} {shown}", flush=True)
    return 0


def _parameter_value(text: str) -> Any:
    try:
        from rclpy.parameter import get_parameter_value
    except ImportError:  # older rclpy: ros2param had it
        from ros2param.api import get_parameter_value  # type: ignore[import-not-found]
    return get_parameter_value(string_value=text)


def _set(cli: CliNode, node_name: str, args: argparse.Namespace) -> int:
    param = ParameterMsg(name=args.parameter_name, value=_parameter_value(args.value))
    response = _call(cli, SetParameters, f"{node_name}/set_parameters", SetParameters.Request(parameters=[param]))
    if len(response.results) != 1:
        raise CliError(f"Unexpected answer from {node_name}: {len(response.results)} results for one parameter")
    result = response.results[0]
    if result.successful:
        print("Set parameter successful" + (f": {result.reason}" if result.reason else ""), flush=True)
        return 0
    print("Setting parameter failed" + (f": {result.reason}" if result.reason else ""), file=sys.stderr)
    return 1
