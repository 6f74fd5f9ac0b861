"""The real trajectory_generator node over DDS: latched cycle, republish on change, refusals."""
from __future__ import annotations

import sys
import time

import numpy as np
import pytest
from conftest import REPO, wait_for
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rosnode import TestNode
from trajectory_msgs.msg import JointTrajectory

from g2p_common.cycle import CycleSampler
from g2p_common.names import JOINT_NAMES
from g2p_common.qos import LATCHED
from trajectory_gen.tasks import make_task

pytestmark = pytest.mark.ros

NODE = [sys.executable, "-m", "trajectory_gen.trajectory_node", "--ros-args"]
CONFIG = str(REPO / "config" / "trajectory_generator.yaml")


def set_params(tn: TestNode, **values) -> list:
    req = SetParameters.Request()
    req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    return tn.call(SetParameters, "/trajectory_generator/set_parameters", req, timeout_s=20).results


def test_latched_cycle_reaches_a_late_joiner_and_matches_the_task(procs):
    procs.start([*NODE, "--params-file", CONFIG], name="trajectory_generator")
    with TestNode("probe_a") as tn:
        wait_for(lambda: tn.node.count_publishers("/trajectory/cycle") > 0, 30, "the cycle publisher")
    time.sleep(1.0)  # the first probe has gone: a new subscriber must still get the cycle
    with TestNode("probe_b") as tn:
        got = tn.collect("/trajectory/cycle", JointTrajectory, 1, 20, LATCHED)
    assert got, "no latched cycle received"
    msg = got[0]
    assert list(msg.joint_names) == list(JOINT_NAMES)
    assert msg.header.frame_id == "trot"
    assert len(msg.points) == 360
    last = msg.points[-1].time_from_start
    assert last.sec + last.nanosec * 1e-9 < 3.6
    sampler = CycleSampler.from_msg(msg)
    task = make_task("trot")
    t = np.linspace(0.0, 7.2, 997)
    for got_a, want in zip(sampler.sample(t), task.sample(t), strict=True):
        assert np.abs(got_a - want).max() < 1e-6


def test_parameter_change_republishes_and_bad_change_is_refused(procs):
    procs.start(NODE, name="trajectory_generator")
    with TestNode("probe") as tn:
        cycles: list = []
        tn.node.create_subscription(JointTrajectory, "/trajectory/cycle", cycles.append, LATCHED)
        wait_for(lambda: cycles, 30, "the first cycle")
        features = [1.0, 0.8, 1.2, 0.9, 1.1, 0.7, 1.0, 1.3, 0.6, 1.0]
        results = set_params(tn, task="orbit", features=features, period=2.0)
        assert all(r.successful for r in results), [r.reason for r in results]
        wait_for(lambda: len(cycles) >= 2, 20, "the republished cycle")
        msg = cycles[-1]
        assert msg.header.frame_id == "orbit"
        sampler = CycleSampler.from_msg(msg)
        assert sampler.period_s == pytest.approx(2.0, abs=1e-6)
        task = make_task("orbit", period_s=2.0, features=features)
        t = np.linspace(0.0, 2.0, 301)
        assert np.abs(sampler.sample(t)[0] - task.sample(t)[0]).max() < 1e-6

        n_before = len(cycles)
        results = set_params(tn, amplitude=[1.2, 0.5])
        assert not results[0].successful
        assert "hip" in results[0].reason and "range" in results[0].reason
        results = set_params(tn, task="gallop")
        assert not results[0].successful and "unknown task" in results[0].reason
        time.sleep(1.0)
        assert len(cycles) == n_before, "a refused change must not republish"


def test_start_with_a_task_outside_the_joint_ranges_exits_with_the_reason(procs):
    proc = procs.start([*NODE, "-p", "offset:=[0.0, 0.1]"], name="trajectory_generator")
    proc.wait(60)
    assert proc.returncode == 2
    out = procs.output(proc)
    assert "knee" in out and "range" in out
