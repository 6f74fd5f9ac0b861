"""Read a rosbag2 MCAP bag, including one whose recorder was killed before closing it.

A bag is a folder with ``metadata.yaml`` and MCAP files, or a bare ``.mcap`` file (as
``ros2 bag play`` accepts). The files are read from the start, record by record, so a file
without summary and footer (a recorder killed outright) is read up to its last complete
record; nothing here needs the summary section. Chunks are checked against their CRC.

What the file holds is compared with what ``metadata.yaml`` says:

- the file holds at least what the metadata says: fine. After a ``kill -9`` the metadata is
  the recorder's last provisional one and says less; the file's own contents are used (the
  counts, topics and times the info and the replay show are those of the file) and a
  warning says the bag was not closed;
- the file holds less than the metadata says, a chunk fails its CRC or does not decompress,
  or the file is not MCAP: the bag is truncated or corrupt and :class:`BagFormatError`
  says where. For a bare ``.mcap`` file (no metadata to compare with), a file that ends
  inside a record is reported as truncated.

No rclpy import here (decoding, in :func:`decode`, imports ``rclpy.serialization`` lazily).
"""
from __future__ import annotations

import dataclasses
import heapq
import io
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import breakup_chunk

from g2p_learner import bag_format, msg_defs

MAGIC = b"\x89MCAP0\r\n"
_KNOWN_OPCODES = {int(op) for op in Opcode}


class BagError(Exception):
    """A bag that cannot be read as asked; the message says why and what to do."""


class BagNotFoundError(BagError):
    """No bag at the given path."""


class BagFormatError(BagError):
    """A truncated or corrupt bag, or one that is not a rosbag2 MCAP bag."""


class UnsupportedBagError(BagError):
    """A bag in a storage format or serialization this reader does not handle."""


@dataclasses.dataclass(frozen=True)
class BagMessage:
    """One message as stored: serialized bytes and its two times (ns)."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclasses.dataclass
class FileScan:
    """What one MCAP file holds, read from the start."""

    path: Path
    size: int
    complete: bool = False
    """True if the file ends with a footer and the closing magic (closed properly)."""
    readable_bytes: int = 0
    """Bytes up to the end of the last complete record."""
    problem: str | None = None
    """Why reading stopped early (an incomplete or corrupt record), None if it did not."""
    corrupt: bool = False
    """True if the problem is corruption (bad CRC, bad record), not an end cut short."""
    counts: dict[str, int] = dataclasses.field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int | None = None
    channels: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """topic -> {"type", "encoding", "metadata", "definition"} from the file's channels."""
    chunks: int = 0

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


class _CutError(Exception):
    """Reading stopped at a record that is incomplete or corrupt."""

    def __init__(self, message: str, corrupt: bool) -> None:
        super().__init__(message)
        self.corrupt = corrupt


def _records(stream: io.BufferedReader, size: int, scan: FileScan) -> Iterator[tuple[int, int, bytes]]:
    """(offset, opcode, body) of the file's top-level records; stops at the footer or a cut."""
    if stream.read(8) != MAGIC:
        raise BagFormatError(f"{scan.path} is not an MCAP file (bad magic bytes): give a rosbag2 bag recorded "
                             f"with the mcap storage")
    pos = 8
    scan.readable_bytes = pos
    while True:
        head = stream.read(9)
        if not head:
            return  # ends at a record boundary, without footer
        if len(head) < 9:
            raise _CutError(f"{size - pos} byte(s) of an incomplete record at offset {pos}", corrupt=False)
        opcode, length = struct.unpack("<BQ", head)
        if opcode not in _KNOWN_OPCODES and opcode < 0x80:
            raise _CutError(f"an invalid record (opcode 0x{opcode:02x}) at offset {pos}", corrupt=True)
        if length > size - pos - 9:
            raise _CutError(f"an incomplete {_opname(opcode)} record at offset {pos} ({length} bytes announced, "
                       f"{size - pos - 9} left)", corrupt=False)
        body = stream.read(length)
        yield pos, opcode, body
        pos += 9 + length
        scan.readable_bytes = pos
        if opcode == Opcode.FOOTER:
            if stream.read(8) == MAGIC:
                scan.complete = True
                scan.readable_bytes = pos + 8
                return
            raise _CutError(f"a footer at offset {pos - 9 - length} not followed by the closing magic", corrupt=False)


