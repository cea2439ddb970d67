"""Linear-scan reader of MCAP bags that tolerates a truncated or damaged tail.

It reads the data section record by record (schemas, channels, messages, chunks, metadata) and
stops at the first record that is cut off or does not decode, reporting where and why. An
indexed bag and a bag left behind by a killed recorder read the same way, so `bag info`,
`bag plot`, `replay` and `bag repair` share this one reader.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pkm_controller import errors
from pkm_controller.bag import mcap_format as fmt


@dataclass(frozen=True)
class SchemaInfo:
    schema_id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelInfo:
    channel_id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    type_name: str
    definition: str


@dataclass(frozen=True)
class RawMessage:
    """One recorded message: raw CDR data; times in ns since the epoch."""

    channel: ChannelInfo
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ScanReport:
    """What a scan found about the file's structure."""

    path: Path
    size: int
    profile: str = ""
    library: str = ""
    schemas: dict[int, SchemaInfo] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    chunks: int = 0
    compression: set[str] = field(default_factory=set)
    has_data_end: bool = False
    has_footer: bool = False
    truncated_at: int | None = None
    problem: str = ""
    messages: int = 0

    @property
    def complete(self) -> bool:
        """True when the file ends with a footer and no part of it failed to read."""
        return self.has_footer and self.truncated_at is None


def _decompress(compression: str, payload: bytes, size: int) -> bytes:
    if compression == "":
        return payload
    if compression == "zstd":
        import zstandard
        return bytes(zstandard.ZstdDecompressor().decompress(payload, max_output_size=size))
    if compression == "lz4":
        import lz4.frame
        return bytes(lz4.frame.decompress(payload))
    raise ValueError(f"unsupported chunk compression {compression!r}")


