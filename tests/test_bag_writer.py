"""The bag writer and reader without ROS: outside readers, kill -9, bad bags, drops, determinism."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml
from bag_helpers import activation_cdr, joint_state_cdr, read_mcap, read_rosbags
from conftest import REPO
from mcap.records import Message
from mcap.stream_reader import StreamReader

from g2p_learner import bag_format, msg_defs
from g2p_learner.bag_reader import (
    Bag,
    BagFormatError,
    BagNotFoundError,
    UnsupportedBagError,
    decode,
)
from g2p_learner.bag_writer import BagWriter, OutputExistsError, WriterConfig

T0 = 1_700_000_000_000_000_000
QOS = [bag_format.qos_dict(history=3, depth=0, reliability=1, durability=2)]
LATCHED = [bag_format.qos_dict(history=3, depth=0, reliability=1, durability=1)]


def _write(folder: Path, n: int = 500, config: WriterConfig | None = None) -> BagWriter:
    w = BagWriter(folder, config or WriterConfig(chunk_size_bytes=16_384))
    w.add_topic("/quad/joint_states", "sensor_msgs/msg/JointState", QOS)
    w.add_topic("/quad/activation", "g2p_msgs/msg/Activation", LATCHED)
    for i in range(n):
        assert w.write("/quad/joint_states", joint_state_cdr(i), T0 + i * 10_000_000, T0 + i * 10_000_000 - 5)
        assert w.write("/quad/activation", activation_cdr(i), T0 + i * 10_000_000 + 1, 0)
    return w


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "g2p_learner.bag_cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_outside_readers_read_every_message_with_the_counts_of_the_metadata(tmp_path):
    folder = tmp_path / "bag"
    summary = _write(folder, 500).close()
    assert summary.message_count == 1000 and summary.dropped == 0 and summary.error is None
    assert summary.chunks > 3, "small chunks: several of them"
    meta = bag_format.read_metadata(folder)
    counts = {t.name: t.message_count for t in meta.topics}
    assert counts == {"/quad/joint_states": 500, "/quad/activation": 500}
    assert meta.message_count == 1000 and meta.starting_time_ns == T0
    assert meta.duration_ns == 499 * 10_000_000 + 1
    assert meta.files[0].path == "bag_0.mcap" and meta.files[0].message_count == 1000
    assert meta.topic("/quad/activation").type_description_hash == msg_defs.type_description_hash(
        "g2p_msgs/msg/Activation")

    decoded, rb_counts, rb_types = read_rosbags(folder)      # rosbags pairs topics by their QoS
    assert rb_counts == counts
    assert {t: len(v) for t, v in decoded.items()} == counts
    assert rb_types == {"/quad/joint_states": "sensor_msgs/msg/JointState",
                        "/quad/activation": "g2p_msgs/msg/Activation"}
    assert [int(m.position[0]) for m in decoded["/quad/joint_states"]] == list(range(500))
    assert [m.trial for m in decoded["/quad/activation"]] == list(range(500))

    by_mcap = read_mcap(folder / "bag_0.mcap")                # mcap + mcap-ros2-support
    assert {t: len(v) for t, v in by_mcap.items()} == counts
    for topic, type_name in rb_types.items():
        assert {s for s, _ in by_mcap[topic]} == {type_name}
        assert all(type(d).__name__ == type_name.split("/")[-1] for _, d in by_mcap[topic])
    assert [d.trial for _, d in by_mcap["/quad/activation"]] == list(range(500))

    bag = Bag(folder)
    check = bag.check()
    assert check.closed and check.warnings == [] and check.metadata.message_count == 1000
    msgs = list(bag.messages(["/quad/joint_states"]))
    assert [decode(m).position[0] for m in msgs] == [float(i) for i in range(500)]
    assert [m.publish_time_ns for m in msgs[:2]] == [T0 - 5, T0 + 10_000_000 - 5]
    both = list(bag.messages())
    assert [m.log_time_ns for m in both] == sorted(m.log_time_ns for m in both)


def test_same_messages_give_the_same_bytes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, 200).close()
    _write(b, 200).close()
    assert (a / "a_0.mcap").read_bytes() == (b / "b_0.mcap").read_bytes()
    ma, mb = yaml.safe_load((a / "metadata.yaml").read_text()), yaml.safe_load((b / "metadata.yaml").read_text())
    ma["rosbag2_bagfile_information"]["relative_file_paths"] = mb["rosbag2_bagfile_information"][
        "relative_file_paths"]
    ma["rosbag2_bagfile_information"]["files"][0]["path"] = mb["rosbag2_bagfile_information"]["files"][0]["path"]
    assert ma == mb


_KILL_SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[2])
    from bag_helpers import joint_state_cdr
    from g2p_learner.bag_format import qos_dict
    from g2p_learner.bag_writer import BagWriter, WriterConfig
    w = BagWriter(sys.argv[1], WriterConfig(flush_period_s=0.2))
    w.add_topic("/quad/joint_states", "sensor_msgs/msg/JointState", [qos_dict(3, 0, 1, 2)])
    i, last = 0, -1
    while True:
        w.write("/quad/joint_states", joint_state_cdr(i), 1_000_000_000 + 1_000_000 * i)
        i += 1
        if w.written != last:
            last = w.written
            print(last, flush=True)
        time.sleep(0.0005)
""")


