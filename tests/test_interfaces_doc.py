"""docs/interfaces.md against the running nodes: every topic, service, action and parameter it
lists is declared by the real nodes with the type it names, and every executable is installed.

The nodes run as in the experiment (sim_driver in lockstep, trajectory_generator,
tension_controller, learner, visualizer); the test asks the ROS graph what they declare.
"""
from __future__ import annotations

import re
import time

import pytest
from conftest import REPO
from learn_graph import DRIVER, LEARNER, PY, TENSION, TRAJ
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters
from rclpy.action import get_action_names_and_types
from rosnode import TestNode

pytestmark = pytest.mark.ros

DOC = REPO / "docs" / "interfaces.md"
NODES = {
    "sim_driver": DRIVER,
    "trajectory_generator": TRAJ,
    "tension_controller": TENSION,
    "learner": LEARNER,
    "visualizer": [PY, "-m", "g2p_learner.visualizer_node", "--ros-args", "-p", "use_sim_time:=true"],
}
# Nodes whose parameters the document lists but that this test does not start (real time or
# hardware): their tables are checked against the node's own parameter declarations instead.
NOT_STARTED = {"daq_server"}

TYPE_NAMES = {
    "bool": ParameterType.PARAMETER_BOOL,
    "integer": ParameterType.PARAMETER_INTEGER,
    "double": ParameterType.PARAMETER_DOUBLE,
    "string": ParameterType.PARAMETER_STRING,
    "bool_array": ParameterType.PARAMETER_BOOL_ARRAY,
    "integer_array": ParameterType.PARAMETER_INTEGER_ARRAY,
    "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "string_array": ParameterType.PARAMETER_STRING_ARRAY,
}


def _section(text: str, heading: str) -> str:
    """The text under a markdown heading, up to the next heading of the same or a higher level."""
    level = len(heading) - len(heading.lstrip("#"))
    m = re.search(rf"^{re.escape(heading)}\s*$", text, re.M)
    assert m, f"{DOC.name} has no section {heading!r}"
    rest = text[m.end():]
    end = re.search(rf"^#{{1,{level}}} ", rest, re.M)
    return rest[: end.start()] if end else rest


def _rows(section: str) -> list[list[str]]:
    """The cells of a markdown table's body rows, backticks stripped."""
    rows = []
    for line in section.splitlines():
        if not line.startswith("|") or set(line) <= set("|-: "):
            continue
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        rows.append(cells)
    return rows[1:]  # the header row


def _doc() -> str:
    return DOC.read_text()


def documented(heading: str) -> dict[str, str]:
    """{name: type} of a table whose first two columns are the name and its type."""
    return {row[0]: row[1] for row in _rows(_section(_doc(), heading))}


def documented_parameters() -> dict[str, dict[str, str]]:
    text = _section(_doc(), "## Parameters that outside scripts set")
    out = {}
    for m in re.finditer(r"^### `([a-z_]+)`\s*$", text, re.M):
        out[m.group(1)] = {row[0]: row[1] for row in _rows(_section(text, m.group(0)))}
    return out


def test_document_tables_are_well_formed():
    for heading in ("## Topics", "## Services", "## Actions"):
        table = documented(heading)
        assert table, f"{heading} lists nothing"
        for name, type_name in table.items():
            assert name.startswith("/"), f"{heading}: {name!r} is not an absolute name"
            assert re.fullmatch(r"[a-z_0-9]+/(msg|srv|action)/[A-Za-z0-9]+", type_name), (heading, name, type_name)
    params = documented_parameters()
    assert {"sim_driver", "trajectory_generator", "learner", "daq_server"} <= set(params)
    for node, table in params.items():
        for name, type_name in table.items():
            assert type_name in TYPE_NAMES, f"{node}.{name}: unknown type {type_name!r}"


def test_executables_are_installed():
    rows = _rows(_section(_doc(), "## Executables (`ros2 run PACKAGE EXECUTABLE`)"))
    assert rows
    for package, exe, _ in rows:
        path = REPO / "install" / package / "lib" / package / exe
        assert path.exists(), f"ros2 run {package} {exe}: {path} is not installed"


def test_non_started_nodes_declare_documented_parameters():
    from quad_hw_bridge.daq_config import DaqServerConfig

    fields = set(DaqServerConfig.__dataclass_fields__)
    for name in documented_parameters()["daq_server"]:
        assert name in fields, f"daq_server does not declare {name!r}"


def _describe(tn: TestNode, node: str, names: list[str]) -> dict[str, int]:
    req = DescribeParameters.Request(names=names)
    resp = tn.call(DescribeParameters, f"/{node}/describe_parameters", req, timeout_s=30)
    return {d.name: d.type for d in resp.descriptors}


def test_running_nodes_match_the_document(procs):
    for name, cmd in NODES.items():
        procs.start(cmd, name=name)
    topics = documented("## Topics")
    services = documented("## Services")
    actions = documented("## Actions")
    with TestNode("interfaces_probe") as tn:
        def graph_has_everything():
            have_topics = dict(tn.node.get_topic_names_and_types())
            have_services = dict(tn.node.get_service_names_and_types())
            have_actions = dict(get_action_names_and_types(tn.node))
            return (all(t in have_topics for t in topics) and all(s in have_services for s in services)
                    and all(a in have_actions for a in actions))

        deadline = time.monotonic() + 90
        while not graph_has_everything() and time.monotonic() < deadline:
            time.sleep(0.5)
        have_topics = dict(tn.node.get_topic_names_and_types())
        have_services = dict(tn.node.get_service_names_and_types())
        have_actions = dict(get_action_names_and_types(tn.node))
        for table, have, kind in ((topics, have_topics, "topic"), (services, have_services, "service"),
                                  (actions, have_actions, "action")):
            for name, type_name in table.items():
                assert name in have, f"documented {kind} {name} is not on the graph"
                assert type_name in have[name], f"{kind} {name} has types {have[name]}, the document says {type_name}"
        for node, table in documented_parameters().items():
            if node in NOT_STARTED:
                continue
            assert node in NODES, f"the document lists parameters of {node}, which this test does not start"
            got = _describe(tn, node, list(table))
            for name, type_name in table.items():
                assert got.get(name, ParameterType.PARAMETER_NOT_SET) == TYPE_NAMES[type_name], (
                    f"{node}.{name}: declared type {got.get(name)}, the document says {type_name}")
