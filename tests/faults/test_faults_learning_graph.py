"""Faults on the whole simulated learning graph: each node killed in turn, during babbling and
during a trial, garbage on the learner's inputs, a second client's calls, bad parameters
mid-trial.

Each test starts sim_driver (lockstep), trajectory_generator, tension_controller, learner
(checkpoints on, small fast trainings) and recorder. The nodes are killed with kill -9 in a
seeded random order (sim_driver last: a new driver starts a new sim time, so it ends the run),
each at a seeded random point of a babbling run or of a trial, and started again (the learner
with ``resume:=true``). Invariants, as the README states them:

- motors at zero within the watchdog period (sim time) once their commander is dead:
  the learner's death zeroes what the driver applies, via tension_controller's watchdog
  and the driver's own; tension_controller's death zeroes the driver's motors;
- no NaN ever in an activation, a motor command or a joint state;
- at most one trial lost: the learner resumed after a kill continues the trial count from
  its checkpoint (the next trial is the last completed one plus one), and so does every
  call after any other node's death;
- every bag readable after reindex, with every message its file holds (counted with the raw
  MCAP stream reader before reindexing, read with rosbags after);
- every surviving node still answers (a parameter request); a call whose driver died fails
  with a reason instead of hanging;
- a second client's babble or refine while a job runs is refused at once, and the first
  call is unaffected; bad parameter values mid-trial are refused and the trial completes.
"""
from __future__ import annotations

import random
import time

import pytest
from bag_helpers import raw_message_count, read_rosbags
from conftest import wait_for
from rosnode import TestNode
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from faults.graph import (
    PROBE_FRAME,
    STALL_S,
    TICK_NS,
    WATCHDOG_S,
    Graph,
    Probe,
    call_in_thread,
    wait_ready,
)
from faults.streams import GARBAGE_KINDS, SEED, answers, garbage_stamp_ns, garbage_values, refuse_bad_parameters
from g2p_common.names import JOINT_NAMES, N_JOINTS
from g2p_common.qos import CONTROL, LATCHED
from g2p_common.timeutil import ns_to_stamp
from g2p_learner import bag_reindex
from g2p_msgs.msg import Activation
from g2p_msgs.srv import Babble, Refine

pytestmark = [pytest.mark.ros, pytest.mark.faults]

NODES = ("sim_driver", "trajectory_generator", "tension_controller", "learner", "recorder")
BABBLE_S = 3.0
TRIAL_S = 2.0
CALL_TIMEOUT_S = 180.0
BOUND_NS = int((WATCHDOG_S + 0.025) * 1e9) + 3 * TICK_NS  # watchdog, its check period, the command path


def _kill_order(rng: random.Random) -> list[str]:
    order = ["trajectory_generator", "tension_controller", "learner", "recorder"]
    rng.shuffle(order)
    return [*order, "sim_driver"]


def _babble(tn, duration_s: float, seed: int = 1):
    return tn.call(Babble, "/g2p/babble", Babble.Request(duration=duration_s, seed=seed), timeout_s=CALL_TIMEOUT_S)


def _refine(tn, trials: int, duration_s: float = TRIAL_S):
    return tn.call(Refine, "/g2p/refine", Refine.Request(trials=trials, trial_duration=duration_s),
                   timeout_s=CALL_TIMEOUT_S)


def _second_client(tn, faults, fault: str) -> None:
    """A babble and a refine from another client while a job runs: refused at once."""
    for what, call in (("babble", lambda: tn.call(Babble, "/g2p/babble", Babble.Request(duration=2.0, seed=9),
                                                  timeout_s=30)),
                       ("refine", lambda: tn.call(Refine, "/g2p/refine", Refine.Request(trials=1, trial_duration=1.0),
                                                  timeout_s=30))):
        t0 = time.monotonic()
        try:
            r = call()
            took = time.monotonic() - t0
            faults.check(fault, f"a second {what} refused at once", not r.success and took < 3.0,
                         f"success={r.success} after {took:.1f} s: {r.message!r}")
        except TimeoutError as exc:
            faults.check(fault, f"a second {what} refused at once", False, str(exc))