def test_a_writer_killed_outright_leaves_a_readable_prefix(tmp_path):
    folder = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(folder), str(REPO / "tests")],
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    flushed = 0
    try:
        deadline = time.monotonic() + 60
        while flushed < 600 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            flushed = int(line)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
    assert flushed >= 600, "the writer did not get going"
    assert proc.returncode == -signal.SIGKILL

    bag = Bag(folder)
    check = bag.check()
    n = check.metadata.message_count
    assert n >= flushed, "every chunk written before the kill is readable"
    assert not check.closed and "not closed properly" in check.warnings[0]
    said = bag_format.read_metadata(folder).message_count
    assert said <= n, "metadata.yaml never claims more than the file holds"
    positions = [decode(m).position[0] for m in bag.messages()]
    assert positions == [float(i) for i in range(n)], "the prefix is complete and in order"

    # The mcap library reads the same prefix from a file without summary or footer.
    count = 0
    with open(folder / "killed_0.mcap", "rb") as f:
        try:
            for rec in StreamReader(f).records:
                count += isinstance(rec, Message)
        except Exception:  # the stream simply ends where the footer would be
            pass
    assert count == n

    result = _cli("info", str(folder))
    assert result.returncode == 0, result.stderr
    assert f"Messages:          {n}" in result.stdout
    assert "not closed properly" in result.stderr and "Traceback" not in result.stderr


def test_an_output_folder_that_exists_is_left_untouched(tmp_path):
    folder = tmp_path / "bag"
    folder.mkdir()
    (folder / "precious.txt").write_text("keep me")
    with pytest.raises(OutputExistsError, match="exists already"):
        BagWriter(folder)
    assert [p.name for p in folder.iterdir()] == ["precious.txt"]
    assert (folder / "precious.txt").read_text() == "keep me"
    _write(tmp_path / "done", 10).close()
    before = (tmp_path / "done" / "done_0.mcap").read_bytes()
    with pytest.raises(OutputExistsError):
        BagWriter(tmp_path / "done")
    assert (tmp_path / "done" / "done_0.mcap").read_bytes() == before


def test_a_disk_error_is_reported_and_later_messages_are_counted_as_dropped(tmp_path):
    w = BagWriter(tmp_path / "bag", WriterConfig(flush_period_s=0.05))
    w.add_topic("/quad/joint_states", "sensor_msgs/msg/JointState", QOS)
    os.close(w._file.fileno())  # the file goes away under the writer, as on a failing disk
    w.write("/quad/joint_states", joint_state_cdr(0), T0)
    deadline = time.monotonic() + 10
    while w.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert w.error is not None and "Errno" in w.error
    assert w.write("/quad/joint_states", joint_state_cdr(1), T0 + 1) is False
    summary = w.close()
    assert summary.error is not None and summary.dropped >= 1
    meta = bag_format.read_metadata(tmp_path / "bag")
    assert meta.custom_data["g2p_recorder_error"] == summary.error
    assert int(meta.custom_data["g2p_recorder_dropped"]) == summary.dropped


def test_a_full_queue_drops_and_counts_instead_of_blocking(tmp_path):
    w = BagWriter(tmp_path / "bag", WriterConfig(max_queue=1))
    w.add_topic("/quad/joint_states", "sensor_msgs/msg/JointState", QOS)
    data = joint_state_cdr(0)
    accepted = sum(w.write("/quad/joint_states", data, T0 + i) for i in range(20_000))
    summary = w.close()
    assert summary.message_count == accepted
    assert summary.dropped == 20_000 - accepted
    assert summary.dropped > 0, "a queue of one message cannot take a tight loop"
    assert w.write("/quad/joint_states", data, T0) is False  # after close: dropped, counted
    assert w.dropped == summary.dropped + 1


