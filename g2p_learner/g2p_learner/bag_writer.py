"""Write a rosbag2 bag (``metadata.yaml`` + one MCAP file) from serialized messages.

:class:`BagWriter` takes CDR bytes from any thread (the recorder's DDS callbacks) and hands
them through a bounded queue to its own writer thread, so a callback never waits for the
disk. When the queue is full a message is dropped and counted, never blocked on.

The MCAP file is laid out as rosbag2 writes it: profile ``ros2``, one ``ros2msg`` schema per
type with the full definition, one ``cdr`` channel per topic whose metadata carries
``offered_qos_profiles`` (the same YAML as ``metadata.yaml``), zstd-compressed chunks with
message indexes, and at close the summary (schemas, channels, statistics, chunk indexes) and
the footer.

Surviving ``kill -9``: the writer thread closes a chunk when it holds ``chunk_size_bytes`` or
when its oldest message is ``flush_period_s`` old, and writes it to the file in one go (the
file object buffers more than a chunk, so nothing reaches the file between chunks). Having
written what was queued, it lets the next messages gather for ``gather_period_s`` (5 ms)
before it looks again: one wake-up for many messages. A
process killed outright leaves a file that ends after its last complete chunk: no summary,
no footer, but every chunk readable from the start (:mod:`g2p_learner.bag_reader` does).
The MCAP file is locked (``flock``) while it is written, so that ``ros2 bag reindex``
(:mod:`g2p_learner.bag_reindex`) never rewrites a file a live recorder still writes to.
``metadata.yaml`` is written when the bag opens, rewritten (atomically) after chunks at most
every ``metadata_period_s``, and written for good at close; its counts are always those of
messages already in the file, so after a kill it says less than the file holds, never more.

No rclpy import here.
"""
from __future__ import annotations

import dataclasses
import fcntl
import os
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, IndexType, Writer

from g2p_learner import bag_format, msg_defs

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log and publish time
LIBRARY = "g2p_learner.bag_writer (mcap-python)"


class BagWriteError(RuntimeError):
    """The bag cannot be written (folder exists, disk error); the message says what to do."""


class OutputExistsError(BagWriteError):
    """The output folder exists already; nothing in it is touched."""


@dataclasses.dataclass(frozen=True)
class WriterConfig:
    """How the bag is written.

    Attributes:
        chunk_size_bytes: a chunk is closed once its messages hold this many bytes.
        flush_period_s: ... or once its oldest message is this old (wall time); bounds what
            a kill -9 can lose.
        compression: chunk compression, ``zstd``, ``lz4`` or ``none``.
        max_queue: messages waiting for the writer thread beyond which new ones are dropped.
        metadata_period_s: shortest wall time between rewrites of ``metadata.yaml``.
        gather_period_s: once the writer thread has written what was queued, it waits this long
            before it looks again, so that it wakes once for many messages instead of once for
            each (a wake-up of the thread costs more than writing a message). A kill -9 can lose
            up to ``flush_period_s`` plus this.
        ros_distro: written to the metadata.
        fsync_on_close: fsync the MCAP file and the metadata at close.
    """

    chunk_size_bytes: int = 786_432
    flush_period_s: float = 1.0
    compression: str = "zstd"
    max_queue: int = 100_000
    metadata_period_s: float = 1.0
    gather_period_s: float = 0.005
    ros_distro: str = "jazzy"
    fsync_on_close: bool = True

    def check(self) -> None:
        """Raises ValueError with the reason if a setting is out of range."""
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {self.compression!r}")
        if not 1024 <= self.chunk_size_bytes <= 1 << 30:
            raise ValueError(f"chunk_size_bytes must be in [1024, 2^30], got {self.chunk_size_bytes}")
        if not 0.01 <= self.flush_period_s <= 3600:
            raise ValueError(f"flush_period_s must be in [0.01, 3600] s, got {self.flush_period_s}")
        if not 1 <= self.max_queue <= 10_000_000:
            raise ValueError(f"max_queue must be in [1, 10^7], got {self.max_queue}")
        if not 0 <= self.metadata_period_s <= 3600:
            raise ValueError(f"metadata_period_s must be in [0, 3600] s, got {self.metadata_period_s}")
        if not 0 <= self.gather_period_s <= min(0.1, self.flush_period_s):
            raise ValueError(f"gather_period_s must be in [0, min(0.1, flush_period_s)] s, got {self.gather_period_s}")


