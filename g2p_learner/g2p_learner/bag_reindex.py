"""Repair a bag whose recorder was killed: rewrite its MCAP files whole, and its metadata.

A recorder killed outright (``kill -9``, power loss) leaves MCAP files without summary and
footer, perhaps ending inside a record, and a ``metadata.yaml`` that is stale (the counts of
its last rewrite) or missing. :mod:`g2p_learner.bag_reader` reads such a bag, but outside
readers (``rosbags``, the ``mcap`` library's seeking reader, Foxglove) need the summary and
footer. :func:`reindex` gives them back:

1. each MCAP file of the folder is read from the start, record by record, up to its last
   complete record (chunks are checked against their CRC);
2. a file closed properly (footer, closing magic and a summary) is left as it is; any other
   is written again, in full, to a temporary file beside it (``.<name>.reindex-tmp``) with
   the same schemas, channels (their metadata too: ``offered_qos_profiles``), messages, log
   and publish times and sequence numbers, then a summary and a footer; the temporary file
   is synced and renamed over the original, so if reindexing is itself killed the original
   is still there, untouched;
3. ``metadata.yaml`` is written (atomically) from what the files hold: per-topic counts,
   times, files, the QoS of each channel; ``custom_data`` and ``ros_distro`` of the old
   metadata are kept when it can be read.

A file that a live writer holds (the project's recorder locks its file with ``flock`` while
writing) is refused: stop that recorder first. rosbag2's own recorder takes no such lock, so
do not reindex a bag that ``ros2 bag record`` is still writing.

What cannot be recovered is said in the report: the bytes of an incomplete last record (a
cut) are dropped; a corrupt record (bad CRC, bad opcode) stops the reading there, and the
original file is then kept beside the new one as ``<name>.mcap.orig`` (nothing is lost).

``ros2 bag reindex BAG`` (:mod:`g2p_learner.bag_cli`) calls :func:`reindex`; so does the
recorder when it is started on the folder of a bag left unfinished. No rclpy import here.
"""
from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import os
import struct
from collections.abc import Iterator
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, IndexType, Writer

from g2p_learner import bag_format
from g2p_learner.bag_reader import MAGIC, BagError, BagFormatError, BagNotFoundError, FileScan, _FileReader

LIBRARY = "g2p_learner.bag_reindex (mcap-python)"
TMP_SUFFIX = ".reindex-tmp"
BACKUP_SUFFIX = ".orig"
_FOOTER_BYTES = 9 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc
_COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


@dataclasses.dataclass(frozen=True)
class FileReport:
    """What reindexing did to one MCAP file."""

    path: Path
    was_closed: bool
    """True if the file had its footer, closing magic and summary (left as it was)."""
    rewritten: bool
    messages: int
    dropped_bytes: int
    """Bytes after the last complete record, not recovered."""
    problem: str | None
    """Why reading stopped early, None if the file was read to its end."""
    backup: Path | None
    """The original, kept because it held a corrupt record; None otherwise."""


@dataclasses.dataclass(frozen=True)
class ReindexReport:
    """What a bag holds after reindexing."""

    folder: Path
    files: list[FileReport]
    metadata: bag_format.BagMetadata
    metadata_was: int | None
    """The message count the old metadata.yaml gave, None if it was missing or unreadable."""

    @property
    def message_count(self) -> int:
        return self.metadata.message_count

    def text(self) -> str:
        """One line per file and one for the metadata, for a user."""
        lines = []
        for f in self.files:
            if f.rewritten:
                line = f"{f.path.name}: rewritten with summary and footer, {f.messages} messages"
                if f.problem:
                    line += f"; {f.dropped_bytes} byte(s) at the end not recovered ({f.problem})"
                if f.backup:
                    line += f"; original kept as {f.backup.name}"
            else:
                line = f"{f.path.name}: closed properly, {f.messages} messages, left as it was"
            lines.append(line)
        was = "missing or unreadable" if self.metadata_was is None else f"said {self.metadata_was}"
        lines.append(f"{bag_format.METADATA_FILE} written: {self.message_count} messages on "
                     f"{len(self.metadata.topics)} topics (it {was})")
        return "\n".join(lines)