class BagScanner:
    """Scan one MCAP file; `messages()` yields its messages in file order."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._data = self.path.read_bytes()
        except OSError as error:
            raise errors.BagError(f"cannot read {self.path}: {error.strerror}") from error
        if not self._data.startswith(fmt.MAGIC):
            raise errors.BagError(f"{self.path} is not an MCAP file (bad magic)")
        self.report = ScanReport(self.path, len(self._data))

    def _stop(self, offset: int, problem: str) -> None:
        self.report.truncated_at = offset
        self.report.problem = problem

    def _add_schema(self, body: memoryview) -> None:
        cursor = fmt.Cursor(body)
        schema_id = cursor.u16()
        self.report.schemas[schema_id] = SchemaInfo(schema_id, cursor.string(), cursor.string(),
                                                    cursor.byte_array())

    def _add_channel(self, body: memoryview) -> None:
        cursor = fmt.Cursor(body)
        channel_id = cursor.u16()
        schema_id = cursor.u16()
        topic = cursor.string()
        encoding = cursor.string()
        metadata = cursor.string_map()
        schema = self.report.schemas.get(schema_id)
        self.report.channels[channel_id] = ChannelInfo(
            channel_id, schema_id, topic, encoding, metadata,
            schema.name if schema else "", schema.data.decode("utf-8", "replace") if schema else "")

    def _message(self, body: memoryview) -> RawMessage | None:
        channel_id, sequence, log_time, publish_time = fmt.MESSAGE_BODY.unpack_from(body, 0)
        channel = self.report.channels.get(channel_id)
        if channel is None:
            return None
        return RawMessage(channel, sequence, log_time, publish_time, bytes(body[fmt.MESSAGE_FIXED:]))

    def _records(self, data: memoryview, start: int, end: int,
                 base_offset: int, in_chunk: bool) -> Iterator[tuple[int, int, memoryview]]:
        """(file offset, opcode, body) of each whole record in data[start:end]."""
        position = start
        while position < end:
            if end - position < 9:
                self._stop(base_offset + position, "record header cut off")
                return
            opcode, length = fmt.RECORD_PREFIX.unpack_from(data, position)
            body_start = position + 9
            if body_start + length > end:
                where = "inside a chunk" if in_chunk else "at the end of the file"
                self._stop(base_offset + position, f"record (opcode 0x{opcode:02x}) cut off {where}")
                return
            yield base_offset + position, opcode, data[body_start:body_start + length]
            position = body_start + length

    def messages(self, topics: set[str] | None = None) -> Iterator[RawMessage]:
        """Every readable message in file order (chunks in file order; within a chunk as written).

        Filling `report` as it goes; after exhaustion `report` describes the whole file.
        """
        data = memoryview(self._data)
        report = self.report
        records = self._records(data, len(fmt.MAGIC), len(data), 0, False)
        for offset, opcode, body in records:
            try:
                if opcode == fmt.OP_HEADER:
                    cursor = fmt.Cursor(body)
                    report.profile = cursor.string()
                    report.library = cursor.string()
                elif opcode == fmt.OP_SCHEMA:
                    self._add_schema(body)
                elif opcode == fmt.OP_CHANNEL:
                    self._add_channel(body)
                elif opcode == fmt.OP_MESSAGE:
                    message = self._message(body)
                    if message and (topics is None or message.channel.topic in topics):
                        report.messages += 1
                        yield message
                elif opcode == fmt.OP_CHUNK:
                    yield from self._chunk(offset, body, topics)
                    if report.truncated_at is not None:
                        return
                elif opcode == fmt.OP_METADATA:
                    cursor = fmt.Cursor(body)
                    name = cursor.string()
                    report.metadata[name] = cursor.string_map()
                elif opcode == fmt.OP_DATA_END:
                    report.has_data_end = True
                elif opcode == fmt.OP_FOOTER:
                    report.has_footer = True
                    return
            except (IndexError, ValueError, UnicodeDecodeError) as error:
                self._stop(offset, f"record (opcode 0x{opcode:02x}) does not decode: {error}")
                return
            if report.has_data_end:
                # The summary repeats schemas and channels; the footer ends the file.
                report.has_footer = self._data.endswith(fmt.MAGIC) and len(self._data) >= 8 + 37
                return

    def _chunk(self, offset: int, body: memoryview, topics: set[str] | None) -> Iterator[RawMessage]:
        cursor = fmt.Cursor(body)
        cursor.u64()  # message start time
        cursor.u64()  # message end time
        uncompressed_size = cursor.u64()
        crc = cursor.u32()
        compression = cursor.string()
        payload = cursor.raw(cursor.u64())
        try:
            records = _decompress(compression, payload, uncompressed_size)
        except Exception as error:  # any codec failure means a damaged chunk
            self._stop(offset, f"chunk does not decompress: {error}")
            return
        if len(records) != uncompressed_size or (crc and zlib.crc32(records) != crc):
            self._stop(offset, "chunk fails its size or CRC check")
            return
        self.report.chunks += 1
        self.report.compression.add(compression)
        view = memoryview(records)
        for _, opcode, inner in self._records(view, 0, len(view), offset, True):
            if opcode == fmt.OP_MESSAGE:
                message = self._message(inner)
                if message and (topics is None or message.channel.topic in topics):
                    self.report.messages += 1
                    yield message
            elif opcode == fmt.OP_SCHEMA:
                self._add_schema(inner)
            elif opcode == fmt.OP_CHANNEL:
                self._add_channel(inner)

    def scan(self) -> ScanReport:
        """Read the whole file (discarding messages) and return the report."""
        for _ in self.messages():
            pass
        return self.report


def read_bag(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawMessage], ScanReport]:
    """All readable messages of a bag (sorted by log time) and the scan report.

    Raises BagError for a file that is not MCAP or not a rosbag2 bag (profile other than ros2).
    """
    scanner = BagScanner(path)
    messages = list(scanner.messages(topics))
    if scanner.report.profile not in ("ros2", ""):
        raise errors.BagError(f"{path}: MCAP profile {scanner.report.profile!r} is not 'ros2'")
    messages.sort(key=lambda m: m.log_time)
    return messages, scanner.report


def bag_metadata(report: ScanReport) -> dict[str, Any] | None:
    """The parsed `rosbag2` serialized_metadata of a bag, or None when it has none."""
    import yaml

    entry = report.metadata.get("rosbag2", {}).get("serialized_metadata")
    if not entry:
        return None
    try:
        parsed = yaml.safe_load(entry)
    except yaml.YAMLError:
        return None
    return parsed if isinstance(parsed, dict) else None
