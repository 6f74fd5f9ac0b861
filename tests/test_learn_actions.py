"""The learner's actions /g2p/babbling and /g2p/refinement over the real graph: the same learning
as the services under one seed, feedback, a cancel that loses nothing, bad goals rejected."""
from __future__ import annotations

import json
import math
import re
import threading

import pytest
from action_msgs.msg import GoalStatus
from conftest import wait_for
from learn_graph import ActionProbe, data_set_size, start_graph, wait_ready
from rosnode import TestNode
from std_srvs.srv import SetBool

from g2p_msgs.action import Babbling, Refinement
from g2p_msgs.srv import Babble, Refine

pytestmark = pytest.mark.ros


def _graph_starting_paused(procs, tmp_path, ck: str, learner_args=()):
    """A fresh graph whose driver waits, paused, for the test: the first tick after it is resumed
    is the job's first, so that two graphs of one seed run the same ticks (between two calls the
    graph ticks idle for as long as the caller takes, which picks other sensor-noise draws).
    A loaded machine may keep a command from the driver for longer than its default lockstep
    timeout (0.5 s), and a tick that went on without its command is not the same tick: the
    driver waits up to 30 s here."""
    procs.stop_all()
    learner = start_graph(procs, tmp_path, seed=11, ck=ck, learner_args=learner_args,
                          driver_args=("-p", "start_paused:=true", "-p", "lockstep_timeout:=30.0"))
    wait_ready(procs, learner)
    return learner


_TIMEOUT = re.compile(r"no motor command for t=([0-9.]+) s within")


def _ticks_lost(procs, end_s: float) -> list[float]:
    """Sim times before ``end_s`` at which the last graph's driver went on without a command.

    In lockstep every tick waits for its command; on a loaded machine a message of a graph
    that has just come up can be lost (its subscriber not matched yet), and after its lockstep
    timeout the driver holds the last command and goes on: that run is no longer tick for tick
    the other one.
    """
    return [float(t) for t in _TIMEOUT.findall(procs.output(procs.named("sim_driver"))) if float(t) < end_s]


def _resume(tn: TestNode) -> None:
    r = tn.call(SetBool, "/quad/pause", SetBool.Request(data=False), timeout_s=60)
    assert r.success, r.message


def _by_action(probe: ActionProbe, tn: TestNode, goal):
    handle = probe.send(goal)
    assert handle.accepted
    _resume(tn)
    status, result = probe.result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    return result


def _by_service(procs, learner, tn: TestNode, srv_type, name: str, request, armed: str):
    out: dict = {}
    t = threading.Thread(target=lambda: out.update(r=tn.call(srv_type, name, request, timeout_s=300)))
    t.start()
    wait_for(lambda: armed in procs.output(learner), 60, f"the learner to log {armed!r}")
    _resume(tn)
    t.join(300)
    assert out["r"].success, out["r"].message
    return out["r"]


@pytest.mark.slow
def test_the_actions_learn_as_the_services_under_one_seed(procs, tmp_path):
    babble, trials = dict(duration=3.0, seed=11), dict(trials=1, trial_duration=2.0)
    resume = ("-p", "resume:=true")
    with TestNode("caller") as tn:
        babbling = ActionProbe(tn, Babbling, "/g2p/babbling")
        refinement = ActionProbe(tn, Refinement, "/g2p/refinement")
        lost = []
        _graph_starting_paused(procs, tmp_path, "ck_action")
        babbled_a = _by_action(babbling, tn, Babbling.Goal(**babble))
        lost += _ticks_lost(procs, babble["duration"])
        learner = _graph_starting_paused(procs, tmp_path, "ck_service")
        babbled_s = _by_service(procs, learner, tn, Babble, "/g2p/babble", Babble.Request(**babble),
                                "babbling for 3 s")
        lost += _ticks_lost(procs, babble["duration"])
        # A trial each, from the checkpoint of each babbling run, on a fresh paused graph.
        _graph_starting_paused(procs, tmp_path, "ck_action", resume)
        refined_a = _by_action(refinement, tn, Refinement.Goal(**trials))
        refine_end_s = trials["trial_duration"] + 2.0  # and its closing blend
        lost += _ticks_lost(procs, refine_end_s)
        learner = _graph_starting_paused(procs, tmp_path, "ck_service", resume)
        refined_s = _by_service(procs, learner, tn, Refine, "/g2p/refine", Refine.Request(**trials),
                                "trial 1/1: 2 s of trot from the next tick")
        lost += _ticks_lost(procs, refine_end_s)

    assert babbled_a.trained and babbled_s.success
    assert refined_a.trials_completed == 1 and [r.trial for r in refined_a.results] == [1]
    a = [babbled_a.samples, babbled_a.train_loss, *refined_a.rmse_mean,
         *((r.dataset_size, r.train_loss) for r in refined_a.results)]
    s = [babbled_s.samples, babbled_s.train_loss, *refined_s.rmse_mean,
         *((r.dataset_size, r.train_loss) for r in refined_s.results)]
    if not lost:
        # The same ticks, the same data, the same maps: to the last bit.
        assert a == s
        assert babbled_a.message.rsplit(" in ", 1)[0] == babbled_s.message.rsplit(" in ", 1)[0]  # but the time
    else:
        # A tick went on without its command (logged by the driver): the same learning a few
        # ticks apart, so about the same amount of data and the trial's RMSE within 5 % (training
        # losses of a few hundred steps on data a tick apart differ more).
        print(f"ticks that went on without their command, at sim t = {lost} s: compared a few ticks apart")
        assert abs(babbled_a.samples - babbled_s.samples) <= 3
        assert abs(refined_a.results[0].dataset_size - refined_s.results[0].dataset_size) <= 6
        assert list(refined_a.rmse_mean) == pytest.approx(list(refined_s.rmse_mean), rel=0.05)


