"""One learning job at a time over the real graph: a second caller is refused at once, a caller
that is killed stops its job (which keeps what it learned), and the learner stops cleanly on
SIGINT and SIGTERM while a job runs."""
from __future__ import annotations

import math
import os
import re
import signal
import threading
import time

import pytest
from conftest import wait_for
from learn_graph import PY, UNCLEAN, ActionProbe, data_set_size, start_graph, start_learner, wait_future, wait_ready
from rosnode import TestNode

from g2p_learner.jobs import BABBLE_JOB, REFINE_JOB, Job, JobBoard, check_babble, check_refine
from g2p_learner.session import RequestError
from g2p_msgs.action import Babbling
from g2p_msgs.msg import QuadKinematics
from g2p_msgs.srv import Babble, Refine

pytestmark = pytest.mark.ros

# Fast DDS drops a participant that stopped announcing itself after its lease: 2 s here, instead
# of the default 20 s, for the caller that the test kills.
_SHORT_LEASE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="short_lease" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseDuration><sec>2</sec></leaseDuration>
      <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""

_CALLER = """
import rclpy
from rclpy.node import Node
from g2p_msgs.srv import Babble
rclpy.init()
node = Node("doomed_caller")
client = node.create_client(Babble, "/g2p/babble")
assert client.wait_for_service(timeout_sec=60)
future = client.call_async(Babble.Request(duration=300.0, seed=8))
print("called", flush=True)
rclpy.spin_until_future_complete(node, future, timeout_sec=600)
"""


def _call_in_thread(tn: TestNode, srv_type, name: str, request, out: dict) -> threading.Thread:
    def run() -> None:
        try:
            out["response"] = tn.call(srv_type, name, request, timeout_s=300)
        except TimeoutError as exc:
            out["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_a_second_caller_is_refused_at_once_and_changes_nothing(procs, tmp_path):
    learner = start_graph(procs, tmp_path, seed=6)
    wait_ready(procs, learner)
    with TestNode("caller_a") as a, TestNode("caller_b") as b:
        # The second caller's clients are matched before the first run starts, so that its
        # calls reach the learner at once: a quiet machine runs the graph several times faster
        # than real time, and a client found during the run could come after its end.
        goals = ActionProbe(b, Babbling, "/g2p/babbling")
        assert goals.client.wait_for_server(timeout_sec=60)
        babble_b = b.node.create_client(Babble, "/g2p/babble")
        refine_b = b.node.create_client(Refine, "/g2p/refine")
        assert babble_b.wait_for_service(timeout_sec=60) and refine_b.wait_for_service(timeout_sec=60)
        first: dict = {}
        t = _call_in_thread(a, Babble, "/g2p/babble", Babble.Request(duration=60.0, seed=6), first)
        wait_for(lambda: "babbling for 60 s" in procs.output(learner), 60, "the first babbling run to start")
        t0 = time.monotonic()
        second = wait_future(babble_b.call_async(Babble.Request(duration=2.0, seed=1)), 60, "the second babble")
        refused_s = time.monotonic() - t0
        refine = wait_future(refine_b.call_async(Refine.Request(trials=1, trial_duration=2.0)), 60, "the refine")
        goal = goals.send(Babbling.Goal(duration=2.0, seed=1))
        t.join(300)
    assert "response" in first, first
    assert first["response"].success, first["response"].message
    # Refused at once, saying what runs and how far it has got.
    assert not second.success and refused_s < 10, (second.message, refused_s)
    assert re.match(r"busy: babble running \(service /g2p/babble\), (training, )?[0-9.]+ s of 60 s robot time$",
                    second.message), second.message
    assert not refine.success and refine.message.startswith("busy: babble running"), refine.message
    assert not goal.accepted
    log = procs.output(learner)
    assert "babble: refused: busy: babble running" in log and "refine: refused: busy:" in log
    assert "/g2p/babbling goal rejected: busy: babble running" in log
    # The refused calls changed nothing: one babbling run in the data set, and trial 1 next.
    assert data_set_size(first["response"].message) == first["response"].samples
    assert log.count("babbling for ") == 1
    with TestNode("caller_c") as c:
        r = c.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=2.0), timeout_s=300)
    assert r.success, r.message
    assert r.results[0].trial == 1 and r.results[0].dataset_size > first["response"].samples


