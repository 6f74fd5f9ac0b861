"""Reindexing bags cut short: a recorder killed with kill -9, a truncated last record, a lost
metadata.yaml, a corrupt chunk; ``ros2 bag reindex`` and the recorder started again on the folder.

The count of what a file holds is taken before reindexing with the ``mcap`` library's raw
stream reader (every complete message record, up to where the file stops); after reindexing
``rosbags`` and the ``mcap`` seeking reader must read exactly that many.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from bag_helpers import joint_state_cdr, raw_message_count, read_mcap, read_rosbags
from builtin_interfaces.msg import Time
from conftest import wait_for
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosnode import TestNode
from sensor_msgs.msg import JointState

from g2p_common import qos
from g2p_common.names import JOINT_NAMES
from g2p_learner import bag_format, bag_reindex
from g2p_learner.bag_writer import BagWriter, WriterConfig

T0 = 1_700_000_000_000_000_000
JS = "/quad/joint_states"


def rosbags_fails(folder: Path) -> bool:
    try:
        with Reader(folder) as reader:
            sum(1 for _ in reader.messages())
    except Exception:  # rosbags raises its own errors for a file without footer
        return True
    return False


def summary_stats(path: Path) -> int:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    return summary.statistics.message_count


def unfinished_bag(folder: Path, n: int) -> Path:
    """A copy of a bag taken while its writer was still open (no summary, no footer)."""
    work = folder.parent / (folder.name + "_open")
    w = BagWriter(work, WriterConfig(chunk_size_bytes=4096, flush_period_s=0.02, metadata_period_s=0.0,
                                     fsync_on_close=False))
    w.add_topic(JS, "sensor_msgs/msg/JointState", [bag_format.qos_dict(1, 10, 1, 2)])
    for i in range(n):
        w.write(JS, joint_state_cdr(i), T0 + i * 1_000_000, T0 + i * 1_000_000 - 1000)
    wait_for(lambda: w.written == n, 10, "every chunk in the file")
    folder.mkdir()
    shutil.copy(work / f"{work.name}_0.mcap", folder / f"{folder.name}_0.mcap")
    meta = bag_format.read_metadata(work)
    meta.files[0].path = f"{folder.name}_0.mcap"
    bag_format.write_metadata(folder, meta)
    w.close()
    return folder


def test_a_truncated_last_record_is_dropped_and_everything_before_it_read_by_every_reader(tmp_path):
    bag = unfinished_bag(tmp_path / "cut", 400)
    f = bag / "cut_0.mcap"
    data = f.read_bytes()
    f.write_bytes(data[: len(data) - 1500])  # inside the last chunk
    held = raw_message_count(f)
    assert 0 < held < 400
    assert rosbags_fails(bag)
    report = bag_reindex.reindex(bag)
    assert report.files[0].rewritten and report.files[0].problem and report.files[0].dropped_bytes > 0
    assert report.message_count == held
    msgs, counts, types = read_rosbags(bag)
    assert counts == {JS: held} and types == {JS: "sensor_msgs/msg/JointState"}
    assert [m.position[0] for m in msgs[JS]] == [float(i) for i in range(held)], "log order, no holes"
    assert len(read_mcap(f)[JS]) == held and summary_stats(f) == held
    with open(f, "rb") as stream:
        reader = make_reader(stream)
        ch = next(iter(reader.get_summary().channels.values()))
        assert "offered_qos_profiles" in ch.metadata and ch.metadata["topic_type_hash"].startswith("RIHS01_")
        times = [(m.log_time, m.publish_time, m.sequence) for _, _, m in reader.iter_messages()]
    assert times[:2] == [(T0, T0 - 1000, 1), (T0 + 1_000_000, T0 + 1_000_000 - 1000, 2)]
    meta = bag_format.read_metadata(bag)
    assert meta.message_count == held and meta.files[0].message_count == held
    assert meta.starting_time_ns == T0 and meta.duration_ns == (held - 1) * 1_000_000
    # Reindexing a bag that is whole changes nothing in its file.
    before = f.read_bytes()
    again = bag_reindex.reindex(bag)
    assert not again.files[0].rewritten and f.read_bytes() == before and again.message_count == held


def test_a_missing_metadata_file_is_written_again_and_a_leftover_temporary_file_does_no_harm(tmp_path):
    bag = unfinished_bag(tmp_path / "nometa", 120)
    (bag / "metadata.yaml").unlink()
    (bag / f".nometa_0.mcap{bag_reindex.TMP_SUFFIX}").write_bytes(b"half a file of a killed reindex")
    held = raw_message_count(bag / "nometa_0.mcap")
    report = bag_reindex.reindex(bag)
    assert report.metadata_was is None and report.message_count == held == 120
    assert read_rosbags(bag)[1] == {JS: 120}
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "nometa_0.mcap"]
    # A file cut inside its opening magic (killed as it began) becomes an empty, valid bag.
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "empty_0.mcap").write_bytes(b"\x89MC")
    assert bag_reindex.reindex(tmp_path / "empty").message_count == 0
    assert read_rosbags(tmp_path / "empty")[1] == {}


def test_a_corrupt_chunk_stops_the_recovery_there_and_the_original_is_kept(tmp_path):
    bag = unfinished_bag(tmp_path / "bad", 400)
    f = bag / "bad_0.mcap"
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside a chunk's compressed records: its CRC fails
    f.write_bytes(bytes(data))
    held = raw_message_count(f)
    assert held < 400
    report = bag_reindex.reindex(bag)
    backup = bag / f"bad_0.mcap{bag_reindex.BACKUP_SUFFIX}"
    assert report.files[0].backup == backup and backup.read_bytes() == bytes(data)
    assert "corrupt" in report.files[0].problem and report.message_count == held
    assert read_rosbags(bag)[1] == {JS: held}


def test_a_bag_still_being_written_is_refused_and_left_alone(tmp_path):
    w = BagWriter(tmp_path / "live", WriterConfig(flush_period_s=0.02, fsync_on_close=False))
    try:
        w.add_topic(JS, "sensor_msgs/msg/JointState", [bag_format.qos_dict(1, 10, 1, 2)])
        w.write(JS, joint_state_cdr(0), T0)
        wait_for(lambda: w.written == 1, 10, "a chunk in the file")
        f = tmp_path / "live" / "live_0.mcap"
        before = f.read_bytes()
        assert bag_reindex.needs_reindex(tmp_path / "live")
        with pytest.raises(bag_reindex.BagInUseError, match="running recorder"):
            bag_reindex.reindex(tmp_path / "live")
        assert f.read_bytes() == before
    finally:
        w.close()
    assert not bag_reindex.needs_reindex(tmp_path / "live")
    assert not bag_reindex.reindex(tmp_path / "live").files[0].rewritten


def test_ros2_bag_reindex_refuses_what_is_not_a_bag_folder(tmp_path):
    cli = [sys.executable, "-m", "g2p_common.ros2cli", "bag", "reindex"]
    env = {**os.environ, "G2P_ROS2_FALLBACK": "1"}
    (tmp_path / "file.mcap").write_bytes(b"x")
    (tmp_path / "empty").mkdir()
    cases = {str(tmp_path / "nope"): "does not exist", str(tmp_path / "file.mcap"): "Must specify a bag directory",
             str(tmp_path / "empty"): "holds no .mcap file"}
    for path, text in cases.items():
        r = subprocess.run([*cli, path], capture_output=True, text=True, timeout=60, env=env)
        assert r.returncode == 1 and text in r.stderr and "Traceback" not in r.stderr, (path, r.stderr)
    r = subprocess.run([*cli, str(tmp_path / "empty"), "-s", "sqlite3"], capture_output=True, text=True, timeout=60,
                       env=env)
    assert r.returncode == 1 and "only mcap" in r.stderr


@pytest.mark.ros
def test_recorder_killed_mid_recording_then_reindexed_reads_whole_in_rosbags(procs, tmp_path):
    out = tmp_path / "killed"
    with TestNode("bag_publisher") as tn:
        pub = tn.node.create_publisher(JointState, JS, qos.CONTROL)
        rec = procs.start([sys.executable, "-m", "g2p_learner.recorder_node", "--ros-args", "-p", f"output:={out}",
                           "-p", "flush_period:=0.1", "-p", "status_period:=0.0", "-p", f"topics:=[{JS}]"],
                          name="recorder")
        wait_for(lambda: pub.get_subscription_count() > 0, 30, "the recorder to subscribe")
        time.sleep(1.0)
        for i in range(400):  # 2 s at 200 Hz: many chunks at flush_period 0.1 s
            msg = JointState(name=list(JOINT_NAMES), position=[float(i)] * 8, velocity=[0.0] * 8,
                             effort=[0.0] * 8)
            msg.header.stamp = Time(sec=i // 1000, nanosec=(i % 1000) * 1_000_000)
            pub.publish(msg)
            time.sleep(0.005)
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
    f = out / "killed_0.mcap"
    held = raw_message_count(f)
    assert held >= 100, f"only {held} of 400 messages in the file after kill -9 with 0.1 s flushes"
    assert bag_format.read_metadata(out).message_count <= held
    assert rosbags_fails(out), "a file without summary and footer"
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)

    r = subprocess.run([sys.executable, "-m", "g2p_common.ros2cli", "bag", "reindex", str(out)], capture_output=True,
                       text=True, timeout=120, env={**os.environ, "G2P_ROS2_FALLBACK": "1"})
    assert r.returncode == 0 and "rewritten with summary and footer" in r.stdout, r.stderr
    msgs, counts, _ = read_rosbags(out)
    assert counts == {JS: held} and len(msgs[JS]) == held
    assert [m.position[0] for m in msgs[JS]] == [float(i) for i in range(held)]
    assert len(read_mcap(f)[JS]) == held and bag_format.read_metadata(out).message_count == held

    # The recorder started again on the same folder reindexes it and refuses to record into it.
    again = subprocess.run([sys.executable, "-m", "g2p_learner.recorder_node", "--ros-args", "-p",
                            f"output:={copy}"], capture_output=True, text=True, timeout=120)
    assert again.returncode != 0 and "reindexed it" in again.stderr and "Traceback" not in again.stderr
    assert read_rosbags(copy)[1] == {JS: held}
    assert sorted(p.name for p in copy.iterdir()) == ["killed_0.mcap", "metadata.yaml"]
