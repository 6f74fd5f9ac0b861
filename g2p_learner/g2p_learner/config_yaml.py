"""Write the learner's parameter file (config/learner.yaml) from the settings' defaults.

    python -m g2p_learner.config_yaml > config/learner.yaml

The file sets the settings outside every group (``preset``, ``seed``, ...). The groups
(``maps``, ``feedback``, ...; g2p_learner.param_names) are listed commented out, with the
``default`` preset's values: a value in the file would override the preset, so that
``-p preset:=paper`` with this file gives the paper's G2P. A test checks that the committed
file and the defaults agree, so the file never drifts.
"""
from __future__ import annotations

import dataclasses
import sys

from g2p_learner.learner_node import LearnerNodeConfig
from g2p_learner.param_names import GROUP_DOCS, GROUPS, PARAM_NAMES

HEADER = """\
# learner: G2P babbling, per-leg inverse maps and refinement trials (g2p_learner).
# Use with:  ros2 run g2p_learner learner --ros-args --params-file config/learner.yaml -p use_sim_time:=true
# Written by `python -m g2p_learner.config_yaml` from the defaults (g2p_learner/README.md has
# every parameter); settings marked (run time) may be changed with
# ros2 param set /learner NAME VALUE and apply from the next babbling run or trial.
"""
GROUPS_NOTE = """\
    # The groups below hold the `default` preset's values, commented out: `preset` decides
    # them unless a value is given. To set one, uncomment it with its group's line, or pass
    # -p GROUP.NAME:=VALUE (e.g. -p maps.hidden:=12)."""


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)


def _doc(f: dataclasses.Field) -> str:
    doc = f.metadata.get("doc", "")
    return doc + " (run time)" if f.metadata.get("dynamic") else doc


def render() -> str:
    """The parameter file's text."""
    cfg = LearnerNodeConfig()
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    lines = [HEADER + "learner:", "  ros__parameters:"]
    for name, f in fields.items():
        if name not in PARAM_NAMES:
            lines.append(f"    {name}: {_value(getattr(cfg, name))}  # {_doc(f)}")
    lines.append(GROUPS_NOTE)
    for group, members in GROUPS.items():
        lines.append(f"    # {group}:  # {GROUP_DOCS[group]}")
        for name, short in members.items():
            lines.append(f"    #   {short}: {_value(getattr(cfg, name))}  # {_doc(fields[name])}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
