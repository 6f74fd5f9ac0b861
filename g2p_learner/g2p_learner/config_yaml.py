"""Write the learner's parameter file (config/learner.yaml) from the settings' defaults.

    python -m g2p_learner.config_yaml > config/learner.yaml

A test checks that the committed file and the defaults agree, so the file never drifts.
"""
from __future__ import annotations

import dataclasses
import sys

from g2p_learner.learner_node import LearnerNodeConfig

HEADER = """\
# learner: G2P babbling, per-leg inverse maps and refinement trials (g2p_learner).
# Use with:  ros2 run g2p_learner learner --ros-args --params-file config/learner.yaml -p use_sim_time:=true
# Written by `python -m g2p_learner.config_yaml` from the defaults (what worked best in the
# measurements of g2p_learner/README.md); settings marked (run time) may be changed with
# ros2 param set /learner NAME VALUE and apply from the next babbling run or trial.
"""


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)


def render() -> str:
    cfg = LearnerNodeConfig()
    lines = [HEADER + "learner:", "  ros__parameters:"]
    for f in dataclasses.fields(cfg):
        doc = f.metadata.get("doc", "")
        if f.metadata.get("dynamic"):
            doc += " (run time)"
        lines.append(f"    {f.name}: {_value(getattr(cfg, f.name))}  # {doc}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())
