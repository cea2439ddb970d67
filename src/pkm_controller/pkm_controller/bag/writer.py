"""Crash-safe rosbag2-compatible MCAP writer of raw CDR messages, on the `mcap` package's Writer.

Layout, as rosbag2_storage_mcap (Jazzy) writes it: header profile `ros2`; one schema per type
(`pkg/msg/Type`, encoding `ros2msg`, full definition); one channel per topic (encoding `cdr`,
metadata `offered_qos_profiles` and `topic_type_hash`); messages in zstd chunks, each followed by
its message indexes; at close a `rosbag2` metadata record (keys `serialized_metadata`, the bag
metadata YAML of version 9, and `ROS_DISTRO`), then the summary (schemas, channels, statistics,
chunk indexes, metadata index), summary offsets and the footer. The records, chunks, indexes and
summary are written by `mcap.writer.Writer`.

Crash safety: a schema and a channel are written to the file (as records outside chunks, besides
the copy `mcap` puts into the chunk in progress; the spec allows identical repeats) and fsynced
as soon as they are registered, so a salvaged bag lists a topic that has no message yet;
`flush()` has `mcap` close the open chunk and write it, then fsyncs, so that after SIGKILL or
power loss everything up to the last flush is on disk and readable by a linear scan
(`bag.reader`, `bag.repair`). `write()` only appends to an in-memory queue (thread safe, no
encoding), so the ROS callback that calls it stays cheap; `flush()` may run in a background
thread (`start_periodic_flush`).
"""

from __future__ import annotations

import collections
import os
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from pkm_controller import errors
from pkm_controller.bag import qos as bag_qos
from pkm_controller.bag.schemas import MessageDefinition

LIBRARY = f"pkm_controller.bag on {LIBRARY_IDENTIFIER} (rosbag2_storage_mcap compatible)"
METADATA_VERSION = 9
DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes per chunk at most (bytes). Small chunks bound what a crash can lose."""
DEFAULT_FLUSH_PERIOD_S = 0.2
MIN_FREE_BYTES = 64 * 1024 * 1024
"""A bag is not started on a file system with less free space than this (bytes)."""
_COMPRESSION = {"zstd": CompressionType.ZSTD, "": CompressionType.NONE}
"""The chunk compression names of the bag API and mcap's enum (zstd at zstandard's default level)."""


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
    flushes: int = 0
    flush_time_s: float = 0.0
    max_flush_time_s: float = 0.0
    per_topic: dict[str, int] = field(default_factory=dict)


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
                 compression: str = "zstd", ros_distro: str | None = None,
                 min_free_bytes: int = MIN_FREE_BYTES, fsync: bool = True) -> None:
        if chunk_size < 1024:
            raise errors.ConfigError(f"chunk_size must be at least 1024 bytes, got {chunk_size}")
        if compression not in _COMPRESSION:
            raise errors.ConfigError(f"compression must be 'zstd' or '' (none), got {compression!r}")
        self.path = Path(path)
        check_writable(self.path, min_free_bytes)
        self.chunk_size = chunk_size
        self.compression = compression
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or "jazzy"
        self._fsync = fsync
        try:
            self._file = open(self.path, "xb")  # noqa: SIM115 - closed in close()
        except OSError as error:
            raise errors.BagError(f"cannot create {self.path}: {error.strerror}") from error
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._queue: collections.deque[tuple[int, bytes, int, int]] = collections.deque()
        self._lock = threading.Lock()  # one flush at a time; guards the file and the mcap writer
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, TopicRecord] = {}
        self._sequence: dict[int, int] = {}
        self._channel_counts: dict[int, int] = {}
        self._start_time: int | None = None
        self._end_time = 0
        self._closed = False
        self._flush_thread: threading.Thread | None = None
        self._stop_flushing = threading.Event()
        self.flush_error: BaseException | None = None
        self.stats = WriterStats()
        self._guarded(lambda: self._mcap.start(profile="ros2", library=LIBRARY))
        self._sync()

    # --- registration ---------------------------------------------------------------------

    def add_topic(self, topic: str, definition: MessageDefinition,
                  offered_qos: list[bag_qos.QosProfileData], type_hash: str) -> int:
        """Register a topic (once); returns its channel id. Written to disk at once."""
        with self._lock:
            if topic in self._topics:
                return self._topics[topic].channel_id
            records = RecordBuilder()
            schema_id = self._schemas.get(definition.type_name)
            if schema_id is None:
                data = definition.text.encode("utf-8")
                schema_id = self._mcap.register_schema(definition.type_name, definition.encoding, data)
                self._schemas[definition.type_name] = schema_id
                Schema(id=schema_id, name=definition.type_name, encoding=definition.encoding,
                       data=data).write(records)
            metadata = {"offered_qos_profiles": bag_qos.to_yaml(offered_qos), "topic_type_hash": type_hash}
            channel_id = self._mcap.register_channel(topic, "cdr", schema_id, metadata)
            Channel(id=channel_id, schema_id=schema_id, topic=topic, message_encoding="cdr",
                    metadata=metadata).write(records)
            self._topics[topic] = TopicRecord(channel_id, topic, definition.type_name,
                                              list(offered_qos), type_hash)
            self._sequence[channel_id] = 0
            self._channel_counts[channel_id] = 0
            # mcap keeps the records of a registration in the chunk in progress, which reaches
            # the file only with a message; the copy outside chunks is on disk now. Between two
            # calls mcap's own record buffer is empty, so appending to the file here is safe.
            self._guarded(lambda: self._file.write(records.end()))  # type: ignore[no-untyped-call]
            self._sync()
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
            self._guarded(self._mcap.flush)  # closes the chunk in progress and writes it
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
        counts = self._channel_counts
        sequence = self._sequence
        add_message = self._mcap.add_message
        written = payload = 0
        start = self._start_time
        end = self._end_time
        try:
            while queue:
                channel_id, data, log_time, publish_time = queue.popleft()
                seq = sequence[channel_id] = (sequence[channel_id] + 1) & 0xFFFFFFFF
                # mcap closes and writes a chunk once it holds chunk_size bytes.
                add_message(channel_id, log_time, data, publish_time, seq)
                counts[channel_id] += 1
                payload += len(data)
                written += 1
                start = log_time if start is None or log_time < start else start
                end = log_time if log_time > end else end
        except OSError as error:
            raise errors.BagError(f"writing {self.path} failed: {error.strerror}") from error
        finally:
            self._start_time, self._end_time = start, end
            self.stats.messages += written
            self.stats.payload_bytes += payload
        return written

    def _guarded(self, action: Callable[[], object]) -> None:
        """Run one mcap or file call; an OSError (disk full, I/O error) becomes a BagError."""
        try:
            action()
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
            self._guarded(self._mcap.flush)  # the last chunk before the metadata record
            for topic in self._topics.values():
                topic.message_count = self._channel_counts[topic.channel_id]
            self.stats.per_topic = {t.topic: t.message_count for t in self._topics.values()}
            serialized = yaml.safe_dump(self.bag_metadata(), sort_keys=False, default_flow_style=False)
            self._guarded(lambda: self._mcap.add_metadata("rosbag2", {
                "serialized_metadata": serialized,
                "ROS_DISTRO": self.ros_distro,
            }))
            self._guarded(self._mcap.finish)  # data end, summary, summary offsets, footer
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