def test_a_killed_caller_stops_its_job_which_keeps_what_it_learned(procs, tmp_path):
    learner = start_graph(procs, tmp_path, seed=8)
    wait_ready(procs, learner)
    lease = tmp_path / "short_lease.xml"
    lease.write_text(_SHORT_LEASE)
    caller = procs.start([PY, "-c", _CALLER], name="doomed_caller", env={"FASTRTPS_DEFAULT_PROFILES_FILE": str(lease)})
    wait_for(lambda: "babbling for 300 s" in procs.output(learner), 60, "the caller's babbling run to start")
    time.sleep(1.0)
    os.killpg(caller.pid, signal.SIGKILL)
    caller.wait(10)
    killed = time.monotonic()
    line = wait_for(lambda: re.search(r"babble: stopped after .*", procs.output(learner)), 120,
                    "the learner to stop the dead caller's job")
    stopped = line.group(0)
    assert time.monotonic() - killed < 60
    assert "the caller left the graph (node doomed_caller)" in stopped, stopped
    recorded = float(re.search(r"stopped after ([0-9.]+) s of 300 s of babbling", stopped).group(1))
    assert 1.0 <= recorded < 300.0, stopped
    assert "trained on what was recorded" in stopped, stopped
    kept = data_set_size(stopped)
    # The next call runs at once, on top of what the stopped run left.
    with TestNode("next_caller") as tn:
        r = tn.call(Babble, "/g2p/babble", Babble.Request(duration=3.0, seed=9), timeout_s=300)
    assert r.success, r.message
    assert data_set_size(r.message) == kept + r.samples


def _assert_clean(procs, learner) -> None:
    log = procs.output(learner)
    assert not [w for w in UNCLEAN if w in log], log[-3000:]


def test_sigint_and_sigterm_while_a_job_runs_stop_the_learner_cleanly(procs, tmp_path):
    learner = start_graph(procs, tmp_path, seed=10)
    wait_ready(procs, learner)
    with TestNode("caller") as tn:
        out: dict = {}
        _call_in_thread(tn, Babble, "/g2p/babble", Babble.Request(duration=300.0, seed=10), out)
        wait_for(lambda: "babbling for 300 s" in procs.output(learner), 60, "the babbling run to start")
        time.sleep(1.0)
        os.killpg(learner.pid, signal.SIGINT)
        assert learner.wait(30) == 0
        _assert_clean(procs, learner)
        assert re.search(r"babble: stopped after [0-9.]+ s of 300 s of babbling: the node is shutting down; "
                         r"the run was dropped", procs.output(learner))

        # Again with SIGTERM, in a refinement trial.
        learner = start_learner(procs, tmp_path, seed=10, name="learner_2")
        wait_ready(procs, learner)
        assert tn.call(Babble, "/g2p/babble", Babble.Request(duration=3.0, seed=10), timeout_s=300).success
        _call_in_thread(tn, Refine, "/g2p/refine", Refine.Request(trials=3, trial_duration=30.0), out)
        assert tn.collect("/g2p/desired", QuadKinematics, n=1, timeout_s=60), "the trial did not start"
        time.sleep(1.0)
        os.killpg(learner.pid, signal.SIGTERM)
        assert learner.wait(30) == 0
    _assert_clean(procs, learner)
    assert "refine: stopped after 0 of 3 trials: the node is shutting down" in procs.output(learner)


class _Phase:
    def __init__(self, t0_s, duration_s):
        self.t0_s, self.duration_s = t0_s, duration_s


def test_the_job_board_holds_one_job_and_says_what_runs():
    now = {"s": None}
    board = JobBoard(lambda: now["s"])
    job = Job(REFINE_JOB, "service /g2p/refine", 300.0, 15)
    assert board.take(job) is None
    job.trial, job.robot_s_before, job.running = 3, 40.0, _Phase(t0_s=100.0, duration_s=20.0)
    now["s"] = 101.2
    other = Job(BABBLE_JOB, "action /g2p/babbling", 5.0)
    assert board.take(other) == "busy: refine running (service /g2p/refine), trial 3 of 15, 41.2 s of 300 s robot time"
    assert job.wall_s_left(101.2, job.wall_start_s + 10.0) == pytest.approx((300 - 41.2) * 10.0 / 41.2)
    job.request_stop("cancelled")
    job.request_stop("the node is shutting down")
    assert job.stop_reason == "cancelled"  # the first reason stays
    board.release(other)  # not the holder: nothing changes
    assert board.current is job and not board.wait_idle(0.01)
    board.release(job)
    assert board.wait_idle(0.01) and board.take(other) is None


def test_bad_requests_are_refused_with_a_reason():
    for duration in (0.0, -1.0, math.nan, 1e7):
        with pytest.raises(RequestError):
            check_babble(duration)
    assert check_refine(2, 0.0, 20.0) == (2, 20.0)  # 0 s: the configured trial duration
    for trials, duration, why in ((0, 2.0, ">= 1"), (100000, 2.0, "absurd"), (1, -1.0, "> 0"), (1, math.nan, "> 0")):
        with pytest.raises(RequestError, match=re.escape(why)):
            check_refine(trials, duration, 20.0)