def file_closed(path: Path) -> bool:
    """True if an MCAP file ends with a footer and the closing magic (cheap: reads the tail only)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size < 8 + _FOOTER_BYTES + 8:
            return False
        with open(path, "rb") as f:
            if f.read(8) != MAGIC:
                return False
            f.seek(size - _FOOTER_BYTES - 8)
            tail = f.read(_FOOTER_BYTES + 8)
    except OSError:
        return False
    opcode, length = struct.unpack_from("<BQ", tail)
    return opcode == 0x02 and length == _FOOTER_BYTES - 9 and tail[-8:] == MAGIC


def bag_files(folder: Path) -> list[Path]:
    """The bag's MCAP files: those metadata.yaml lists, then any other ``*.mcap`` of the folder."""
    folder = Path(folder)
    names: list[str] = []
    try:
        names = [n for n in bag_format.read_metadata(folder).relative_file_paths if (folder / n).is_file()]
    except (OSError, bag_format.MetadataError, UnicodeDecodeError):
        pass
    for p in sorted(folder.glob("*.mcap"), key=_file_order):
        if p.name not in names:
            names.append(p.name)
    return [folder / n for n in names]


def _file_order(path: Path) -> tuple[int, str]:
    """``name_10.mcap`` after ``name_9.mcap``."""
    stem = path.stem
    index = stem.rsplit("_", 1)[-1]
    return (int(index) if index.isdigit() else -1, path.name)


def needs_reindex(folder: Path) -> bool:
    """True if the folder holds MCAP files of which one at least was not closed properly."""
    files = sorted(Path(folder).glob("*.mcap"))
    return bool(files) and not all(file_closed(f) for f in files)


def _has_summary(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:  # the mcap reader raises assorted errors on a damaged file
        return False


@dataclasses.dataclass
class _Channels:
    """Topic metadata gathered over the files."""

    channels: dict[str, Channel] = dataclasses.field(default_factory=dict)
    schemas: dict[str, Schema] = dataclasses.field(default_factory=dict)
    counts: dict[str, int] = dataclasses.field(default_factory=dict)

    def note(self, ch: Channel, schema: Schema | None) -> None:
        if ch.topic not in self.channels:
            self.channels[ch.topic] = ch
            if schema is not None:
                self.schemas[ch.topic] = schema
        self.counts.setdefault(ch.topic, 0)

    def merge(self, other: _Channels) -> None:
        for topic, ch in other.channels.items():
            self.note(ch, other.schemas.get(topic))
            self.counts[topic] += other.counts.get(topic, 0)


def _rewrite(path: Path, gathered: _Channels, compression: str, chunk_size_bytes: int,
             ros_distro: str) -> tuple[FileScan, Path]:
    """Copy the readable records of ``path`` into a new, complete MCAP file; return the scan and the file."""
    tmp = path.with_name(f".{path.name}{TMP_SUFFIX}")
    try:
        return _rewrite_to(path, tmp, gathered, compression, chunk_size_bytes, ros_distro), tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _rewrite_to(path: Path, tmp: Path, gathered: _Channels, compression: str, chunk_size_bytes: int,
                ros_distro: str) -> FileScan:
    reader = _FileReader(path)
    scan = FileScan(path=path, size=0)
    with open(tmp, "wb") as out:
        writer = Writer(out, chunk_size=chunk_size_bytes, compression=_COMPRESSIONS[compression],
                        index_types=IndexType.ALL, enable_crcs=True)
        writer.start(profile="ros2", library=LIBRARY)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}

        def channel_id(old_id: int) -> int:
            new = channel_ids.get(old_id)
            if new is not None:
                return new
            ch = reader.channels.get(old_id)
            if ch is None:
                raise BagFormatError(f"{path}: a message on channel {old_id}, which the file never declares: "
                                     f"the file is corrupt")
            schema = reader.schemas.get(ch.schema_id)
            sid = 0
            if schema is not None:
                sid = schema_ids.get(schema.id)
                if sid is None:
                    sid = schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            new = channel_ids[old_id] = writer.register_channel(ch.topic, ch.message_encoding, sid,
                                                                dict(ch.metadata))
            gathered.note(ch, schema)
            return new

        with open(path, "rb") as head:
            start = head.read(len(MAGIC))
        cut_in_magic = len(start) < len(MAGIC) and MAGIC.startswith(start)  # killed as it began
        if cut_in_magic:
            scan.size = len(start)
            scan.problem = f"{len(start)} byte(s) of the opening magic only"
        for batch in () if cut_in_magic else reader.batches(scan):
            for msg in batch:
                _copy(writer, channel_id(msg.channel_id), msg)
                topic = reader.channels[msg.channel_id].topic
                gathered.counts[topic] = gathered.counts.get(topic, 0) + 1
                scan.counts[topic] = scan.counts.get(topic, 0) + 1
                t = msg.log_time
                scan.first_ns = t if scan.first_ns is None else min(scan.first_ns, t)
                scan.last_ns = t if scan.last_ns is None else max(scan.last_ns, t)
        for old_id in reader.channels:  # channels that never got a message are kept too
            channel_id(old_id)
        writer.add_metadata("rosbag2", {"ROS_DISTRO": ros_distro})
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    return scan


