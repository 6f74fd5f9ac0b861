"""The recorder beside the real graph (sim_driver, tension_controller, learner), in lockstep and in
real time: every control tick is in the bag, nothing is lost, log times are sim times."""
from __future__ import annotations

import sys

import pytest
from conftest import REPO, wait_for
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosnode import TestNode

from g2p_common.timeutil import stamp_to_ns
from g2p_learner import bag_format
from g2p_learner.bag_reader import Bag, decode
from g2p_msgs.msg import Activation, MotorCommand

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PY = sys.executable
CFG = REPO / "config"
SIM = ["-p", "use_sim_time:=true"]
TICK_NS = 10_000_000
DEEP = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)  # config/sim_driver.yaml: control_rate 100 Hz


@pytest.mark.parametrize("clock_mode", ["lockstep", "realtime"])
def test_every_tick_of_the_graph_is_recorded(procs, tmp_path, clock_mode):
    out = tmp_path / "bag"
    rec = procs.start([PY, "-m", "g2p_learner.recorder_node", "--ros-args", "--params-file",
                       str(CFG / "recorder.yaml"), *SIM, "-p", f"output:={out}"], name="recorder")
    driver = procs.start([PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                          str(CFG / "sim_driver.yaml"), "-p", f"clock_mode:={clock_mode}"], name="sim_driver")
    tension = procs.start([PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
                           str(CFG / "tension_controller.yaml"), *SIM], name="tension_controller")
    learner = procs.start([PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file",
                           str(CFG / "learner.yaml"), *SIM, "-p", f"checkpoint_dir:={tmp_path / 'ck'}"],
                          name="learner")
    with TestNode("bag_watch") as tn:
        # Count the learner's answers: in real time the robot runs before the learner is up.
        # An independent witness of what was published (deep queue).
        seen: dict[str, set[int]] = {"/quad/activation": set(), "/quad/motor_command": set()}
        for topic, cls in (("/quad/activation", Activation), ("/quad/motor_command", MotorCommand)):
            tn.node.create_subscription(cls, topic, lambda m, t=topic: seen[t].add(stamp_to_ns(m.header.stamp)),
                                        DEEP)
        wait_for(lambda: len(seen["/quad/activation"]) >= 600, 120, "600 answered ticks")
    for p in (driver, tension, learner):  # the recorder last, as the experiment scripts do
        procs.stop(p)
    assert procs.stop(rec) == 0, procs.output(rec)

    bag = Bag(out)
    check = bag.check()
    assert check.closed
    cd = bag_format.read_metadata(out).custom_data
    assert (cd["g2p_recorder_queue_dropped"], cd["g2p_recorder_dds_lost"], cd["g2p_recorder_sequence_gaps"]) == \
        ("0", "0", "0")
    stamps: dict[str, list[int]] = {t: [] for t in ("/quad/joint_states", "/quad/tendon_state",
                                                    "/quad/activation", "/quad/motor_command")}
    log_ns = []
    for m in bag.messages(list(stamps)):
        stamps[m.topic].append(stamp_to_ns(decode(m).header.stamp))
        log_ns.append(m.log_time_ns)
    js = stamps["/quad/joint_states"]
    answered = set(stamps["/quad/activation"]) & set(stamps["/quad/motor_command"])
    ticks = [s for s in js if s in answered]
    assert len(ticks) >= 200, f"only {len(ticks)} answered ticks recorded"
    first, last = ticks[0], ticks[-1]
    window = [s for s in js if first <= s <= last]
    assert window == list(range(first, last + TICK_NS, TICK_NS)), "a joint state is missing"
    if clock_mode == "lockstep":
        assert set(window) <= answered, "an activation or motor command of a tick is missing"
    for topic, witnessed in seen.items():
        # In real time the graph may skip an answer; whatever was published is in the bag.
        lost = {s for s in witnessed if first <= s <= last} - set(stamps[topic])
        assert not lost, f"{topic}: {len(lost)} published messages missing from the bag"
    ts = [s for s in stamps["/quad/tendon_state"] if first <= s <= last]
    assert ts == window, "a tendon state is missing"
    assert max(log_ns) < 3600 * 10**9, "log times are sim times (use_sim_time), not wall times"
