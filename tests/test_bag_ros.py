"""The recorder and the replay over real DDS: the graph's topics, outside readers, signals, kill -9, sim time,
replay timing/rate/clock/selection/loop, bags of another writer, bad input, and the `ros2 bag` fallback."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from bag_helpers import activation_cdr, joint_state_cdr, read_mcap, read_rosbags, typestore
from builtin_interfaces.msg import Time
from conftest import wait_for
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from rosnode import TestNode
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from g2p_common import qos
from g2p_common.names import JOINT_NAMES, TENDON_NAMES
from g2p_learner import bag_format, msg_defs
from g2p_learner.bag_reader import Bag, decode
from g2p_learner.bag_writer import BagWriter
from g2p_msgs.msg import Activation, MotorCommand, QuadKinematics, TendonState, TrialResult

pytestmark = pytest.mark.ros

DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
T0 = 1_700_000_000_000_000_000


def _stamp(i: int) -> Time:
    return Time(sec=i // 1000, nanosec=(i % 1000) * 1_000_000)


def _recorder(procs, out: Path, *params: str):
    args = [sys.executable, "-m", "g2p_learner.recorder_node", "--ros-args", "-p", f"output:={out}",
            "-p", "flush_period:=0.2", "-p", "status_period:=0.0"]
    for p in params:
        args += ["-p", p]
    return procs.start(args, name="recorder")


def _wait_subscribed(pubs, timeout_s: float = 30.0) -> None:
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout_s, "the recorder to subscribe")
    # The publisher sees the subscription before the recorder's side of the match is complete;
    # a volatile message sent in between is not delivered. Let discovery settle.
    time.sleep(1.0)


def _graph_messages(i: int) -> dict[str, object]:
    js = JointState(name=list(JOINT_NAMES), position=[0.01 * i] * 8, velocity=[0.0] * 8, effort=[0.0] * 8)
    js.header.stamp = _stamp(i)
    ts = TendonState(names=list(TENDON_NAMES), tension=[1.0] * 12, command=[0.5] * 12)
    ts.header.stamp = _stamp(i)
    act = Activation(activation=[0.25] * 12, mode=Activation.BABBLE, trial=i)
    act.header.stamp = _stamp(i)
    cmd = MotorCommand(voltage=[1.0] * 12)
    cmd.header.stamp = _stamp(i)
    des = QuadKinematics(joint_names=list(JOINT_NAMES), position=[0.1] * 8, velocity=[0.0] * 8,
                         acceleration=[0.0] * 8)
    des.header.stamp = _stamp(i)
    return {"/quad/joint_states": js, "/quad/tendon_state": ts, "/quad/activation": act,
            "/quad/motor_command": cmd, "/g2p/desired": des, "/clock": Clock(clock=_stamp(i))}


GRAPH_TOPICS = {
    "/quad/joint_states": (JointState, qos.CONTROL), "/quad/tendon_state": (TendonState, qos.CONTROL),
    "/quad/activation": (Activation, qos.CONTROL), "/quad/motor_command": (MotorCommand, qos.CONTROL),
    "/g2p/desired": (QuadKinematics, qos.CONTROL), "/clock": (Clock, qos.CONTROL),
    "/g2p/trial_result": (TrialResult, qos.EVENTS), "/trajectory/cycle": (JointTrajectory, qos.LATCHED),
}
N = 60


def test_recorder_records_every_graph_topic_and_outside_readers_agree(procs, tmp_path):
    out = tmp_path / "run"
    with TestNode("bag_publisher") as tn:
        pubs = {t: tn.node.create_publisher(cls, t, q) for t, (cls, q) in GRAPH_TOPICS.items()}
        cycle = JointTrajectory(joint_names=list(JOINT_NAMES),
                                points=[JointTrajectoryPoint(positions=[0.2] * 8)])
        pubs["/trajectory/cycle"].publish(cycle)  # latched, before the recorder exists
        rec = _recorder(procs, out)
        _wait_subscribed(pubs.values())
        wall_start = time.time_ns()
        for i in range(N):
            for topic, msg in _graph_messages(i).items():
                pubs[topic].publish(msg)
            time.sleep(0.004)
        for k in range(3):
            pubs["/g2p/trial_result"].publish(TrialResult(trial=k + 1, kind="trot", rmse=[0.01] * 8))
        hashes = {t: str(tn.node.get_publishers_info_by_topic(t)[0].topic_type_hash) for t in GRAPH_TOPICS}
        time.sleep(1.0)  # let the last messages arrive
        assert procs.stop(rec) == 0, procs.output(rec)
        wall_end = time.time_ns()

    sent = {t: N for t in _graph_messages(0)} | {"/g2p/trial_result": 3, "/trajectory/cycle": 1}
    meta = bag_format.read_metadata(out)
    counts = {t.name: t.message_count for t in meta.topics}
    for topic, n in sent.items():
        assert counts[topic] == n, (topic, counts)
        info = meta.topic(topic)
        assert info.type == msg_defs.normalize_type(GRAPH_TOPICS[topic][0].__module__.split(".")[0] + "/"
                                                    + GRAPH_TOPICS[topic][0].__name__)
        assert info.type_description_hash == hashes[topic] == msg_defs.type_description_hash(info.type)
    assert bag_format.profile_policy(meta.topic("/trajectory/cycle").offered_qos_profiles[0],
                                     "durability") == "transient_local"
    assert meta.custom_data["g2p_recorder_dds_lost"] == "0"
    assert meta.custom_data["g2p_recorder_sequence_gaps"] == "0"
    assert meta.custom_data["g2p_recorder_queue_dropped"] == "0"

    decoded, rb_counts, rb_types = read_rosbags(out)
    assert rb_counts == counts
    assert {t: len(v) for t, v in decoded.items() if v} == {t: n for t, n in counts.items() if n}
    for topic in sent:
        assert rb_types[topic] == meta.topic(topic).type
    assert [m.trial for m in decoded["/quad/activation"]] == list(range(N))

    by_mcap = read_mcap(out / "run_0.mcap")
    for topic, n in sent.items():
        assert len(by_mcap[topic]) == n
        assert all(schema == meta.topic(topic).type for schema, _ in by_mcap[topic])
    assert [round(d.position[0] / 0.01) for _, d in by_mcap["/quad/joint_states"]] == list(range(N))
    assert [d.trial for _, d in by_mcap["/g2p/trial_result"]] == [1, 2, 3]
    assert by_mcap["/trajectory/cycle"][0][1].points[0].positions[0] == pytest.approx(0.2)

    # Receive time (system clock) for log time, the publisher's send time for publish time.
    msgs = [m for m in Bag(out).messages(["/quad/joint_states"])]
    assert all(wall_start <= m.log_time_ns <= wall_end for m in msgs)
    assert all(wall_start <= m.publish_time_ns <= m.log_time_ns for m in msgs)
    assert [decode(m).header.stamp.sec * 1000 + decode(m).header.stamp.nanosec // 1_000_000 for m in msgs] == \
        list(range(N))


def test_sigterm_closes_the_bag_properly(procs, tmp_path):
    out = tmp_path / "term"
    with TestNode("bag_publisher") as tn:
        pub = tn.node.create_publisher(JointState, "/quad/joint_states", qos.CONTROL)
        rec = _recorder(procs, out, "topics:=[/quad/joint_states]")
        _wait_subscribed([pub])
        for i in range(20):
            pub.publish(_graph_messages(i)["/quad/joint_states"])
            time.sleep(0.005)
        time.sleep(0.5)
        rec.send_signal(signal.SIGTERM)
        assert rec.wait(30) == 0, procs.output(rec)
    check = Bag(out).check()
    assert check.closed and check.warnings == []
    assert check.metadata.topic("/quad/joint_states").message_count == 20
    assert bag_format.read_metadata(out).message_count == 20


def test_recorder_killed_outright_leaves_a_bag_that_info_and_replay_read(procs, tmp_path):
    out = tmp_path / "killed"
    with TestNode("bag_publisher") as tn:
        pub = tn.node.create_publisher(JointState, "/quad/joint_states", qos.CONTROL)
        rec = _recorder(procs, out, "topics:=[/quad/joint_states]")
        _wait_subscribed([pub])
        for i in range(600):  # ~3 s at 200 Hz: several chunks at flush_period 0.2 s
            pub.publish(_graph_messages(i)["/quad/joint_states"])
            time.sleep(0.005)
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
    bag = Bag(out)
    check = bag.check()
    n = check.metadata.message_count
    assert not check.closed and "not closed properly" in check.warnings[0]
    assert n >= 200, f"only {n} of 600 messages survived kill -9 with 0.2 s flushes"
    assert bag_format.read_metadata(out).message_count <= n
    stamps = [decode(m).header.stamp.nanosec // 1_000_000 + 1000 * decode(m).header.stamp.sec
              for m in bag.messages()]
    assert stamps == list(range(n)), "the readable prefix has no holes"

    info = subprocess.run([sys.executable, "-m", "g2p_learner.bag_cli", "info", str(out)], capture_output=True,
                          text=True, timeout=60)
    assert info.returncode == 0 and f"Count: {n} |" in info.stdout and "not closed properly" in info.stderr

    with TestNode("bag_listener") as tn:
        got = []
        tn.node.create_subscription(JointState, "/quad/joint_states", got.append, DEEP)
        play = procs.start([sys.executable, "-m", "g2p_learner.replay_node", "--ros-args", "-p", f"bag:={out}",
                            "-p", "rate:=5.0", "-p", "wait_for_subscribers:=true"], name="replay")
        assert play.wait(60) == 0, procs.output(play)
        wait_for(lambda: len(got) >= n, 10, "the replayed messages")
    assert len(got) == n


def test_under_sim_time_log_time_is_the_sim_clock(procs, tmp_path):
    out = tmp_path / "sim"
    with TestNode("bag_publisher") as tn:
        clock = tn.node.create_publisher(Clock, "/clock", qos.CONTROL)
        pub = tn.node.create_publisher(JointState, "/quad/joint_states", qos.CONTROL)
        rec = _recorder(procs, out, "topics:=[/quad/joint_states]", "use_sim_time:=true")
        wait_for(lambda: pub.get_subscription_count() > 0 and clock.get_subscription_count() > 0, 30,
                 "the recorder and its clock")
        for i in range(3):  # before any /clock: held, then stamped with the first sim time
            pub.publish(_graph_messages(i)["/quad/joint_states"])
        time.sleep(0.5)
        sim_ns = []
        for k in range(40):
            t = 100_000_000_000 + k * 10_000_000
            sim_ns.append(t)
            clock.publish(Clock(clock=Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)))
            time.sleep(0.01)
            pub.publish(_graph_messages(3 + k)["/quad/joint_states"])
            time.sleep(0.01)
        time.sleep(0.5)
        assert procs.stop(rec) == 0, procs.output(rec)
    msgs = list(Bag(out).messages())
    assert len(msgs) == 43
    logs = [m.log_time_ns for m in msgs]
    assert logs == sorted(logs)
    assert logs[0] >= sim_ns[0] and logs[0] == logs[1] == logs[2], "early messages take the first sim time"
    assert set(logs) <= set(sim_ns), "every log time is a sim time the clock showed"
    assert logs[-1] >= sim_ns[-5]
    assert bag_format.read_metadata(out).custom_data["g2p_recorder_time"] == "sim"


# ---------------------------------------------------------------------------------- replay
def _timed_bag(folder: Path, n: int = 50, period_ns: int = 20_000_000) -> Path:
    q = [bag_format.qos_dict(3, 0, 1, 2)]
    w = BagWriter(folder)
    w.add_topic("/quad/joint_states", "sensor_msgs/msg/JointState", q)
    w.add_topic("/quad/activation", "g2p_msgs/msg/Activation", q)
    for i in range(n):
        w.write("/quad/joint_states", joint_state_cdr(i), T0 + i * period_ns)
        w.write("/quad/activation", activation_cdr(i), T0 + i * period_ns + 1)
    w.close()
    return folder


class _Listener:
    def __init__(self, tn: TestNode) -> None:
        self.js: list[tuple[float, float]] = []
        self.act: list[int] = []
        self.clock: list[int] = []
        tn.node.create_subscription(JointState, "/quad/joint_states",
                                    lambda m: self.js.append((time.monotonic(), m.position[0])), DEEP)
        tn.node.create_subscription(Activation, "/quad/activation", lambda m: self.act.append(m.trial), DEEP)
        tn.node.create_subscription(Clock, "/clock",
                                    lambda m: self.clock.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec),
                                    DEEP)


def _replay(procs, bag: Path, *params: str) -> subprocess.Popen:
    args = [sys.executable, "-m", "g2p_learner.replay_node", "--ros-args", "-p", f"bag:={bag}",
            "-p", "wait_for_subscribers:=true"]
    for p in params:
        args += ["-p", p]
    return procs.start(args, name="replay")


def test_replay_keeps_the_timing_scaled_by_rate_publishes_clock_and_selects_topics(procs, tmp_path):
    bag = _timed_bag(tmp_path / "timed")  # 50 messages, 20 ms apart: 0.98 s of bag time
    with TestNode("bag_listener") as tn:
        ls = _Listener(tn)
        play = _replay(procs, bag, "rate:=2.0", "clock:=true", "clock_frequency:=100.0",
                       "topics:=[/quad/joint_states]")
        assert play.wait(60) == 0, procs.output(play)
        wait_for(lambda: len(ls.js) >= 50, 10, "all joint states")
        time.sleep(0.3)
    assert [p for _, p in ls.js] == [float(i) for i in range(50)], "all, in order"
    assert ls.act == [], "a topic left out of the selection is not played"
    span = ls.js[-1][0] - ls.js[0][0]
    assert span >= 0.4, f"0.98 s of bag at rate 2 played in {span:.3f} s (expected about 0.49 s)"
    assert span < 10
    assert len(ls.clock) >= 5
    assert ls.clock == sorted(ls.clock), "/clock never goes back"
    assert T0 <= ls.clock[0] and ls.clock[-1] <= T0 + 49 * 20_000_000 + 1

    with TestNode("bag_listener") as tn:
        ls = _Listener(tn)
        play = _replay(procs, bag, "rate:=0.5")
        assert play.wait(60) == 0, procs.output(play)
        wait_for(lambda: len(ls.js) >= 50 and len(ls.act) >= 50, 10, "both topics")
    slow = ls.js[-1][0] - ls.js[0][0]
    assert slow >= 1.7, f"0.98 s of bag at rate 0.5 played in {slow:.3f} s (expected about 1.96 s)"
    assert ls.act == list(range(50)) and ls.clock == [], "no /clock unless asked"


def test_replay_loops_until_stopped(procs, tmp_path):
    bag = _timed_bag(tmp_path / "loop", n=20, period_ns=10_000_000)
    with TestNode("bag_listener") as tn:
        ls = _Listener(tn)
        play = _replay(procs, bag, "rate:=4.0", "loop:=true", "topics:=[/quad/joint_states]")
        wait_for(lambda: len(ls.js) >= 70, 60, "three passes and more")
        assert play.poll() is None, "a looping replay keeps going"
        assert procs.stop(play) == 0, procs.output(play)
    positions = [p for _, p in ls.js]
    assert positions[:60] == [float(i) for i in range(20)] * 3


def test_replay_plays_a_bag_written_by_another_rosbag2_writer(procs, tmp_path):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = typestore()
    path = tmp_path / "foreign"
    zero = QosTime(0, 0)
    q = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, zero, zero,
            QosLiveliness.AUTOMATIC, zero, False)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/quad/joint_states", "sensor_msgs/msg/JointState", typestore=ts,
                                offered_qos_profiles=[q])
        for i in range(30):
            w.write(conn, T0 + i * 10_000_000, joint_state_cdr(i))
    assert Bag(path).check().metadata.message_count == 30
    with TestNode("bag_listener") as tn:
        ls = _Listener(tn)
        play = _replay(procs, path, "rate:=3.0")
        assert play.wait(60) == 0, procs.output(play)
        wait_for(lambda: len(ls.js) >= 30, 10, "the foreign bag's messages")
    assert [p for _, p in ls.js] == [float(i) for i in range(30)]


def test_replay_and_recorder_refuse_bad_input_with_a_clear_message(procs, tmp_path):
    unknown = tmp_path / "unknown"
    w = BagWriter(unknown)
    w.add_topic("/x", "no_such_msgs/msg/Thing", [], definition="int32 a\n")
    w.write("/x", b"\x00\x01\x00\x00\x01\x00\x00\x00", T0)
    w.close()
    cut = _timed_bag(tmp_path / "cut")
    f = cut / "cut_0.mcap"
    from mcap.reader import SeekingReader
    with open(f, "rb") as stream:
        chunk = SeekingReader(stream).get_summary().chunk_indexes[0]
    f.write_bytes(f.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])  # inside the chunk
    cases = {
        "missing": ([f"bag:={tmp_path / 'nope'}"], "no bag at"),
        "unknown type": ([f"bag:={unknown}"], "not installed here"),
        "truncated": ([f"bag:={cut}"], "truncated"),
        "no topic selected": ([f"bag:={_timed_bag(tmp_path / 'ok')}", "topics:=[/none]"], "nothing to play"),
        "bad rate": ([f"bag:={tmp_path / 'ok'}", "rate:=-1.0"], "rate must be > 0"),
    }
    for what, (params, text) in cases.items():
        args = [sys.executable, "-m", "g2p_learner.replay_node", "--ros-args"]
        for p in params:
            args += ["-p", p]
        r = subprocess.run(args, capture_output=True, text=True, timeout=60)
        assert r.returncode != 0, what
        assert text in r.stderr and "Traceback" not in r.stderr, (what, r.stderr)
    existing = tmp_path / "ok"
    before = sorted(p.name for p in existing.iterdir())
    r = subprocess.run([sys.executable, "-m", "g2p_learner.recorder_node", "--ros-args", "-p",
                        f"output:={existing}"], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "exists already" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in existing.iterdir()) == before


def test_ros2_bag_record_info_play_through_the_fallback_cli(procs, tmp_path):
    ros2 = [sys.executable, "-m", "g2p_common.ros2cli", "bag"]
    out = tmp_path / "cli_bag"
    with TestNode("bag_publisher") as tn:
        pub = tn.node.create_publisher(JointState, "/quad/joint_states", qos.CONTROL)
        other = tn.node.create_publisher(Activation, "/quad/activation", qos.CONTROL)
        rec = procs.start([*ros2, "record", "-o", str(out), "-s", "mcap", "/quad/joint_states",
                           "/quad/activation"], name="ros2_bag_record")
        _wait_subscribed([pub, other])
        for i in range(25):
            pub.publish(_graph_messages(i)["/quad/joint_states"])
            other.publish(_graph_messages(i)["/quad/activation"])
            time.sleep(0.005)
        time.sleep(0.5)
        assert procs.stop(rec) == 0, procs.output(rec)
    info = subprocess.run([*ros2, "info", str(out)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    assert "Messages:          50" in info.stdout
    assert "Topic: /quad/joint_states | Type: sensor_msgs/msg/JointState | Count: 25 | Serialization Format: cdr" \
        in info.stdout
    again = subprocess.run([*ros2, "record", "-o", str(out), "-a"], capture_output=True, text=True, timeout=60)
    assert again.returncode != 0 and "exists already" in again.stderr
    with TestNode("bag_listener") as tn:
        ls = _Listener(tn)
        play = procs.start([*ros2, "play", str(out), "-r", "2.0", "--topics", "/quad/activation",
                            "--wait-for-subscribers", "10"], name="ros2_bag_play")
        assert play.wait(60) == 0, procs.output(play)
        wait_for(lambda: len(ls.act) >= 25, 10, "the played activations")
    assert ls.act == list(range(25)) and ls.js == []


def test_recorder_counts_and_reports_messages_it_had_to_drop(procs, tmp_path):
    out = tmp_path / "tiny_queue"
    n = 3000
    with TestNode("bag_publisher") as tn:
        pub = tn.node.create_publisher(JointState, "/quad/joint_states", DEEP)
        rec = _recorder(procs, out, "topics:=[/quad/joint_states]", "max_queue:=1")
        _wait_subscribed([pub])
        msg = _graph_messages(0)["/quad/joint_states"]
        for _ in range(n):  # as fast as rclpy publishes: the writer queue of one message overflows
            pub.publish(msg)
        time.sleep(2.0)
        assert procs.stop(rec) == 0, procs.output(rec)
    meta = bag_format.read_metadata(out)
    cd = meta.custom_data
    dropped, received, lost = (int(cd[f"g2p_recorder_{k}"]) for k in ("queue_dropped", "received", "lost"))
    assert dropped > 0, "a one-message queue cannot take a burst"
    assert meta.message_count + dropped == received, "every message received is in the bag or counted as dropped"
    assert dropped <= lost <= n - meta.message_count
    assert Bag(out).check().metadata.message_count == meta.message_count
    assert f"lost {lost} (queue {dropped}," in procs.output(rec)
