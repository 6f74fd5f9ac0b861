"""The G2P curriculum end to end through hw_bridge and daq_server(sim), in real time.

daq_server runs the MuJoCo plant paced by the wall clock behind the ZeroMQ protocol;
hw_bridge, tension_controller, trajectory_generator and the learner run on wall time over
DDS: the graph of a hardware run, with the simulated plant where the DAQ cards would be. A
short curriculum (babbling, then refinement trials) must complete with every trial's result
published, finite per-joint errors, every tick's data kept, and the learned maps tracking the
task (see the last test's docstring for the margin and why).
"""
from __future__ import annotations

import itertools
import os
import threading

import numpy as np
import pytest
from conftest import REPO, wait_for
from diagnostic_msgs.msg import DiagnosticArray
from rosnode import TestNode
from sensor_msgs.msg import JointState

from g2p_common.names import JOINT_NAMES
from g2p_common.qos import CONTROL, EVENTS
from g2p_common.timeutil import stamp_to_ns
from g2p_msgs.msg import TrialResult
from g2p_msgs.srv import Babble, Refine
from quad_hw_bridge.hil_graph import DIAG_NAME, HilGraph, link_delta
from quad_hw_bridge.link import DaqLink, LinkConfig
from quad_hw_bridge.loopback import free_tcp_endpoint, loopback_config, server_thread

pytestmark = [pytest.mark.ros, pytest.mark.slow,
              pytest.mark.timing(reason="the DAQ runs in real time at 500 Hz; a loaded machine misses its "
                                        "deadlines and the run is skipped or judged on a late sample grid")]

BABBLE_S = 30.0
TRIALS = 3
TRIAL_S = 8.0
# Above this share of DAQ ticks without their command in time, the run was not real time.
MAX_MISSED_DEADLINES = 0.10



class _Watch:
    """Trial results, the link's diagnostics and joint-state stamps as they arrive."""

    def __init__(self, tn: TestNode) -> None:
        self.lock = threading.Lock()
        self.results: list[TrialResult] = []
        self.diag: list[dict[str, str]] = []
        self.stamps: list[int] = []
        tn.node.create_subscription(TrialResult, "/g2p/trial_result", self.results.append, EVENTS)
        tn.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, EVENTS)
        tn.node.create_subscription(JointState, "/quad/joint_states", self._on_joint, CONTROL)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == DIAG_NAME:
                with self.lock:
                    self.diag.append({kv.key: kv.value for kv in st.values})

    def _on_joint(self, msg: JointState) -> None:
        with self.lock:
            self.stamps.append(stamp_to_ns(msg.header.stamp))


def test_the_simulated_daq_samples_on_the_period_grid():
    """The sim backend reads the plant at each tick's scheduled instant: sample times step by
    exactly one period (or jump after an overrun), whatever the loop's wake-up jitter; the
    learner's data set needs uniformly sampled records."""
    cfg = loopback_config()
    with server_thread(cfg):
        link = DaqLink(LinkConfig(cfg.state_endpoint, cfg.command_endpoint))
        try:
            frames: list = []
            wait_for(lambda: frames.extend(r.frame for r in link.poll(0.05)) or len(frames) > 300, 60.0,
                     "300 STATE frames")
        finally:
            link.close()
    t_ns = np.array([f.sample_time_ns for f in frames])
    steps = np.diff(t_ns)
    period_ns = round(1e9 / cfg.control_rate)
    regular = steps == period_ns
    # Every other step is an overrun (the loop over a period late), which restarts the grid.
    assert np.all(regular | (steps > period_ns)), np.unique(steps)
    assert regular.mean() > 0.9