def _opname(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"0x{opcode:02x}"


def _inner(opcode: int, body: bytes) -> Any:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if opcode == Opcode.CHUNK:
        return Chunk.read(stream)
    if opcode == Opcode.FOOTER:
        return Footer.read(stream)
    return None


class _FileReader:
    """Reads one file linearly; keeps schemas and channels as they come."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}

    def _note(self, rec: Any, scan: FileScan) -> None:
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
            schema = self.schemas.get(rec.schema_id)
            scan.channels.setdefault(rec.topic, {
                "type": schema.name if schema else "",
                "encoding": rec.message_encoding,
                "schema_encoding": schema.encoding if schema else "",
                "metadata": dict(rec.metadata),
                "definition": schema.data.decode(errors="replace") if schema else "",
            })

    def batches(self, scan: FileScan) -> Iterator[list[Message]]:
        """Messages in file order, one list per chunk (or per top-level message)."""
        size = self.path.stat().st_size
        scan.size = size
        with open(self.path, "rb") as stream:
            try:
                for pos, opcode, body in _records(stream, size, scan):
                    try:
                        rec = _inner(opcode, body)
                        if isinstance(rec, Chunk):
                            inner = breakup_chunk(rec, validate_crc=True)
                        else:
                            inner = [rec] if rec is not None else []
                    except Exception as exc:  # any decode failure of a record is corruption
                        raise _CutError(f"a corrupt {_opname(opcode)} record at offset {pos} "
                                   f"({type(exc).__name__}: {exc})", corrupt=True) from None
                    if isinstance(rec, Chunk):
                        scan.chunks += 1
                    batch = []
                    for r in inner:
                        if isinstance(r, Message):
                            batch.append(r)
                        else:
                            self._note(r, scan)
                    if batch:
                        yield batch
            except _CutError as cut:
                scan.problem = str(cut)
                scan.corrupt = cut.corrupt


def _topic_of(reader: _FileReader, msg: Message) -> tuple[str, str]:
    ch = reader.channels.get(msg.channel_id)
    if ch is None:
        raise BagFormatError(f"{reader.path}: a message on channel {msg.channel_id}, which the file never "
                             f"declares: the file is corrupt")
    schema = reader.schemas.get(ch.schema_id)
    return ch.topic, schema.name if schema else ""


def scan_file(path: Path) -> FileScan:
    """Read a whole file and count what it holds (checks every chunk's CRC)."""
    scan = FileScan(path=Path(path), size=0)
    reader = _FileReader(scan.path)
    for batch in reader.batches(scan):
        for msg in batch:
            topic, _ = _topic_of(reader, msg)
            scan.counts[topic] = scan.counts.get(topic, 0) + 1
            t = msg.log_time
            scan.first_ns = t if scan.first_ns is None else min(scan.first_ns, t)
            scan.last_ns = t if scan.last_ns is None else max(scan.last_ns, t)
    return scan


@dataclasses.dataclass
class BagCheck:
    """The outcome of reading a whole bag: its real contents and what is wrong with it."""

    metadata: bag_format.BagMetadata
    """Metadata describing what the files hold (the metadata.yaml's topic QoS and hashes kept)."""
    files: list[FileScan]
    warnings: list[str]
    closed: bool
    """True if every file was closed properly (summary and footer written)."""

    @property
    def size_bytes(self) -> int:
        return sum(f.size for f in self.files)


class Bag:
    """A bag on disk.

    Args:
        path: the bag folder (with ``metadata.yaml``) or a bare ``.mcap`` file.

    Raises:
        BagNotFoundError: nothing at ``path``, or a folder without ``metadata.yaml``.
        BagFormatError: a ``metadata.yaml`` that is not rosbag2 metadata, or a listed file missing.
        UnsupportedBagError: a storage other than MCAP.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.metadata: bag_format.BagMetadata | None = None
        if self.path.is_dir():
            meta_path = self.path / bag_format.METADATA_FILE
            if not meta_path.is_file():
                mcaps = sorted(self.path.glob("*.mcap"))
                hint = (f"; to read its MCAP file anyway, give the file itself ({mcaps[0]})" if mcaps else "")
                raise BagNotFoundError(f"{self.path} has no {bag_format.METADATA_FILE}: not a rosbag2 bag{hint}")
            try:
                self.metadata = bag_format.read_metadata(self.path)
            except (bag_format.MetadataError, OSError, UnicodeDecodeError) as exc:
                raise BagFormatError(f"cannot read {meta_path}: {exc}") from None
            storage = self.metadata.storage_identifier or "mcap"
            if storage != "mcap":
                raise UnsupportedBagError(
                    f"bag {self.path} uses the {storage!r} storage; only mcap is read here (convert it with "
                    f"`ros2 bag convert` on a full ROS 2 install)")
            mode = (self.metadata.compression_mode or "").upper()
            if mode not in ("", "NONE"):
                raise UnsupportedBagError(
                    f"bag {self.path} uses rosbag2's {mode.lower()} compression "
                    f"({self.metadata.compression_format or 'unknown format'}); this reader reads plain MCAP "
                    f"files (their chunks may be compressed): decompress it first (`ros2 bag decompress` on a "
                    f"full ROS 2 install, or `zstd -d` on each file for file compression, then fix metadata.yaml)")
            names = self.metadata.relative_file_paths or [p.name for p in sorted(self.path.glob("*.mcap"))]
            self.files = [self.path / n for n in names]
            missing = [str(p) for p in self.files if not p.is_file()]
            if missing:
                raise BagFormatError(f"bag {self.path}: metadata.yaml lists {', '.join(missing)}, which "
                                     f"{'is' if len(missing) == 1 else 'are'} missing")
            if not self.files:
                raise BagFormatError(f"bag {self.path} lists no storage file and holds no .mcap file")
        elif self.path.is_file():
            if self.path.suffix != ".mcap":
                raise UnsupportedBagError(f"{self.path} is not an .mcap file: give a rosbag2 bag folder or an "
                                          f".mcap file")
            self.files = [self.path]
        else:
            raise BagNotFoundError(f"no bag at {self.path}: give a bag folder (with metadata.yaml) or an .mcap file")
        self._check: BagCheck | None = None

    # ------------------------------------------------------------------------ check
    def check(self) -> BagCheck:
        """Read every file, compare with the metadata; return contents and warnings.

        Raises:
            BagFormatError: if the bag is truncated or corrupt (see the module docstring).
            UnsupportedBagError: if a topic is not CDR-serialized.
        """
        if self._check is not None:
            return self._check
        scans = []
        for f in self.files:
            try:
                scans.append(scan_file(f))
            except OSError as exc:
                raise BagFormatError(f"cannot read {f}: {exc}") from None
        warnings: list[str] = []
        meta = self.metadata
        for s in scans:
            if s.corrupt:
                raise BagFormatError(f"{s.path} is corrupt: reading stopped at {s.problem}, after "
                                     f"{s.message_count} readable messages")
        counts: dict[str, int] = {}
        for s in scans:
            for t, n in s.counts.items():
                counts[t] = counts.get(t, 0) + n
        if meta is not None:
            short = {t.name: (t.message_count, counts.get(t.name, 0)) for t in meta.topics
                     if counts.get(t.name, 0) < t.message_count}
            if short:
                detail = ", ".join(f"{name}: {have} of {want}" for name, (want, have) in sorted(short.items()))
                where = "; ".join(f"{s.path.name} stops at {s.problem}" for s in scans if s.problem) or \
                        "the files end early"
                raise BagFormatError(f"bag {self.path} is truncated: it holds fewer messages than metadata.yaml "
                                     f"says ({detail}); {where}")
        elif any(s.problem for s in scans):
            s = next(s for s in scans if s.problem)
            raise BagFormatError(f"{s.path} is truncated: it ends with {s.problem}, after {s.message_count} "
                                 f"readable messages")
        closed = all(s.complete for s in scans)
        if not closed:
            tail = "; ".join(f"{s.path.name}: {s.problem} (ignored)" for s in scans if s.problem)
            said = f" (metadata.yaml says {meta.message_count} messages)" if meta is not None else ""
            warnings.append(f"bag {self.path} was not closed properly (recorder killed?): read {sum(counts.values())} "
                            f"messages from its files{said}" + (f"; {tail}" if tail else ""))
        elif meta is not None and sum(counts.values()) != meta.message_count:
            warnings.append(f"bag {self.path}: metadata.yaml says {meta.message_count} messages, the files hold "
                            f"{sum(counts.values())}; using the files")
        self._check = BagCheck(metadata=self._contents(scans, counts), files=scans, warnings=warnings, closed=closed)
        return self._check

    def _contents(self, scans: list[FileScan], counts: dict[str, int]) -> bag_format.BagMetadata:
        """Metadata of what the files hold; QoS and hashes from metadata.yaml where it has them."""
        meta = self.metadata
        topics: list[bag_format.TopicInfo] = []
        seen: set[str] = set()
        channel_info: dict[str, dict[str, Any]] = {}
        for s in scans:
            for topic, ch in s.channels.items():
                channel_info.setdefault(topic, ch)
        for name in ([t.name for t in meta.topics] if meta is not None else []) + list(channel_info):
            if name in seen:
                continue
            seen.add(name)
            known = meta.topic(name) if meta is not None else None
            ch = channel_info.get(name)
            if ch is not None and ch["encoding"] != "cdr":
                raise UnsupportedBagError(f"topic {name} is stored as {ch['encoding']!r}; only cdr is played here")
            if known is not None:
                info = dataclasses.replace(known, message_count=counts.get(name, 0))
                if not info.offered_qos_profiles and ch is not None:
                    info.offered_qos_profiles = _channel_qos(ch)
            else:
                info = bag_format.TopicInfo(
                    name=name, type=ch["type"], offered_qos_profiles=_channel_qos(ch),
                    type_description_hash=ch["metadata"].get("topic_type_hash", ""),
                    message_count=counts.get(name, 0))
            topics.append(info)
        firsts = [s.first_ns for s in scans if s.first_ns is not None]
        lasts = [s.last_ns for s in scans if s.last_ns is not None]
        start = min(firsts) if firsts else 0
        files = [bag_format.FileInfo(s.path.name, s.first_ns or 0,
                                     (s.last_ns - s.first_ns) if s.first_ns is not None else 0, s.message_count)
                 for s in scans]
        return bag_format.BagMetadata(
            topics=topics, files=files, starting_time_ns=start,
            duration_ns=(max(lasts) - start) if lasts else 0, message_count=sum(counts.values()),
            storage_identifier="mcap", ros_distro=(meta.ros_distro if meta is not None else ""),
            custom_data=dict(meta.custom_data) if meta is not None else {})

    # --------------------------------------------------------------------- messages
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """The bag's messages in log-time order (file by file merged; each chunk sorted).

        Args:
            topics: only these topics; None for all.

        Raises:
            BagFormatError: on corruption met while reading.
        """
        wanted = None if topics is None else set(topics)
        streams = [self._file_messages(f, wanted) for f in self.files]
        if len(streams) == 1:
            yield from streams[0]
        else:
            yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)

    def _file_messages(self, path: Path, wanted: set[str] | None) -> Iterator[BagMessage]:
        reader = _FileReader(path)
        scan = FileScan(path=path, size=0)
        n = 0
        for batch in reader.batches(scan):
            out = []
            for msg in batch:
                topic, type_name = _topic_of(reader, msg)
                if wanted is not None and topic not in wanted:
                    continue
                out.append(BagMessage(topic, type_name, msg.data, msg.log_time, msg.publish_time))
            out.sort(key=lambda m: m.log_time_ns)
            n += len(out)
            yield from out
        if scan.corrupt:
            raise BagFormatError(f"{path} is corrupt: reading stopped at {scan.problem}, after {n} messages")


def _channel_qos(ch: dict[str, Any]) -> list[dict[str, Any]]:
    try:
        return bag_format.parse_qos_profiles(ch["metadata"].get("offered_qos_profiles", ""))
    except bag_format.MetadataError:
        return []


def decode(message: BagMessage) -> Any:
    """Deserialize a message into its ROS Python class.

    Raises:
        msg_defs.UnknownTypeError: if the type is not installed here.
        BagFormatError: if the bytes do not deserialize as that type.
    """
    from rclpy.serialization import deserialize_message

    cls = msg_defs.import_message_type(message.type)
    try:
        return deserialize_message(message.data, cls)
    except Exception as exc:  # the C deserializer raises assorted errors on bad bytes
        raise BagFormatError(f"a {message.type} message on {message.topic} at {message.log_time_ns} ns does not "
                             f"deserialize: {exc}") from None
