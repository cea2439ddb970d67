"""Crash-safe rosbag2-compatible MCAP writer of raw CDR messages.

Layout, as rosbag2_storage_mcap (Jazzy) writes it: header profile `ros2`; one schema per type
(`pkg/msg/Type`, encoding `ros2msg`, full definition); one channel per topic (encoding `cdr`,
metadata `offered_qos_profiles` and `topic_type_hash`); messages in zstd chunks, each followed by
its message indexes; at close a `rosbag2` metadata record (keys `serialized_metadata`, the bag
metadata YAML of version 9, and `ROS_DISTRO`), then the summary (schemas, channels, chunk
indexes, metadata index, statistics), summary offsets and the footer.

Crash safety: schemas and channels are written to the file (outside chunks) as soon as they are
registered, and `flush()` closes the open chunk, writes it and fsyncs, so that after SIGKILL or
power loss everything up to the last flush is on disk and readable by a linear scan
(`bag.reader`, `bag.repair`). `write()` only appends to an in-memory queue (thread safe, no
encoding beyond a struct pack), so the ROS callback that calls it stays cheap; `flush()` may run
in a background thread (`start_periodic_flush`).
"""

from __future__ import annotations

import collections
import os
import shutil
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pkm_controller import errors
from pkm_controller.bag import mcap_format as fmt
from pkm_controller.bag import qos as bag_qos
from pkm_controller.bag.schemas import MessageDefinition