def test_babble_and_refine_through_the_hardware_bridge_in_real_time(procs, tmp_path):
    """Babbling 30 s, then 3 trials of 8 s (~75 s of wall time).

    Learning margin, from runs on the shared 2-core machine at load average 6-10 (see
    quad_hw_bridge/README.md, "Hardware-in-the-loop run"): after only 30 s of babbling,
    trial-to-trial RMSE is too noisy for a ratio (a leg that ends a trial against a hard stop
    may stay there through the next one; trials 1..3 gave 31/27/23 and 39/25/28 deg), so the
    test asserts the weaker property that held in those runs: the best refined trial (2 or 3)
    beats trial 1, which runs the maps trained on babbling alone. At load average 6-10 the
    DAQ side counted 20-38 % of ticks whose command came late (and watchdog trips): not a
    real-time run; learning then failed too (32/34/43 deg). Such a run says nothing about
    learning: the test then skips the learning claim (after every other check has passed) with
    the measured share, the threshold and the load average in the message; on a run in real
    time the claim is asserted. The 3x gain sought
    is measured by bench/bench_hw_curriculum.py with the full curriculum, not here.
    """
    graph = HilGraph(REPO, free_tcp_endpoint(), free_tcp_endpoint(), seed=2,
                     checkpoint_dir=str(tmp_path / "maps"))
    for name, argv in graph.commands():
        procs.start(argv, name=name)
    with TestNode("hil_probe") as tn:
        watch = _Watch(tn)
        wait_for(lambda: watch.diag and watch.diag[-1]["link_up"] == "True", 120.0, "hw_bridge's DAQ link up")
        before = dict(watch.diag[-1])
        babble = tn.call(Babble, "/g2p/babble", Babble.Request(duration=BABBLE_S, seed=2), timeout_s=300)
        assert babble.success, babble.message
        # 100 Hz of robot (wall) time: nearly every tick reached the learner and was kept.
        assert babble.samples > 0.8 * BABBLE_S * 100, babble.message
        refine = tn.call(Refine, "/g2p/refine", Refine.Request(trials=TRIALS, trial_duration=TRIAL_S), timeout_s=300)
        assert refine.success, refine.message
        wait_for(lambda: len(watch.results) >= TRIALS, 20.0, "every /g2p/trial_result")
        wait_for(lambda: len(watch.diag) >= 2 and watch.diag[-1] is not before, 10.0, "a later diagnostics status")
        after = dict(watch.diag[-1])
        with watch.lock:
            stamps = np.array(watch.stamps)

    results = list(refine.results)
    rmse = np.array([r.rmse_mean for r in results])
    print(f"babble: {babble.message}")
    for r in results:
        print(f"trial {r.trial}: RMSE {np.degrees(r.rmse_mean):.2f} deg, per joint "
              f"{np.round(np.degrees(r.rmse), 1).tolist()}, data {r.dataset_size}, retrain {r.train_seconds:.2f} s")
    print(f"link: {link_delta(before, after)}")

    # The curriculum completed and every trial's result arrived, the same on the topic.
    assert [r.trial for r in results] == list(range(1, TRIALS + 1))
    assert [r.trial for r in watch.results[:TRIALS]] == [r.trial for r in results]
    assert [r.rmse_mean for r in watch.results[:TRIALS]] == list(refine.rmse_mean)
    for r in results:
        assert len(r.rmse) == len(JOINT_NAMES) and np.all(np.isfinite(r.rmse)) and np.all(np.asarray(r.rmse) > 0)
        assert r.kind == "trot" and r.feedback
    # Nothing learned is lost: each trial's ticks join the data set.
    sizes = [babble.samples] + [r.dataset_size for r in results]
    assert all(b - a > 0.8 * TRIAL_S * 100 for a, b in itertools.pairwise(sizes)), sizes
    assert all(r.train_seconds > 0 for r in results[:-1])

    # Wall-time stamps from the DAQ's sample clock, on the 10 ms grid (exactly so in the test
    # above; here an overrun of the DAQ loop on a loaded machine restarts the grid).
    steps = np.diff(stamps) * 1e-9
    assert np.all(steps > 0)
    assert np.median(steps) == pytest.approx(0.01, rel=0.05)
    on_grid = np.abs(steps / 0.01 - np.round(steps / 0.01)) < 0.2
    assert on_grid.mean() > 0.9, f"{(~on_grid).sum()} of {steps.size} steps off the 10 ms grid"

    # The link carried the whole run: states out, commands back.
    d = link_delta(before, after)
    assert d["frames_received"] > 0.8 * (BABBLE_S + TRIALS * TRIAL_S) * 100, d
    assert d["daq_cmd_applied"] > 0.8 * d["frames_received"], d

    # Learning: see the docstring for the margin. It is a claim about a real-time run; when
    # the machine was too busy for one (the DAQ side counts ticks whose command came late),
    # the run says nothing about learning and the claim is skipped, saying so with the numbers.
    missed_n, frames_n = int(d["daq_missed_deadlines"]), int(d["frames_received"])
    missed = missed_n / max(1, frames_n)
    if missed > MAX_MISSED_DEADLINES and not rmse[1:].min() < rmse[0]:
        load_1, load_5, load_15 = os.getloadavg()
        pytest.skip(f"learning claim not judged, the run was not real time: {missed_n} of {frames_n} DAQ ticks "
                    f"({missed:.1%}) missed their command deadline, above the threshold of "
                    f"{MAX_MISSED_DEADLINES:.0%}; {d['daq_watchdog_trips']} watchdog trips; load average "
                    f"{load_1:.2f} {load_5:.2f} {load_15:.2f} (1/5/15 min) on {os.cpu_count()} CPUs; "
                    f"RMSE per trial {np.round(np.degrees(rmse), 1).tolist()} deg; the other checks passed")
    assert rmse[1:].min() < rmse[0], (
        f"RMSE per trial {np.round(np.degrees(rmse), 1).tolist()} deg: no refined trial beats trial 1; "
        f"{missed_n} of {frames_n} DAQ ticks ({missed:.1%}) missed their deadline (threshold "
        f"{MAX_MISSED_DEADLINES:.0%}), so the run was real time")