def _kill_at(g: Graph, probe: Probe, name: str, mode: int, after_ns: int, duration_s: float, frac: float) -> bool:
    """Kill ``name`` once the phase in ``mode`` begun after ``after_ns`` is ``frac`` through (False: none began)."""
    try:
        wait_for(lambda: probe.phase_start(mode, after_ns) is not None, 60, "the phase to begin")
        start = probe.phase_start(mode, after_ns)
        wait_for(lambda: probe.now_ns() >= start + frac * duration_s * 1e9, 60, "the kill point")
    except pytest.fail.Exception:
        return False
    g.kill(name)
    return True


def _after_kill(g: Graph, probe: Probe, tn: TestNode, name: str, fault: str, faults) -> None:
    """Check the invariants that follow a kill of ``name``, then start it again."""
    if name == "learner":
        last = probe.last_activation()
        dead_ns = last[0] if last else probe.now_ns()
        # The driver goes on through lockstep timeouts; its motors must be at zero from the bound on.
        ok = tn.wait_until(lambda: probe.now_ns() > dead_ns + BOUND_NS + 10 * TICK_NS, 30)
        applied = probe.applied_between(dead_ns + BOUND_NS, 1 << 62)
        driven = [t for t, v in applied.items() if v.any()]
        faults.check(fault, "motors at zero within the watchdog period", bool(ok) and bool(applied) and not driven,
                     f"ticks went on: {bool(ok)}; {len(driven)} of {len(applied)} ticks driven after the bound")
    elif name == "tension_controller":
        with probe.lock:
            dead_ns = probe.commands[-1] if probe.commands else probe.now_ns()
        time.sleep(1.0)  # lockstep: the driver holds, then stands still once it sees no commander
        applied = probe.applied_between(dead_ns + BOUND_NS, 1 << 62)
        driven = [t for t, v in applied.items() if v.any()]
        faults.check(fault, "motors at zero within the watchdog period", not driven,
                     f"{len(driven)} of {len(applied)} ticks driven after the bound")
    elif name == "recorder":
        bag = g.bags[-1]
        held = raw_message_count(bag / f"{bag.name}_0.mcap")
        try:
            report = bag_reindex.reindex(bag)
            counts = read_rosbags(bag)[1]
            faults.check(fault, "bag readable after reindex, with everything the file held",
                         held > 0 and sum(counts.values()) == held == report.message_count,
                         f"file held {held}, rosbags read {sum(counts.values())}")
        except Exception as exc:  # any reader error is the invariant failing
            faults.check(fault, "bag readable after reindex, with everything the file held", False,
                         f"{type(exc).__name__}: {exc}")
    for other in NODES:
        if other != name and g.p[other].poll() is None:
            faults.check(fault, f"{other} still answers", answers(tn, f"/{other}", timeout_s=30))
    if name != "sim_driver":
        g.start(name, resume=name == "learner")
        if name == "learner":
            wait_for(lambda: "resumed from" in g.output("learner") or g.p["learner"].poll() is not None, 90,
                     "the learner to resume")
            faults.check(fault, "the learner resumes from its checkpoint", "resumed from" in g.output("learner"),
                         g.output("learner")[-400:])
            # It answers ticks before the latched cycle reaches it; a call before that is refused ("no task").
            wait_for(lambda: "task '" in g.output("learner") or g.p["learner"].poll() is not None, 60,
                     "the resumed learner to receive the task")
        wait_ready(probe, after_ns=probe.now_ns())