def _copy(writer: Writer, cid: int, msg: Message) -> None:
    writer.add_message(cid, log_time=msg.log_time, data=msg.data, publish_time=msg.publish_time,
                       sequence=msg.sequence)


def _scan_closed(path: Path, gathered: _Channels) -> FileScan:
    reader = _FileReader(path)
    scan = FileScan(path=path, size=0)
    for batch in reader.batches(scan):
        for msg in batch:
            ch = reader.channels.get(msg.channel_id)
            if ch is None:
                raise BagFormatError(f"{path}: a message on channel {msg.channel_id}, which the file never "
                                     f"declares: the file is corrupt")
            gathered.note(ch, reader.schemas.get(ch.schema_id))
            gathered.counts[ch.topic] += 1
            scan.counts[ch.topic] = scan.counts.get(ch.topic, 0) + 1
            t = msg.log_time
            scan.first_ns = t if scan.first_ns is None else min(scan.first_ns, t)
            scan.last_ns = t if scan.last_ns is None else max(scan.last_ns, t)
    for ch in reader.channels.values():
        gathered.note(ch, reader.schemas.get(ch.schema_id))
    return scan


class BagInUseError(BagError):
    """A file of the bag is held by a live writer (a recorder still running)."""


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold the writer's lock on ``path`` while reindexing it; refuse if a live writer holds it."""
    with open(path, "rb") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BagInUseError(f"{path} is being written by a running recorder (it holds the file's lock): stop "
                                f"that recorder (Ctrl-C closes the bag properly), then reindex if it is still "
                                f"needed") from None
        yield


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def reindex(folder: Path | str, compression: str = "zstd", chunk_size_bytes: int = 786_432) -> ReindexReport:
    """Rewrite a bag's unfinished MCAP files whole and its ``metadata.yaml`` from what they hold.

    Args:
        folder: the bag folder.
        compression: chunk compression of rewritten files, ``zstd``, ``lz4`` or ``none``.
        chunk_size_bytes: uncompressed bytes per chunk of rewritten files.

    Returns:
        What each file held and the metadata written.

    Raises:
        BagNotFoundError: if ``folder`` is not a folder or holds no MCAP file.
        BagFormatError: if a file is not MCAP, or cannot be read or written.
        BagInUseError: if a running recorder still writes a file of the bag.
        ValueError: on a bad compression or chunk size.
    """
    folder = Path(folder)
    if compression not in _COMPRESSIONS:
        raise ValueError(f"compression must be one of {', '.join(_COMPRESSIONS)}, got {compression!r}")
    if chunk_size_bytes < 1024:
        raise ValueError(f"chunk_size_bytes must be >= 1024, got {chunk_size_bytes}")
    if not folder.is_dir():
        raise BagNotFoundError(f"no bag folder at {folder}: give the bag's folder (the one that holds the .mcap "
                               f"files)")
    old: bag_format.BagMetadata | None
    try:
        old = bag_format.read_metadata(folder)
    except (OSError, bag_format.MetadataError, UnicodeDecodeError):
        old = None
    if old is not None and (old.storage_identifier or "mcap") != "mcap":
        raise BagFormatError(f"bag {folder} uses the {old.storage_identifier!r} storage; only mcap is reindexed "
                             f"here")
    files = bag_files(folder)
    if not files:
        raise BagNotFoundError(f"{folder} holds no .mcap file: nothing to reindex")
    ros_distro = (old.ros_distro if old is not None and old.ros_distro else "jazzy")
    gathered = _Channels()
    reports: list[FileReport] = []
    infos: list[bag_format.FileInfo] = []
    for path in files:
        try:
            with _locked(path):
                scan, report = _reindex_file(path, gathered, compression, chunk_size_bytes, ros_distro, folder)
        except BagError:
            raise
        except OSError as exc:
            raise BagFormatError(f"cannot reindex {path}: {exc}") from None
        reports.append(report)
        infos.append(bag_format.FileInfo(path.name, scan.first_ns or 0,
                                         (scan.last_ns - scan.first_ns) if scan.first_ns is not None else 0,
                                         scan.message_count))
    meta = _metadata(gathered, infos, old, ros_distro)
    bag_format.write_metadata(folder, meta)
    _fsync_dir(folder)
    return ReindexReport(folder=folder, files=reports, metadata=meta,
                         metadata_was=old.message_count if old is not None else None)


