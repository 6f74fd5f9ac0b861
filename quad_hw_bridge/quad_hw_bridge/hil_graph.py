"""The hardware-in-the-loop graph as process command lines, and the link figures it reports.

One place that says how the full G2P curriculum runs against ``daq_server`` (sim backend,
the plant paced by the wall clock) through ``hw_bridge``, so the end-to-end test and
``bench/bench_hw_curriculum.py`` start the same graph:

    daq_server(sim) <-ZeroMQ-> hw_bridge <-DDS-> learner, tension_controller, trajectory_generator

Every ROS node runs on wall time (``use_sim_time:=false``): there is no ``/clock`` on a real
robot and ``hw_bridge`` refuses sim time. ``daq_server`` runs standalone (``--no-ros``), as on
a DAQ computer without ROS. No rclpy here.
"""
from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

#: DAQ-side counters (keys of hw_bridge's ``/diagnostics`` status) that only ever grow.
LINK_COUNTERS = ("frames_received", "frames_lost", "frames_old", "frames_rejected", "unmatched_commands",
                 "daq_cmd_applied", "daq_cmd_lost", "daq_watchdog_trips", "daq_missed_deadlines", "daq_overruns",
                 "link_downs", "reconnects")
#: Figures of hw_bridge's ``/diagnostics`` status that describe the recent window, not a sum.
LINK_FIGURES = ("rtt_median_us", "rtt_p99_us", "loop_latency_median_us", "loop_latency_p99_us")
DIAG_NAME = "hw_bridge: DAQ link"


@dataclass(frozen=True)
class HilGraph:
    """The five processes of a hardware-in-the-loop run with the simulated plant.

    Args:
        repo: the repository root (its ``config/`` holds the nodes' parameter files).
        state_endpoint, command_endpoint: loopback addresses the DAQ side binds
            (``quad_hw_bridge.loopback.free_tcp_endpoint`` gives free ones).
        seed: seed of the simulated plant and of the learner.
        daq_settings: extra ``NAME=VALUE`` settings of daq_server (e.g. ``latency=0.001``).
        learner_params, task_params: extra ``NAME:=VALUE`` ROS parameters.
        checkpoint_dir: the learner's checkpoint folder ('' = none).
        python: the interpreter that runs the nodes.
        frozen_gc: run the learner and the tension controller through
            :mod:`quad_hw_bridge.frozen_gc` (start-up objects out of the collector's reach:
            measured, the learner's longest gc pause 202 ms -> 62 ms).
    """

    repo: Path
    state_endpoint: str
    command_endpoint: str
    seed: int = 0
    daq_settings: tuple[str, ...] = ()
    learner_params: tuple[str, ...] = ()
    task_params: tuple[str, ...] = ()
    checkpoint_dir: str = ""
    python: str = field(default=sys.executable)
    frozen_gc: bool = True

    def _ros(self, module: str, config: str, params: Sequence[str], frozen: bool = False) -> list[str]:
        wrap = ["-m", "quad_hw_bridge.frozen_gc"] if frozen and self.frozen_gc else []
        args = [self.python, *(wrap or ["-m"]), module, "--ros-args",
                "--params-file", str(Path(self.repo) / "config" / config), "-p", "use_sim_time:=false"]
        for p in params:
            args += ["-p", p]
        return args

    def commands(self) -> list[tuple[str, list[str]]]:
        """(name, argv) of each process, in start order: the DAQ side first, the learner last."""
        endpoints = (f"state_endpoint:={self.state_endpoint}", f"command_endpoint:={self.command_endpoint}")
        daq = [self.python, "-m", "quad_hw_bridge.daq_server_node", "--no-ros", "--backend", "sim",
               "--params-file", str(Path(self.repo) / "config" / "daq_sim.yaml"),
               "--set", f"state_endpoint={self.state_endpoint}", "--set", f"command_endpoint={self.command_endpoint}",
               "--set", f"seed={self.seed}"]
        for s in self.daq_settings:
            daq += ["--set", s]
        learner = [f"seed:={self.seed}", *self.learner_params]
        if self.checkpoint_dir:
            learner.append(f"checkpoint_dir:={self.checkpoint_dir}")
        return [
            ("daq_server", daq),
            ("hw_bridge", self._ros("quad_hw_bridge.hw_bridge_node", "hw_bridge.yaml", endpoints)),
            ("tension_controller", self._ros("quad_hw_bridge.tension_controller_node", "tension_controller.yaml", (),
                                             frozen=True)),
            ("trajectory_generator", self._ros("trajectory_gen.trajectory_node", "trajectory_generator.yaml",
                                               self.task_params)),
            ("learner", self._ros("g2p_learner.learner_node", "learner.yaml", learner, frozen=True)),
        ]


def link_delta(before: Mapping[str, str], after: Mapping[str, str]) -> dict[str, int]:
    """Growth of each counter of :data:`LINK_COUNTERS` between two ``/diagnostics`` snapshots.

    Args:
        before, after: key -> value of hw_bridge's status (as published: strings).

    Returns:
        counter name -> increase (counters missing from either snapshot are left out).
        Within one DAQ session the counters only grow; across a DAQ restart the DAQ-side ones
        start over, and the increase is then counted from zero.
    """
    out: dict[str, int] = {}
    for key in LINK_COUNTERS:
        if key in before and key in after:
            a, b = int(before[key]), int(after[key])
            out[key] = b - a if b >= a else b
    return out


def format_link(before: Mapping[str, str], after: Mapping[str, str]) -> str:
    """One-paragraph summary of the link over a run: counter growth and the latest latencies."""
    d = link_delta(before, after)
    received = d.get("frames_received", 0)
    lost = d.get("frames_lost", 0)
    lines = [
        f"frames received {received}, lost {lost} ({lost / max(1, received + lost):.4%}), "
        f"old {d.get('frames_old', 0)}, rejected {d.get('frames_rejected', 0)}; "
        f"commands applied by the DAQ {d.get('daq_cmd_applied', 0)}, lost {d.get('daq_cmd_lost', 0)}, "
        f"unmatched stamps {d.get('unmatched_commands', 0)}",
        f"DAQ missed deadlines {d.get('daq_missed_deadlines', 0)} "
        f"({d.get('daq_missed_deadlines', 0) / max(1, received):.2%} of ticks), overruns {d.get('daq_overruns', 0)}, "
        f"watchdog trips {d.get('daq_watchdog_trips', 0)}, link downs {d.get('link_downs', 0)}, "
        f"reconnects {d.get('reconnects', 0)}",
        "last window: " + ", ".join(f"{k} {after.get(k, 'n/a')}" for k in LINK_FIGURES),
    ]
    return "\n".join(lines)
