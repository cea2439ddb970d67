"""BASELINE FOR bench/bench_recorder.py ONLY: the project's own MCAP writer as it was before the
bag layer moved onto the `mcap` package (git: src/pkm_controller/pkm_controller/bag/writer.py and
mcap_format.py at commit 0471b79), kept here so that the benchmark can measure the new writer beside
the previous one in the same run. Not part of the package; nothing in src/ or tests/ imports it.

It hand-packs the MCAP records (struct) and writes zstd chunks with zstandard at level 1; the
queue, the background flush thread, the fsync and the rosbag2 metadata are the same as today's.
"""

from __future__ import annotations

import collections
import os
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pkm_controller import errors
from pkm_controller.bag import qos as bag_qos
from pkm_controller.bag.schemas import MessageDefinition
from pkm_controller.bag.writer import check_writable

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

RECORD_PREFIX = struct.Struct("<BQ")
# Message record: opcode, length, channel_id, sequence, log_time, publish_time (data follows).
MESSAGE_PREFIX = struct.Struct("<BQHIQQ")
MESSAGE_FIXED = 2 + 4 + 8 + 8
MESSAGE_BODY = struct.Struct("<HIQQ")
U16 = struct.Struct("<H")
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")


def string(text: str) -> bytes:
    raw = text.encode("utf-8")
    return U32.pack(len(raw)) + raw


def byte_array(raw: bytes) -> bytes:
    return U32.pack(len(raw)) + raw


def string_map(entries: dict[str, str]) -> bytes:
    body = b"".join(string(k) + string(v) for k, v in entries.items())
    return U32.pack(len(body)) + body


def record(opcode: int, content: bytes) -> bytes:
    return RECORD_PREFIX.pack(opcode, len(content)) + content


def header(profile: str, library: str) -> bytes:
    return record(OP_HEADER, string(profile) + string(library))


def footer(summary_start: int, summary_offset_start: int, summary_crc: int = 0) -> bytes:
    return record(OP_FOOTER, struct.pack("<QQI", summary_start, summary_offset_start, summary_crc))


def schema(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(OP_SCHEMA, U16.pack(schema_id) + string(name) + string(encoding) + byte_array(data))


def channel(channel_id: int, schema_id: int, topic: str, message_encoding: str,
            metadata: dict[str, str]) -> bytes:
    return record(OP_CHANNEL, U16.pack(channel_id) + U16.pack(schema_id) + string(topic)
                  + string(message_encoding) + string_map(metadata))


def message_index(channel_id: int, entries: list[tuple[int, int]]) -> bytes:
    body = b"".join(struct.pack("<QQ", t, o) for t, o in entries)
    return record(OP_MESSAGE_INDEX, U16.pack(channel_id) + U32.pack(len(body)) + body)


def metadata(name: str, entries: dict[str, str]) -> bytes:
    return record(OP_METADATA, string(name) + string_map(entries))


def metadata_index(offset: int, length: int, name: str) -> bytes:
    return record(OP_METADATA_INDEX, struct.pack("<QQ", offset, length) + string(name))


def summary_offset(group_opcode: int, group_start: int, group_length: int) -> bytes:
    return record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", group_opcode, group_start, group_length))


def data_end(data_section_crc: int = 0) -> bytes:
    return record(OP_DATA_END, U32.pack(data_section_crc))


@dataclass
class ChunkIndex:
    """Where one chunk is and what it holds (written into the summary)."""

    message_start_time: int
    message_end_time: int
    chunk_start_offset: int
    chunk_length: int
    message_index_offsets: dict[int, int]
    message_index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int

    def encode(self) -> bytes:
        offsets = b"".join(struct.pack("<HQ", k, v) for k, v in sorted(self.message_index_offsets.items()))
        return record(OP_CHUNK_INDEX, struct.pack("<QQQQ", self.message_start_time, self.message_end_time,
                                                  self.chunk_start_offset, self.chunk_length)
                      + U32.pack(len(offsets)) + offsets + U64.pack(self.message_index_length)
                      + string(self.compression)
                      + struct.pack("<QQ", self.compressed_size, self.uncompressed_size))


@dataclass
class Statistics:
    message_count: int = 0
    schema_count: int = 0
    channel_count: int = 0
    attachment_count: int = 0
    metadata_count: int = 0
    chunk_count: int = 0
    message_start_time: int = 0
    message_end_time: int = 0
    channel_message_counts: dict[int, int] = field(default_factory=dict)

    def encode(self) -> bytes:
        counts = b"".join(struct.pack("<HQ", k, v) for k, v in sorted(self.channel_message_counts.items()))
        return record(OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", self.message_count, self.schema_count, self.channel_count,
            self.attachment_count, self.metadata_count, self.chunk_count,
            self.message_start_time, self.message_end_time) + U32.pack(len(counts)) + counts)