def test_unknown_type_is_refused_when_adding_the_topic(tmp_path):
    w = BagWriter(tmp_path / "bag")
    with pytest.raises(msg_defs.UnknownTypeError, match="no_such_pkg"):
        w.add_topic("/x", "no_such_pkg/msg/Thing", QOS)
    w.add_topic("/a", "std_msgs/msg/String", QOS)
    with pytest.raises(ValueError, match="cannot add it again"):
        w.add_topic("/a", "std_msgs/msg/Int32", QOS)
    w.close()


# ------------------------------------------------------------------------------ bad bags
def _closed_bag(tmp_path: Path, name: str = "bag") -> Path:
    folder = tmp_path / name
    _write(folder, 400).close()
    return folder


def _first_chunk_offset(path: Path) -> int:
    from mcap.reader import SeekingReader
    with open(path, "rb") as f:
        return SeekingReader(f).get_summary().chunk_indexes[1].chunk_start_offset


def _bad_bags(tmp_path: Path) -> dict[str, tuple[Path, type, str]]:
    bags: dict[str, tuple[Path, type, str]] = {}
    bags["missing"] = (tmp_path / "nothing_here", BagNotFoundError, "no bag at")
    plain = tmp_path / "plain"
    plain.mkdir()
    bags["no metadata"] = (plain, BagNotFoundError, "no metadata.yaml")

    corrupt = _closed_bag(tmp_path, "corrupt")
    f = corrupt / "corrupt_0.mcap"
    data = bytearray(f.read_bytes())
    off = _first_chunk_offset(f) + 120
    data[off:off + 16] = bytes(b ^ 0xFF for b in data[off:off + 16])
    f.write_bytes(bytes(data))
    bags["corrupt chunk"] = (corrupt, BagFormatError, "corrupt")

    cut = _closed_bag(tmp_path, "cut")
    f = cut / "cut_0.mcap"
    f.write_bytes(f.read_bytes()[: int(f.stat().st_size * 0.6)])
    bags["truncated"] = (cut, BagFormatError, "truncated")

    bare = tmp_path / "bare.mcap"
    bare.write_bytes((cut / "cut_0.mcap").read_bytes())
    bags["truncated bare mcap"] = (bare, BagFormatError, "truncated")

    notmcap = tmp_path / "fake"
    _closed_bag(tmp_path, "fake")
    (notmcap / "fake_0.mcap").write_bytes(b"this is not an mcap file at all")
    bags["not mcap"] = (notmcap, BagFormatError, "not an MCAP file")

    sqlite = _closed_bag(tmp_path, "sqlite")
    meta = yaml.safe_load((sqlite / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["storage_identifier"] = "sqlite3"
    (sqlite / "metadata.yaml").write_text(yaml.safe_dump(meta))
    bags["sqlite3"] = (sqlite, UnsupportedBagError, "sqlite3")

    packed = _closed_bag(tmp_path, "packed")
    meta = yaml.safe_load((packed / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"].update(compression_mode="FILE", compression_format="zstd")
    (packed / "metadata.yaml").write_text(yaml.safe_dump(meta))
    bags["file compression"] = (packed, UnsupportedBagError, "decompress it first")

    lost = _closed_bag(tmp_path, "lost")
    (lost / "lost_0.mcap").unlink()
    bags["listed file missing"] = (lost, BagFormatError, "missing")

    garbage = _closed_bag(tmp_path, "garbage")
    (garbage / "metadata.yaml").write_text("just: [a, list\n")
    bags["broken metadata"] = (garbage, BagFormatError, "metadata.yaml")
    return bags


@pytest.mark.slow
def test_bad_bags_raise_specific_errors_and_the_cli_says_so_in_one_line(tmp_path):
    for what, (path, error, text) in _bad_bags(tmp_path).items():
        with pytest.raises(error, match=text):
            Bag(path).check()
        result = _cli("info", str(path))
        assert result.returncode == 1, (what, result.stdout, result.stderr)
        assert "Traceback" not in result.stderr, what
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("[ERROR] [ros2bag]: "), (what, result.stderr)
        assert text in lines[0], (what, lines[0])


def test_a_corrupt_chunk_is_also_caught_while_reading_messages(tmp_path):
    path, _, _ = _bad_bags(tmp_path)["corrupt chunk"]
    with pytest.raises(BagFormatError, match="corrupt"):
        for _ in Bag(path).messages():
            pass