LIBRARY = "pkm_controller.bag (rosbag2_storage_mcap compatible)"
METADATA_VERSION = 9
DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes per chunk at most (bytes). Small chunks bound what a crash can lose."""
DEFAULT_FLUSH_PERIOD_S = 0.2
MIN_FREE_BYTES = 64 * 1024 * 1024
"""A bag is not started on a file system with less free space than this (bytes)."""


@dataclass
class TopicRecord:
    """What the writer knows about one channel."""

    channel_id: int
    topic: str
    type_name: str
    offered_qos: list[bag_qos.QosProfileData]
    type_hash: str
    message_count: int = 0


@dataclass
class WriterStats:
    """Totals of a writer, for logs and benchmarks."""

    messages: int = 0
    payload_bytes: int = 0
    chunks: int = 0
    flushes: int = 0
    flush_time_s: float = 0.0
    max_flush_time_s: float = 0.0
    per_topic: dict[str, int] = field(default_factory=dict)


def _zstd_compressor(level: int) -> Any:
    try:
        import zstandard
    except ImportError as error:  # pragma: no cover - zstandard is in the lock file
        raise errors.ConfigError("the zstandard package is needed for zstd chunks") from error
    return zstandard.ZstdCompressor(level=level)


def check_writable(path: Path, min_free_bytes: int = MIN_FREE_BYTES) -> None:
    """Fail loudly, before any data is lost, when a bag cannot be written at `path`.

    Raises BagError when the directory cannot be created or written, the file exists, or the
    file system has less than `min_free_bytes` free.
    """
    directory = path.parent
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise errors.BagError(f"cannot create the bag directory {directory}: {error.strerror}") from error
    if not os.access(directory, os.W_OK | os.X_OK):
        raise errors.BagError(f"the bag directory {directory} is not writable")
    if path.exists():
        raise errors.BagError(f"{path} exists already; a bag is never overwritten")
    free = shutil.disk_usage(directory).free
    if free < min_free_bytes:
        raise errors.BagError(
            f"only {free / 1e6:.1f} MB free on the file system of {directory} "
            f"(at least {min_free_bytes / 1e6:.0f} MB needed to record)")


class BagWriter:
    """A rosbag2 MCAP bag being written. Use as a context manager or call close()."""

    def __init__(self, path: str | Path, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd", zstd_level: int = 1, ros_distro: str | None = None,
                 min_free_bytes: int = MIN_FREE_BYTES, fsync: bool = True) -> None:
        if chunk_size < 1024:
            raise errors.ConfigError(f"chunk_size must be at least 1024 bytes, got {chunk_size}")
        if compression not in ("zstd", ""):
            raise errors.ConfigError(f"compression must be 'zstd' or '' (none), got {compression!r}")
        self.path = Path(path)
        check_writable(self.path, min_free_bytes)
        self.chunk_size = chunk_size
        self.compression = compression
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or "jazzy"
        self._fsync = fsync
        self._compressor = _zstd_compressor(zstd_level) if compression == "zstd" else None
        try:
            self._file = open(self.path, "xb")  # noqa: SIM115 - closed in close()
        except OSError as error:
            raise errors.BagError(f"cannot create {self.path}: {error.strerror}") from error
        self._queue: collections.deque[tuple[int, bytes, int, int]] = collections.deque()
        self._lock = threading.Lock()  # one flush at a time; guards the file and the indexes
        self._schemas: dict[str, tuple[int, MessageDefinition]] = {}
        self._topics: dict[str, TopicRecord] = {}
        self._channel_records: list[bytes] = []
        self._schema_records: list[bytes] = []
        self._chunk_indexes: list[fmt.ChunkIndex] = []
        self._sequence: dict[int, int] = {}
        self._channel_counts: dict[int, int] = {}
        self._start_time: int | None = None
        self._end_time = 0
        self._closed = False
        self._flush_thread: threading.Thread | None = None
        self._stop_flushing = threading.Event()
        self.flush_error: BaseException | None = None
        self.stats = WriterStats()
        self._write_raw(fmt.MAGIC + fmt.header("ros2", LIBRARY))
        self._sync()

    # --- registration ---------------------------------------------------------------------

    def add_topic(self, topic: str, definition: MessageDefinition,
                  offered_qos: list[bag_qos.QosProfileData], type_hash: str) -> int:
        """Register a topic (once); returns its channel id. Written to disk at once."""
        with self._lock:
            if topic in self._topics:
                return self._topics[topic].channel_id
            records = b""
            if definition.type_name not in self._schemas:
                schema_id = len(self._schemas) + 1
                self._schemas[definition.type_name] = (schema_id, definition)
                schema_record = fmt.schema(schema_id, definition.type_name, definition.encoding,
                                           definition.text.encode("utf-8"))
                self._schema_records.append(schema_record)
                records += schema_record
            schema_id = self._schemas[definition.type_name][0]
            channel_id = len(self._topics) + 1
            channel_record = fmt.channel(channel_id, schema_id, topic, "cdr", {
                "offered_qos_profiles": bag_qos.to_yaml(offered_qos),
                "topic_type_hash": type_hash,
            })
            self._channel_records.append(channel_record)
            records += channel_record
            self._topics[topic] = TopicRecord(channel_id, topic, definition.type_name,
                                              list(offered_qos), type_hash)
            self._sequence[channel_id] = 0
            self._channel_counts[channel_id] = 0
            self._write_raw(records)
            return channel_id

    @property
    def topics(self) -> dict[str, TopicRecord]:
        return dict(self._topics)

    # --- hot path -------------------------------------------------------------------------

    def write(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Queue one serialised (CDR) message. Cheap and thread safe; disk I/O happens in flush()."""
        self._queue.append((channel_id, data, log_time_ns, publish_time_ns))

    # --- flushing -------------------------------------------------------------------------

    def flush(self) -> int:
        """Write every queued message in chunks, then flush and fsync; returns messages written."""
        started = time.perf_counter()
        with self._lock:
            if self._closed:
                return 0
            written = self._drain_locked()
            self._sync()
        elapsed = time.perf_counter() - started
        self.stats.flushes += 1
        self.stats.flush_time_s += elapsed
        self.stats.max_flush_time_s = max(self.stats.max_flush_time_s, elapsed)
        return written

    def start_periodic_flush(self, period_s: float = DEFAULT_FLUSH_PERIOD_S) -> None:
        """Flush every period_s in a background thread (the GIL is released while compressing
        and in fsync, so the ROS executor keeps running)."""
        if period_s <= 0:
            raise errors.ConfigError(f"flush period must be > 0 s, got {period_s}")

        def loop() -> None:
            while not self._stop_flushing.wait(period_s):
                try:
                    self.flush()
                except BaseException as error:  # surfaced to the owner through flush_error
                    self.flush_error = error
                    return

        self._flush_thread = threading.Thread(target=loop, name="bag-flush", daemon=True)
        self._flush_thread.start()

    def _drain_locked(self) -> int:
        queue = self._queue
        written = 0
        buffer = bytearray()
        indexes: dict[int, list[tuple[int, int]]] = {}
        start = end = 0
        counts = self._channel_counts
        sequence = self._sequence
        pack = fmt.MESSAGE_PREFIX.pack
        while queue:
            channel_id, data, log_time, publish_time = queue.popleft()
            if not buffer:
                start = end = log_time
            else:
                start = min(start, log_time)
                end = max(end, log_time)
            seq = sequence[channel_id] = (sequence[channel_id] + 1) & 0xFFFFFFFF
            indexes.setdefault(channel_id, []).append((log_time, len(buffer)))
            buffer += pack(fmt.OP_MESSAGE, fmt.MESSAGE_FIXED + len(data), channel_id, seq,
                           log_time, publish_time)
            buffer += data
            counts[channel_id] += 1
            self.stats.payload_bytes += len(data)
            written += 1
            if len(buffer) >= self.chunk_size:
                self._write_chunk_locked(buffer, indexes, start, end)
                buffer = bytearray()
                indexes = {}
        if buffer:
            self._write_chunk_locked(buffer, indexes, start, end)
        self.stats.messages += written
        return written

    def _write_chunk_locked(self, records: bytearray, indexes: dict[int, list[tuple[int, int]]],
                            start: int, end: int) -> None:
        uncompressed = bytes(records)
        crc = zlib.crc32(uncompressed)
        payload = self._compressor.compress(uncompressed) if self._compressor else uncompressed
        content = (fmt.U64.pack(start) + fmt.U64.pack(end) + fmt.U64.pack(len(uncompressed))
                   + fmt.U32.pack(crc) + fmt.string(self.compression)
                   + fmt.U64.pack(len(payload)) + payload)
        chunk_start = self._file.tell()
        chunk_record = fmt.record(fmt.OP_CHUNK, content)
        index_offsets: dict[int, int] = {}
        index_records = bytearray()
        position = chunk_start + len(chunk_record)
        for channel_id in sorted(indexes):
            index_offsets[channel_id] = position + len(index_records)
            index_records += fmt.message_index(channel_id, indexes[channel_id])
        self._write_raw(chunk_record + bytes(index_records))
        self._chunk_indexes.append(fmt.ChunkIndex(
            start, end, chunk_start, len(chunk_record), index_offsets, len(index_records),
            self.compression, len(payload), len(uncompressed)))
        if self._start_time is None or start < self._start_time:
            self._start_time = start
        self._end_time = max(self._end_time, end)
        self.stats.chunks += 1

    def _write_raw(self, data: bytes) -> None:
        try:
            self._file.write(data)
        except OSError as error:
            raise errors.BagError(f"writing {self.path} failed: {error.strerror}") from error

    def _sync(self) -> None:
        try:
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError as error:
            raise errors.BagError(f"flushing {self.path} failed: {error.strerror}") from error

    # --- closing --------------------------------------------------------------------------

    def bag_metadata(self) -> dict[str, Any]:
        """The rosbag2 bag metadata (version 9) of what has been written so far."""
        start = self._start_time or 0
        duration = max(0, self._end_time - start) if self._start_time is not None else 0
        count = sum(self._channel_counts.values())
        name = self.path.name
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.topic,
                        "type": t.type_name,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": [p.as_dict() for p in t.offered_qos],
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": self._channel_counts[t.channel_id],
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{
                "path": name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }],
            "custom_data": None,
            "ros_distro": self.ros_distro,
        }

    def close(self) -> None:
        """Write the remaining messages, the rosbag2 metadata record and the summary; fsync."""
        if self._flush_thread is not None:
            self._stop_flushing.set()
            self._flush_thread.join()
            self._flush_thread = None
        with self._lock:
            if self._closed:
                return
            self._drain_locked()
            for topic in self._topics.values():
                topic.message_count = self._channel_counts[topic.channel_id]
            self.stats.per_topic = {t.topic: t.message_count for t in self._topics.values()}
            serialized = yaml.safe_dump(self.bag_metadata(), sort_keys=False, default_flow_style=False)
            metadata_start = self._file.tell()
            metadata_record = fmt.metadata("rosbag2", {
                "serialized_metadata": serialized,
                "ROS_DISTRO": self.ros_distro,
            })
            self._write_raw(metadata_record)
            self._write_raw(fmt.data_end(0))
            summary_start = self._file.tell()
            groups: list[tuple[int, bytes]] = [
                (fmt.OP_SCHEMA, b"".join(self._schema_records)),
                (fmt.OP_CHANNEL, b"".join(self._channel_records)),
                (fmt.OP_CHUNK_INDEX, b"".join(c.encode() for c in self._chunk_indexes)),
                (fmt.OP_METADATA_INDEX, fmt.metadata_index(metadata_start, len(metadata_record), "rosbag2")),
                (fmt.OP_STATISTICS, fmt.Statistics(
                    message_count=sum(self._channel_counts.values()),
                    schema_count=len(self._schemas), channel_count=len(self._topics),
                    metadata_count=1, chunk_count=len(self._chunk_indexes),
                    message_start_time=self._start_time or 0, message_end_time=self._end_time,
                    channel_message_counts=dict(self._channel_counts)).encode()),
            ]
            offsets: list[bytes] = []
            position = summary_start
            for opcode, block in groups:
                if not block:
                    continue
                offsets.append(fmt.summary_offset(opcode, position, len(block)))
                self._write_raw(block)
                position += len(block)
            summary_offset_start = position
            self._write_raw(b"".join(offsets))
            self._write_raw(fmt.footer(summary_start, summary_offset_start) + fmt.MAGIC)
            self._sync()
            os.fsync(self._file.fileno())  # a finished bag is always on disk, fsync option or not
            self._file.close()
            self._closed = True

    @property
    def pending(self) -> int:
        """Messages queued and not yet written."""
        return len(self._queue)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