def _garbage_joint_states(tn: TestNode, probe: Probe, faults) -> None:
    pub = tn.node.create_publisher(JointState, "/quad/joint_states", CONTROL)
    wait_for(lambda: pub.get_subscription_count() > 0, 30, "the learner's joint state subscription")
    for kind in GARBAGE_KINDS:
        for _ in range(20):
            now = probe.now_ns() + 500_000  # off the tick grid
            msg = JointState(name=list(JOINT_NAMES) if kind != "wrong_length" else list(JOINT_NAMES[:-1]),
                             position=garbage_values(kind, [0.1] * N_JOINTS),
                             velocity=garbage_values(kind, [0.0] * N_JOINTS))
            msg.header.stamp = ns_to_stamp(garbage_stamp_ns(kind, now))
            msg.header.frame_id = PROBE_FRAME
            pub.publish(msg)
            time.sleep(0.01)
        t = probe.now_ns()
        going = tn.wait_until(lambda t=t: probe.now_ns() > t + 10 * TICK_NS, 20)
        faults.check(f"/quad/joint_states {kind}", "the graph goes on and the learner answers",
                     bool(going) and answers(tn, "/learner"))
    tn.node.destroy_publisher(pub)


def _garbage_cycles(tn: TestNode, faults) -> None:
    pub = tn.node.create_publisher(JointTrajectory, "/trajectory/cycle", LATCHED)
    for kind in ("nan", "inf", "wrong_length"):
        cycle = JointTrajectory(joint_names=list(JOINT_NAMES))
        for k in range(10):
            p = JointTrajectoryPoint(positions=garbage_values(kind, [0.1] * N_JOINTS),
                                     velocities=[0.0] * N_JOINTS, accelerations=[0.0] * N_JOINTS)
            p.time_from_start.nanosec = k * 100_000_000
            cycle.points.append(p)
        pub.publish(cycle)
        time.sleep(0.3)
        faults.check(f"/trajectory/cycle {kind}", "the learner still answers", answers(tn, "/learner"))
    tn.node.destroy_publisher(pub)


def _finish(g: Graph, probe: Probe, faults) -> None:
    """Close the last bag; every bag reads whole after reindex; no NaN was ever seen."""
    if g.p["recorder"].poll() is None:
        g.stop("recorder")
    for bag in g.bags:
        f = bag / f"{bag.name}_0.mcap"
        held = raw_message_count(f)
        try:
            bag_reindex.reindex(bag)
            n = sum(read_rosbags(bag)[1].values())
            faults.check("every fault", "every bag readable after reindex, with everything the file held",
                         held > 0 and n == held, f"{bag.name}: file held {held}, rosbags read {n}")
        except Exception as exc:  # any reader error is the invariant failing
            faults.check("every fault", "every bag readable after reindex, with everything the file held", False,
                         f"{bag.name}: {type(exc).__name__}: {exc}")
    with probe.lock:
        counts = (probe.bad_activations, probe.bad_commands, probe.bad_joints, len(probe.joint_stamps))
    faults.check("every fault", "no NaN in an activation", counts[0] == 0, f"{counts[0]} with NaN")
    faults.check("every fault", "no NaN in a motor command", counts[1] == 0, f"{counts[1]} with NaN")
    faults.check("every fault", "no NaN in a joint state", counts[3] > 0 and counts[2] == 0, f"{counts[2]} with NaN")