LIBRARY = "pkm_controller.bag legacy writer (benchmark baseline)"
METADATA_VERSION = 9
DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes per chunk at most (bytes). Small chunks bound what a crash can lose."""
DEFAULT_FLUSH_PERIOD_S = 0.2
MIN_FREE_BYTES = 64 * 1024 * 1024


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


class LegacyBagWriter:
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
        self._chunk_indexes: list[ChunkIndex] = []
        self._sequence: dict[int, int] = {}
        self._channel_counts: dict[int, int] = {}
        self._start_time: int | None = None
        self._end_time = 0
        self._closed = False
        self._flush_thread: threading.Thread | None = None
        self._stop_flushing = threading.Event()
        self.flush_error: BaseException | None = None
        self.stats = WriterStats()
        self._write_raw(MAGIC + header("ros2", LIBRARY))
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
                schema_record = schema(schema_id, definition.type_name, definition.encoding,
                                           definition.text.encode("utf-8"))
                self._schema_records.append(schema_record)
                records += schema_record
            schema_id = self._schemas[definition.type_name][0]
            channel_id = len(self._topics) + 1
            channel_record = channel(channel_id, schema_id, topic, "cdr", {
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
        pack = MESSAGE_PREFIX.pack
        while queue:
            channel_id, data, log_time, publish_time = queue.popleft()
            if not buffer:
                start = end = log_time
            else:
                start = min(start, log_time)
                end = max(end, log_time)
            seq = sequence[channel_id] = (sequence[channel_id] + 1) & 0xFFFFFFFF
            indexes.setdefault(channel_id, []).append((log_time, len(buffer)))
            buffer += pack(OP_MESSAGE, MESSAGE_FIXED + len(data), channel_id, seq,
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
        content = (U64.pack(start) + U64.pack(end) + U64.pack(len(uncompressed))
                   + U32.pack(crc) + string(self.compression)
                   + U64.pack(len(payload)) + payload)
        chunk_start = self._file.tell()
        chunk_record = record(OP_CHUNK, content)
        index_offsets: dict[int, int] = {}
        index_records = bytearray()
        position = chunk_start + len(chunk_record)
        for channel_id in sorted(indexes):
            index_offsets[channel_id] = position + len(index_records)
            index_records += message_index(channel_id, indexes[channel_id])
        self._write_raw(chunk_record + bytes(index_records))
        self._chunk_indexes.append(ChunkIndex(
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
            metadata_record = metadata("rosbag2", {
                "serialized_metadata": serialized,
                "ROS_DISTRO": self.ros_distro,
            })
            self._write_raw(metadata_record)
            self._write_raw(data_end(0))
            summary_start = self._file.tell()
            groups: list[tuple[int, bytes]] = [
                (OP_SCHEMA, b"".join(self._schema_records)),
                (OP_CHANNEL, b"".join(self._channel_records)),
                (OP_CHUNK_INDEX, b"".join(c.encode() for c in self._chunk_indexes)),
                (OP_METADATA_INDEX, metadata_index(metadata_start, len(metadata_record), "rosbag2")),
                (OP_STATISTICS, Statistics(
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
                offsets.append(summary_offset(opcode, position, len(block)))
                self._write_raw(block)
                position += len(block)
            summary_offset_start = position
            self._write_raw(b"".join(offsets))
            self._write_raw(footer(summary_start, summary_offset_start) + MAGIC)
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

    def __enter__(self) -> LegacyBagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