def _reindex_file(path: Path, gathered: _Channels, compression: str, chunk_size_bytes: int, ros_distro: str,
                  folder: Path) -> tuple[FileScan, FileReport]:
    """Leave a closed file as it is, rewrite any other; return its scan and report."""
    if file_closed(path) and _has_summary(path):
        mine = _Channels()
        scan = _scan_closed(path, mine)
        if scan.problem is None:
            gathered.merge(mine)
            return scan, FileReport(path, True, False, scan.message_count, 0, None, None)
    scan, tmp = _rewrite(path, gathered, compression, chunk_size_bytes, ros_distro)
    backup = None
    if scan.corrupt:
        backup = path.with_name(path.name + BACKUP_SUFFIX)
        if backup.exists():
            backup.unlink()
        os.link(path, backup)
    os.replace(tmp, path)
    _fsync_dir(folder)
    dropped = scan.size - scan.readable_bytes if scan.problem else 0
    return scan, FileReport(path, False, True, scan.message_count, dropped, scan.problem, backup)


def _metadata(gathered: _Channels, infos: list[bag_format.FileInfo], old: bag_format.BagMetadata | None,
              ros_distro: str) -> bag_format.BagMetadata:
    """Metadata of what the files hold; each topic's QoS is its channel's (rosbags pairs them by it)."""
    topics = []
    for name, ch in gathered.channels.items():
        known = old.topic(name) if old is not None else None
        schema = gathered.schemas.get(name)
        try:
            profiles = bag_format.parse_qos_profiles(ch.metadata.get("offered_qos_profiles", ""))
        except bag_format.MetadataError:
            profiles = []
        if not profiles and known is not None:
            profiles = known.offered_qos_profiles
        type_hash = ch.metadata.get("topic_type_hash", "") or (known.type_description_hash if known else "")
        type_name = schema.name if schema is not None else (known.type if known else "")
        topics.append(bag_format.TopicInfo(name=name, type=type_name, offered_qos_profiles=profiles,
                                           type_description_hash=type_hash,
                                           serialization_format=ch.message_encoding or "cdr",
                                           message_count=gathered.counts.get(name, 0)))
    counted = [f for f in infos if f.message_count]
    start = min((f.starting_time_ns for f in counted), default=0)
    end = max((f.starting_time_ns + f.duration_ns for f in counted), default=0)
    custom = dict(old.custom_data) if old is not None else {}
    return bag_format.BagMetadata(
        topics=topics, files=infos, starting_time_ns=start, duration_ns=end - start,
        message_count=sum(f.message_count for f in infos), storage_identifier="mcap", ros_distro=ros_distro,
        custom_data=custom)