def test_each_node_killed_during_babbling_and_garbage_on_the_learners_inputs(procs, tmp_path, faults):
    rng = random.Random(SEED)
    g = Graph(procs, tmp_path, seed=SEED)
    with TestNode("fault_client") as tn:
        probe = Probe(tn)
        g.start_all()
        wait_ready(probe)
        _garbage_joint_states(tn, probe, faults)

        # A first babbling run (it writes the checkpoint a resumed learner starts from), with a
        # second client's calls while it runs.
        before = probe.now_ns()
        th, box = call_in_thread(_babble, tn, BABBLE_S, 1)
        wait_for(lambda: probe.phase_start(Activation.BABBLE, before) is not None, 60, "babbling to begin")
        _second_client(tn, faults, "a second client's call during babbling")
        th.join(CALL_TIMEOUT_S)
        first = box[0] if box else None
        faults.check("a second client's call during babbling", "the first call unaffected",
                     getattr(first, "success", False), repr(first))

        for k, name in enumerate(_kill_order(rng)):
            fault = f"{name} kill -9 during babbling"
            before = probe.now_ns()
            th, box = call_in_thread(_babble, tn, BABBLE_S, 10 + k)
            frac = rng.uniform(0.2, 0.8)
            if not _kill_at(g, probe, name, Activation.BABBLE, before, BABBLE_S, frac):
                faults.check(fault, "babbling began", False)
                th.join(CALL_TIMEOUT_S)
                continue
            _after_kill(g, probe, tn, name, fault, faults)
            if name == "learner":
                continue  # its caller's call died with it
            th.join(STALL_S + 60)
            r = box[0] if box else None
            faults.check(fault, "the call returns (success, or a reason)", hasattr(r, "success") and
                         (r.success or bool(r.message)), repr(r))
            if name != "sim_driver":
                r = _babble(tn, 1.0, 30 + k)
                faults.check(fault, "babbling works again", r.success, r.message)
        _finish(g, probe, faults)
    faults.verify()


def test_each_node_killed_during_a_trial_bad_parameters_and_a_second_client(procs, tmp_path, faults):
    rng = random.Random(SEED + 1)
    g = Graph(procs, tmp_path, seed=SEED)
    with TestNode("fault_client") as tn:
        probe = Probe(tn)
        g.start_all()
        wait_ready(probe)
        r = _babble(tn, 4.0)
        assert r.success, r.message
        _garbage_cycles(tn, faults)

        # Trial 1: bad parameters on every node that takes them, and a second client, mid-trial.
        before = probe.now_ns()
        th, box = call_in_thread(_refine, tn, 1)
        wait_for(lambda: probe.phase_start(Activation.REFINE, before) is not None, 60, "the trial to begin")
        for node in ("/learner", "/tension_controller", "/sim_driver"):
            refuse_bad_parameters(tn, node, lambda what, ok, d, node=node: faults.check(
                f"{node} bad parameter mid-trial", f"{what} refused", ok, d))
        _second_client(tn, faults, "a second client's call during a trial")
        th.join(CALL_TIMEOUT_S)
        r = box[0] if box else None
        faults.check("bad parameters mid-trial", "the trial completes", getattr(r, "success", False), repr(r))
        faults.check("/trajectory/cycle garbage", "the trial runs the good task",
                     bool(getattr(r, "results", None)) and r.results[0].kind == "trot", repr(r))

        for name in _kill_order(rng):
            fault = f"{name} kill -9 during a trial"
            done = probe.last_trial()
            before = probe.now_ns()
            th, box = call_in_thread(_refine, tn, 1)
            frac = rng.uniform(0.2, 0.8)
            if not _kill_at(g, probe, name, Activation.REFINE, before, TRIAL_S, frac):
                faults.check(fault, "the trial began", False)
                th.join(CALL_TIMEOUT_S)
                continue
            t_kill = time.monotonic()
            _after_kill(g, probe, tn, name, fault, faults)
            if name == "sim_driver":
                th.join(STALL_S + 30)
                r = box[0] if box else None
                faults.check(fault, "the call fails with a reason, not hangs",
                             hasattr(r, "success") and not r.success and bool(r.message)
                             and time.monotonic() - t_kill < STALL_S + 30, repr(r))
                continue
            if name != "learner":
                th.join(STALL_S + 60)
            done = max(done, probe.last_trial())
            r = _refine(tn, 1)
            number = r.results[0].trial if r.success and r.results else None
            faults.check(fault, "at most one trial lost: the trial count goes on", number == done + 1,
                         f"next trial {number}, last completed {done}: {r.message!r}")
        _finish(g, probe, faults)
    faults.verify()