def test_a_cancel_keeps_what_was_learned_and_bad_goals_are_rejected(procs, tmp_path):
    learner = start_graph(procs, tmp_path, seed=12)
    wait_ready(procs, learner)
    with TestNode("action_caller") as tn:
        babbling = ActionProbe(tn, Babbling, "/g2p/babbling")
        refinement = ActionProbe(tn, Refinement, "/g2p/refinement")
        # Goals the learner refuses: sent again if a first request of these new clients goes unanswered.
        for bad in (0.0, -1.0, math.nan, 1e7):
            assert not babbling.send(Babbling.Goal(duration=bad, seed=1), resend_s=5).accepted, bad
        assert not refinement.send(Refinement.Goal(trials=1, trial_duration=2.0), resend_s=5).accepted  # no maps yet

        # A cancelled babbling run is trained on what it recorded.
        handle = babbling.send(Babbling.Goal(duration=300.0, seed=12))
        assert handle.accepted
        wait_for(lambda: any(f.robot_s_done >= 2.0 for f in babbling.feedback), 120, "2 s of babbling")
        assert babbling.cancel(handle).goals_canceling
        status, babbled = babbling.result(handle)
        assert status == GoalStatus.STATUS_CANCELED
        assert not babbled.success and babbled.trained and babbled.samples > 150, babbled.message
        assert babbled.message.startswith("stopped after "), babbled.message
        assert "cancelled; trained on what was recorded" in babbled.message
        assert data_set_size(babbled.message) == babbled.samples
        fb = babbling.feedback
        assert fb[0].phase == "babbling" and fb[-1].phase == "done" and "training" in {f.phase for f in fb}
        assert all(f.robot_s_done + f.robot_s_left == pytest.approx(300.0) for f in fb if f.phase == "babbling")
        assert any(f.wall_s_left > 0 for f in fb)

        for trials, duration in ((0, 2.0), (100000, 2.0), (1, -1.0), (1, math.nan), (1, 1e7)):
            assert not refinement.send(Refinement.Goal(trials=trials, trial_duration=duration)).accepted

        # A cancelled refinement keeps its completed trials; the next one numbers on from them.
        handle = refinement.send(Refinement.Goal(trials=3, trial_duration=2.0))
        assert handle.accepted
        wait_for(lambda: any(f.trial == 2 and f.phase == "trial" for f in refinement.feedback), 180, "trial 2")
        assert refinement.cancel(handle).goals_canceling
        status, refined = refinement.result(handle)
        assert status == GoalStatus.STATUS_CANCELED and not refined.success
        assert refined.trials_completed == 1 and [r.trial for r in refined.results] == [1], refined.message
        assert refined.message.startswith("stopped after 1 of 3 trials: cancelled")
        assert refined.results[0].dataset_size > babbled.samples
        fb = refinement.feedback
        assert math.isnan(fb[0].last_rmse_mean) and fb[0].trials == 3
        assert next(f.last_rmse_mean for f in fb if f.trial == 2) == refined.rmse_mean[0]

        handle = refinement.send(Refinement.Goal(trials=1, trial_duration=2.0))
        status, more = refinement.result(handle)
        assert status == GoalStatus.STATUS_SUCCEEDED and more.success, more.message
        assert [r.trial for r in more.results] == [2] and more.results[0].dataset_size > refined.results[0].dataset_size
    progress = json.loads((tmp_path / "ck" / "progress.json").read_text())
    assert progress["trials_done"] == 2 and progress["babbles_done"] == 1
    log = procs.output(learner)
    assert "/g2p/babbling goal rejected: babble duration must be > 0 s" in log
    assert "/g2p/refinement goal rejected: no inverse maps yet" in log
    assert "/g2p/refinement goal rejected: trials must be >= 1" in log
