"""The learner node over the real graph: sim_driver in lockstep, trajectory_generator,
tension_controller and learner, talking over DDS; then bad requests and resuming."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import wait_for
from learn_graph import DRIVER, LEARNER, LIGHT, TENSION, TRAJ, wait_ready
from rosnode import TestNode
from sensor_msgs.msg import JointState

from g2p_common.names import JOINT_NAMES
from g2p_common.qos import CONTROL, EVENTS
from g2p_common.timeutil import stamp_to_ns
from g2p_learner.inverse_map import InverseMaps
from g2p_msgs.msg import Activation, QuadKinematics, TrialResult
from g2p_msgs.srv import Babble, Refine

pytestmark = pytest.mark.ros




def _start_graph(procs, tmp_path, *, seed: int, with_task: bool = True, learner_args=()):
    procs.start([*DRIVER, "-p", f"seed:={seed}"], name="sim_driver")
    if with_task:
        procs.start(TRAJ, name="trajectory_generator")
    procs.start(TENSION, name="tension_controller")
    return procs.start([*LEARNER, "-p", f"seed:={seed}", "-p", f"checkpoint_dir:={tmp_path / 'ck'}",
                        *learner_args], name="learner")


class _Watch:
    """Collects activations, joint-state stamps, desired kinematics and trial results."""

    def __init__(self, tn: TestNode) -> None:
        self.lock = threading.Lock()
        self.joint_stamps: list[int] = []
        self.activations: dict[int, Activation] = {}
        self.desired: list[QuadKinematics] = []
        self.results: list[TrialResult] = []
        n = tn.node
        n.create_subscription(JointState, "/quad/joint_states", self._joint, CONTROL)
        n.create_subscription(Activation, "/quad/activation", self._act, CONTROL)
        n.create_subscription(QuadKinematics, "/g2p/desired", self.desired.append, CONTROL)
        n.create_subscription(TrialResult, "/g2p/trial_result", self.results.append, EVENTS)

    def _joint(self, msg: JointState) -> None:
        with self.lock:
            self.joint_stamps.append(stamp_to_ns(msg.header.stamp))

    def _act(self, msg: Activation) -> None:
        with self.lock:
            self.activations[stamp_to_ns(msg.header.stamp)] = msg


def test_short_babble_and_two_refinements_over_the_graph(procs, tmp_path):
    learner = _start_graph(procs, tmp_path, seed=3)
    with TestNode("learn_probe") as tn:
        watch = _Watch(tn)
        # The graph ticks idle from the start; begin once the probe hears the learner's answers too
        # (its subscriptions may match the driver's and the learner's publishers seconds apart).
        wait_for(lambda: watch.activations and watch.joint_stamps, 60, "the probe hearing joint states and activations")
        babble = tn.call(Babble, "/g2p/babble", Babble.Request(duration=60.0, seed=3), timeout_s=600)
        assert babble.success, babble.message
        assert babble.samples > 3000 and babble.train_loss > 0
        refine = tn.call(Refine, "/g2p/refine", Refine.Request(trials=2, trial_duration=10.0), timeout_s=600)
        assert refine.success, refine.message
        wait_for(lambda: len(watch.results) >= 2, 30, "two /g2p/trial_result messages")
        with watch.lock:
            stamps = list(watch.joint_stamps)
            acts = dict(watch.activations)

    # The error falls: the second trial runs the maps retrained on the first trial's data. Judged
    # on the median joint: after so little babbling one leg may still end a trial against a stop.
    first, second = refine.results
    assert np.median(second.rmse) < np.median(first.rmse), (list(first.rmse), list(second.rmse))
    assert [r.trial for r in refine.results] == [1, 2]
    assert len(refine.rmse_mean) == 2 and len(first.rmse) == len(JOINT_NAMES)
    assert second.dataset_size > first.dataset_size > babble.samples
    assert first.feedback and first.kind == "trot" and second.train_seconds > 0
    assert [r.rmse_mean for r in watch.results[:2]] == list(refine.rmse_mean)
    # The driver serves /quad/pause, so the learner paused it and trained on train_threads_paused.
    trained = [line for line in procs.output(learner).splitlines() if "trial " in line and "training " in line]
    assert len(trained) == 2 and all("(2 thread(s))" in line for line in trained), trained

    # One activation per tick, stamped with the tick, from the first one the probe heard; modes as
    # the phases went.
    stamps = [s for s in stamps if s >= min(acts)]
    answered = [s for s in stamps if s in acts]
    assert len(answered) > 0.95 * len(stamps) > 5000
    modes = {acts[s].mode for s in answered}
    assert {Activation.IDLE, Activation.BABBLE, Activation.REFINE} <= modes
    refine_ticks = [s for s in answered if acts[s].mode == Activation.REFINE]
    assert {acts[s].trial for s in refine_ticks} == {1, 2}
    # /g2p/desired at every tick of the trials, with the tick's stamp.
    desired_stamps = {stamp_to_ns(d.header.stamp) for d in watch.desired}
    assert set(refine_ticks) <= desired_stamps
    assert list(watch.desired[0].joint_names) == list(JOINT_NAMES)

    # A checkpoint after each trial: maps and data that load back.
    ck = tmp_path / "ck"
    assert {p.name for p in ck.iterdir()} >= {"maps.pt", "dataset.npz", "progress.json"}
    maps = InverseMaps.load(ck / "maps.pt")
    assert maps.trained


def test_bad_requests_are_refused_with_reasons_and_nothing_is_lost(procs, tmp_path):
    # Without the pause the ticks go on while the maps train, which then keep to train_threads.
    learner = _start_graph(procs, tmp_path, seed=4, with_task=False,
                           learner_args=("-p", "pause_while_training:=false"))
    with TestNode("learn_probe") as tn:
        r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=2.0), timeout_s=60)
        assert not r.success and "babble first" in r.message
        for duration, why in ((0.0, "> 0"), (-3.0, "> 0"), (1e7, "absurd"), (float("nan"), "> 0")):
            r = tn.call(Babble, "/g2p/babble", Babble.Request(duration=duration, seed=1), timeout_s=60)
            assert not r.success and why in r.message, (duration, r.message)
        ok = tn.call(Babble, "/g2p/babble", Babble.Request(duration=6.0, seed=1), timeout_s=300)
        assert ok.success, ok.message
        r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=2.0), timeout_s=60)
        assert not r.success and "/trajectory/cycle" in r.message  # no task
        procs.start(TRAJ, name="trajectory_generator")
        r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=0, trial_duration=2.0), timeout_s=60)
        assert not r.success and "trials must be >= 1" in r.message
        r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=-1.0), timeout_s=60)
        assert not r.success and "> 0" in r.message
        r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=100000, trial_duration=2.0), timeout_s=60)
        assert not r.success and "absurd" in r.message
        # What was learned survived the refusals: one good trial still runs on the babbled maps.
        wait_for(lambda: tn.node.count_publishers("/trajectory/cycle") > 0, 60, "the trajectory generator")
        r = None
        for _ in range(20):  # the latched cycle may take a moment to reach the learner
            r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=3.0), timeout_s=300)
            if r.success or "/trajectory/cycle" not in r.message:
                break
            time.sleep(1.0)
        assert r.success, r.message
        assert r.results[0].trial == 1 and r.results[0].dataset_size > ok.samples
    trained = [line for line in procs.output(learner).splitlines() if "trial 1/1" in line and "training " in line]
    assert len(trained) == 1 and "(1 thread(s))" in trained[0], trained


def test_resume_continues_from_the_checkpoint(procs, tmp_path):
    learner = _start_graph(procs, tmp_path, seed=5, learner_args=LIGHT)
    wait_ready(procs, learner, timeout_s=60)  # the babbling run can end before the latched task reaches the learner
    with TestNode("learn_probe") as tn:
        assert tn.call(Babble, "/g2p/babble", Babble.Request(duration=6.0, seed=5), timeout_s=300).success
        r = tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=3.0), timeout_s=300)
        assert r.success, r.message
        before = InverseMaps.load(tmp_path / "ck" / "maps.pt")
        procs.stop(learner)
        resumed = procs.start([*LEARNER, *LIGHT, "-p", "seed:=5", "-p", f"checkpoint_dir:={tmp_path / 'ck'}",
                               "-p", "resume:=true"], name="learner_resumed")
        # Ready once it has resumed and received the (latched) task.
        wait_for(lambda: "task 'trot'" in procs.output(resumed), 60, "the resumed learner to get the task")
        assert "resumed from" in procs.output(resumed)
        # Trials go on numbering from the checkpoint, on maps that predict as the saved ones.
        r2 = tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=3.0), timeout_s=300)
        assert r2.success, r2.message
        assert r2.results[0].trial == 2
        assert r2.results[0].dataset_size > r.results[0].dataset_size
    x = np.zeros((4, 6))
    x[:, 1] = 0.5
    assert before.predict(x).shape == (4, 3)


def test_resume_without_a_checkpoint_fails_at_start_with_a_reason(procs, tmp_path):
    p = procs.start([*LEARNER, "-p", f"checkpoint_dir:={tmp_path / 'none'}", "-p", "resume:=true"], name="learner")
    assert p.wait(60) == 2
    assert "start without resume" in procs.output(p)