@dataclasses.dataclass
class TopicCounts:
    """Per-topic figures of a writer."""

    written: int = 0
    dropped: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclasses.dataclass(frozen=True)
class WriterSummary:
    """What a closed bag holds and what was lost on the way."""

    folder: Path
    mcap_path: Path
    message_count: int
    dropped: int
    per_topic: dict[str, TopicCounts]
    chunks: int
    bytes: int
    error: str | None


class BagWriter:
    """A bag being written.

    Args:
        folder: the bag folder to create; it must not exist (its parents are created).
        config: writer settings.
        custom_data: written to ``metadata.yaml``'s ``custom_data`` (string to string).

    Raises:
        OutputExistsError: if ``folder`` exists.
        BagWriteError: if the folder or file cannot be created.
        ValueError: on bad settings.
    """

    def __init__(self, folder: Path | str, config: WriterConfig | None = None,
                 custom_data: Mapping[str, str] | None = None) -> None:
        self.config = config or WriterConfig()
        self.config.check()
        self.folder = Path(folder)
        if self.folder.exists():
            raise OutputExistsError(
                f"output folder {self.folder} exists already: choose another output (-o) or move it away; "
                f"nothing in it was touched")
        try:
            self.folder.parent.mkdir(parents=True, exist_ok=True)
            self.folder.mkdir()
        except FileExistsError:
            raise OutputExistsError(f"output folder {self.folder} appeared while opening it: choose another output") \
                from None
        except OSError as exc:
            raise BagWriteError(f"cannot create the bag folder {self.folder}: {exc}") from None
        self.mcap_path = self.folder / f"{self.folder.name}_0.mcap"
        try:
            # Exclusive create: never overwrite. The buffer holds more than a chunk so that a
            # chunk reaches the file in one write, at a flush.
            self._file = open(self.mcap_path, "xb", buffering=2 * self.config.chunk_size_bytes + (1 << 20))
        except OSError as exc:
            raise BagWriteError(f"cannot create {self.mcap_path}: {exc}") from None
        # Held while the file is written (the kernel drops it when the process dies, even by
        # kill -9): ``ros2 bag reindex`` refuses a file a live writer holds.
        fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._mcap = Writer(self._file, chunk_size=1 << 62, compression=COMPRESSIONS[self.config.compression],
                            index_types=IndexType.ALL, enable_crcs=True)
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._file.flush()
        self._custom_data = dict(custom_data or {})

        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._topics: dict[str, bag_format.TopicInfo] = {}   # caller side: topics accepted
        self.counts: dict[str, TopicCounts] = {}
        self._closed = False
        self._error: str | None = None
        self.queue_high_water = 0

        # Writer-thread state.
        self._meta_topics: dict[str, bag_format.TopicInfo] = {}
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._flushed: dict[str, TopicCounts] = {}
        self._pending_bytes = 0
        self._pending_since: float | None = None
        self._pending_counts: dict[str, TopicCounts] = {}
        self._chunks = 0
        self._meta_dirty = True
        self._last_meta_s = 0.0
        self._write_metadata()
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ caller side
    def add_topic(self, name: str, type_name: str, qos_profiles: Sequence[Mapping[str, Any]] = (),
                  type_hash: str = "", definition: str | None = None) -> None:
        """Declare a topic before writing its messages.

        Args:
            name: topic name, e.g. ``/quad/joint_states``.
            type_name: ``pkg/msg/Type``.
            qos_profiles: the QoS profiles its publishers offer (rosbag2 dicts).
            type_hash: the RIHS01 type hash; looked up in the installed package if empty.
            definition: the full ros2msg definition; built from the installed ``.msg`` files
                if None.

        Raises:
            msg_defs.UnknownTypeError: if no definition is given and none is installed.
            ValueError: if the topic was added before with another type.
        """
        type_name = msg_defs.normalize_type(type_name)
        with self._lock:
            known = self._topics.get(name)
            if known is not None:
                if known.type != type_name:
                    raise ValueError(f"topic {name} is recorded as {known.type}; cannot add it again as {type_name}")
                return
            if definition is None:
                definition = msg_defs.message_definition(type_name)
            info = bag_format.TopicInfo(
                name=name, type=type_name, offered_qos_profiles=[dict(p) for p in qos_profiles],
                type_description_hash=type_hash or msg_defs.type_description_hash(type_name))
            self._topics[name] = info
            self.counts[name] = TopicCounts()
            self._queue.put(("topic", info, definition))

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int = 0) -> bool:
        """Queue one serialized message; return False if it was dropped (and counted).

        A message is dropped when the queue is full, after a write error, or after close.

        Raises:
            KeyError: for a topic never added (a programming error, not a data error).
        """
        counts = self.counts[topic]
        if self._closed or self._error is not None:
            counts.dropped += 1
            return False
        size = self._queue.qsize()
        if size >= self.config.max_queue:
            counts.dropped += 1
            return False
        if size > self.queue_high_water:
            self.queue_high_water = size
        self._queue.put(("msg", topic, data, int(log_time_ns), int(publish_time_ns or log_time_ns)))
        return True

    def set_custom_data(self, key: str, value: str) -> None:
        """Set one ``custom_data`` entry of ``metadata.yaml`` (written with the next metadata)."""
        self._custom_data[str(key)] = str(value)
        self._meta_dirty = True

    @property
    def error(self) -> str | None:
        """The write error that stopped the writer thread, if any."""
        return self._error

    @property
    def dropped(self) -> int:
        return sum(c.dropped for c in self.counts.values())

    @property
    def written(self) -> int:
        """Messages in the file so far (in closed chunks)."""
        return sum(c.written for c in self._flushed.values())

    def close(self) -> WriterSummary:
        """Write what is queued, the summary and the final metadata; return the summary.

        Safe to call twice. Never raises for write errors: they are in the summary's ``error``.
        """
        if not self._closed:
            self._closed = True
            self._queue.put(("close",))
            self._thread.join()
            if self._error is not None:
                # The writer thread stopped on the error: record the final counts of drops.
                try:
                    self._write_metadata()
                except OSError:
                    pass
        return self.summary()

    def summary(self) -> WriterSummary:
        per_topic = {}
        for name, c in self.counts.items():
            f = self._flushed.get(name, TopicCounts())
            per_topic[name] = TopicCounts(written=f.written, dropped=c.dropped, first_ns=f.first_ns, last_ns=f.last_ns)
        size = self.mcap_path.stat().st_size if self.mcap_path.exists() else 0
        return WriterSummary(folder=self.folder, mcap_path=self.mcap_path,
                             message_count=sum(c.written for c in per_topic.values()),
                             dropped=sum(c.dropped for c in per_topic.values()), per_topic=per_topic,
                             chunks=self._chunks, bytes=size, error=self._error)

    # ------------------------------------------------------------------ writer thread
    def _run(self) -> None:
        closing = False
        while not closing:
            timeout = 0.05
            if self._pending_since is not None:
                timeout = max(0.0, min(timeout, self._pending_since + self.config.flush_period_s - time.monotonic()))
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            try:
                # At most a batch of messages between the time checks below.
                batch = 0
                while item is not None:
                    if item[0] == "close":
                        closing = True
                        break
                    self._handle(item)
                    if self._pending_bytes >= self.config.chunk_size_bytes:
                        self._flush_chunk()
                    batch += 1
                    if batch >= 1000:
                        break
                    try:
                        item = self._queue.get_nowait()
                    except queue.Empty:
                        item = None
                now = time.monotonic()
                if self._pending_since is not None and now - self._pending_since >= self.config.flush_period_s:
                    self._flush_chunk()
                if self._meta_dirty and now - self._last_meta_s >= self.config.metadata_period_s:
                    self._write_metadata()
                if 0 < batch < 1000 and not closing and self.config.gather_period_s:
                    time.sleep(self.config.gather_period_s)  # the queue is empty: let the next messages gather
            except Exception as exc:  # any failure of the disk or the encoder stops writing
                self._fail(exc)
                return
        try:
            self._finish()
        except Exception as exc:
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        self._error = f"{type(exc).__name__}: {exc}"
        # Messages of the chunk that could not be written, and those still queued, are lost:
        # count them.
        for topic, pc in self._pending_counts.items():
            self.counts[topic].dropped += pc.written
        self._pending_counts.clear()
        self._pending_since = None
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item[0] == "msg":
                self.counts[item[1]].dropped += 1
        try:
            self._write_metadata()
        except OSError:
            pass

    def _handle(self, item: tuple) -> None:
        if item[0] == "topic":
            _, info, definition = item
            schema_id = self._schema_ids.get(info.type)
            if schema_id is None:
                schema_id = self._mcap.register_schema(info.type, "ros2msg", definition.encode())
                self._schema_ids[info.type] = schema_id
            metadata = {"offered_qos_profiles": bag_format.qos_yaml(info.offered_qos_profiles)}
            if info.type_description_hash:
                metadata["topic_type_hash"] = info.type_description_hash
            cid = self._mcap.register_channel(info.name, "cdr", schema_id, metadata)
            self._channel_ids[info.name] = cid
            self._sequence[cid] = 0
            self._meta_topics[info.name] = info
            self._flushed[info.name] = TopicCounts()
            self._meta_dirty = True
            return
        _, topic, data, log_ns, pub_ns = item
        cid = self._channel_ids[topic]
        seq = self._sequence[cid] = self._sequence[cid] + 1
        self._mcap.add_message(cid, log_time=log_ns, data=data, publish_time=pub_ns, sequence=seq)
        pc = self._pending_counts.get(topic)
        if pc is None:
            pc = self._pending_counts[topic] = TopicCounts()
        pc.written += 1
        pc.first_ns = log_ns if pc.first_ns is None else min(pc.first_ns, log_ns)
        pc.last_ns = log_ns if pc.last_ns is None else max(pc.last_ns, log_ns)
        self._pending_bytes += len(data) + _MESSAGE_RECORD_OVERHEAD
        if self._pending_since is None:
            self._pending_since = time.monotonic()

    def _flush_chunk(self) -> None:
        if self._pending_since is None:
            return
        self._mcap.flush()  # closes the chunk, writes it and its message indexes, flushes the file
        self._chunks += 1
        for topic, pc in self._pending_counts.items():
            f = self._flushed[topic]
            f.written += pc.written
            f.first_ns = pc.first_ns if f.first_ns is None else min(f.first_ns, pc.first_ns)
            f.last_ns = pc.last_ns if f.last_ns is None else max(f.last_ns, pc.last_ns)
        self._pending_counts.clear()
        self._pending_bytes = 0
        self._pending_since = None
        self._meta_dirty = True

    def _finish(self) -> None:
        self._flush_chunk()
        self._mcap.add_metadata("rosbag2", {"ROS_DISTRO": self.config.ros_distro})
        self._mcap.finish()
        self._file.flush()
        if self.config.fsync_on_close:
            os.fsync(self._file.fileno())
        self._file.close()
        self._write_metadata()

    def _metadata(self) -> bag_format.BagMetadata:
        topics = []
        first = last = None
        total = 0
        for name, info in self._meta_topics.items():
            f = self._flushed.get(name, TopicCounts())
            topics.append(dataclasses.replace(info, message_count=f.written))
            total += f.written
            if f.first_ns is not None:
                first = f.first_ns if first is None else min(first, f.first_ns)
                last = f.last_ns if last is None else max(last, f.last_ns)
        start = first or 0
        duration = (last - first) if first is not None else 0
        custom = dict(self._custom_data)
        dropped = sum(c.dropped for c in self.counts.values())
        custom["g2p_recorder_dropped"] = str(dropped)
        if self._error:
            custom["g2p_recorder_error"] = self._error
        return bag_format.BagMetadata(
            topics=topics,
            files=[bag_format.FileInfo(self.mcap_path.name, start, duration, total)],
            starting_time_ns=start, duration_ns=duration, message_count=total,
            ros_distro=self.config.ros_distro, custom_data=custom)

    def _write_metadata(self) -> None:
        bag_format.write_metadata(self.folder, self._metadata())
        self._meta_dirty = False
        self._last_meta_s = time.monotonic()
        if self._closed and self.config.fsync_on_close:
            fd = os.open(self.folder, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
