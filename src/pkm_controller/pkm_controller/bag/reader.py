"""Reading MCAP bags with the `mcap` package: indexed when the file is finished, salvaged when not.

A finished bag (footer and summary readable) is read through its summary and chunk indexes
(`mcap.reader.make_reader`). A bag left behind by a killed recorder has no summary; it is read
record by record from the start (`mcap.stream_reader.StreamReader`), keeping every whole record
up to the first one that is cut off or does not decode, and reporting where and why. Either way
the caller gets the same messages, channels and report, so `bag info`, `bag plot`, `bag summary`,
`replay` and `bag repair` work on both.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, cast

from mcap.exceptions import McapError, RecordLengthLimitExceeded
from mcap.reader import McapReader, make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC

from pkm_controller import errors


@dataclass(frozen=True)
class ChannelInfo:
    """A channel with its schema's type name and definition text."""

    channel_id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    type_name: str
    definition: str
    schema_encoding: str = ""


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
    """What reading found about the file's structure."""

    path: Path
    size: int
    profile: str = ""
    library: str = ""
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    chunks: int = 0
    compression: set[str] = field(default_factory=set)
    indexed: bool = False
    has_data_end: bool = False
    has_footer: bool = False
    truncated_at: int | None = None
    problem: str = ""
    messages: int = 0

    @property
    def complete(self) -> bool:
        """True when the file ends with a footer and no part of it failed to read."""
        return self.has_footer and self.truncated_at is None and not self.problem


class _CutOff(Exception):
    """The file ended inside a record."""


class _ExactReads:
    """A file whose short reads raise _CutOff (mcap's reader takes a short read as whole) and
    that counts the bytes read, so that a record's end offset is known."""

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream
        self.position = 0

    def read(self, size: int = -1) -> bytes:
        data = self._stream.read(size)
        self.position += len(data)
        if size > 0 and len(data) < size:
            raise _CutOff
        return data


# What a damaged record raises inside mcap: its own errors, struct/UTF-8 decoding errors, a CRC
# mismatch (ValueError) and the codecs' errors (zstandard.ZstdError, lz4's RuntimeError).
_DAMAGE = (McapError, struct.error, ValueError, UnicodeDecodeError, RuntimeError, KeyError)


class BagScanner:
    """Read one MCAP file; `messages()` yields its messages in file order."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            with open(self.path, "rb") as stream:
                magic = stream.read(len(MCAP0_MAGIC))
            size = self.path.stat().st_size
        except OSError as error:
            raise errors.BagError(f"cannot read {self.path}: {error.strerror}") from error
        if magic != MCAP0_MAGIC:
            raise errors.BagError(f"{self.path} is not an MCAP file (bad magic)")
        self.report = ScanReport(self.path, size)
        self._schemas: dict[int, Schema] = {}

    def messages(self, topics: set[str] | None = None) -> Iterator[RawMessage]:
        """Every readable message: of a finished bag in log time order (ties in file order), of
        an unfinished one in file order (chunks in file order; within a chunk as written).

        Fills `report` as it goes; after exhaustion `report` describes the whole file.
        """
        with open(self.path, "rb") as stream:
            indexed = self._indexed_reader(stream)
            if indexed is not None:
                yielded = 0
                for message in self._indexed(*indexed, topics):
                    yielded += 1
                    yield message
                if not (self.report.problem and yielded == 0):
                    return
                # A damaged chunk before any message: what the linear scan keeps instead.
                self.report = ScanReport(self.path, self.report.size)
                self._schemas.clear()
            stream.seek(0)
            yield from self._salvaged(stream, topics)

    def scan(self) -> ScanReport:
        """Read the whole file (discarding messages) and return the report."""
        for _ in self.messages():
            pass
        return self.report

    # --- finished bags: the summary and chunk indexes ----------------------------------------

    @staticmethod
    def _indexed_reader(stream: IO[bytes]) -> tuple[McapReader, Summary] | None:
        """mcap's reader and the summary of a finished bag with chunk indexes, else None."""
        reader = make_reader(stream, validate_crcs=True)
        try:
            summary = reader.get_summary()
        except (*_DAMAGE, OSError):  # no footer or no magic at the end: an unfinished bag
            return None
        if summary is None or not summary.chunk_indexes:
            return None  # no summary, or no chunk: nothing an index would help with
        return reader, summary

    def _indexed(self, reader: McapReader, summary: Summary, topics: set[str] | None) -> Iterator[RawMessage]:
        report = self.report
        try:
            header = reader.get_header()
            report.profile, report.library = header.profile, header.library
            for metadata in reader.iter_metadata():
                report.metadata[metadata.name] = dict(metadata.metadata)
        except _DAMAGE as error:
            report.problem = f"the header or the metadata does not decode: {error}"
        self._schemas.update(summary.schemas)
        for channel in summary.channels.values():
            self._add_channel(channel)
        report.indexed = report.has_data_end = report.has_footer = True
        report.chunks = len(summary.chunk_indexes)
        report.compression = {index.compression for index in summary.chunk_indexes}
        # Log time order: mcap reads a chunk only when its first message is due (file order
        # would read every chunk before yielding the first message).
        messages = reader.iter_messages(topics=sorted(topics) if topics is not None else None,
                                        log_time_order=True)
        try:
            for _schema, channel, message in messages:
                report.messages += 1
                yield self._message(report.channels[channel.id], message)
        except _DAMAGE as error:  # a damaged chunk in a finished file: `bag repair` salvages
            report.problem = f"a chunk does not decode: {error}"

    # --- unfinished bags: a linear scan ------------------------------------------------------

    def _salvaged(self, stream: IO[bytes], topics: set[str] | None) -> Iterator[RawMessage]:
        report = self.report
        exact = _ExactReads(stream)
        # StreamReader only calls read(size) on its input, which _ExactReads provides.
        records = StreamReader(cast(IO[bytes], exact), emit_chunks=True, validate_crcs=True,
                               record_size_limit=max(report.size, 1)).records
        record_start = len(MCAP0_MAGIC)  # file offset of the record being read
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (_CutOff, RecordLengthLimitExceeded):  # a length past the end of the file
                if report.has_footer:
                    self._stop(record_start, "the closing magic after the footer is cut off")
                elif record_start < report.size:
                    opcode = self._opcode_at(record_start)
                    self._stop(record_start, f"record (opcode 0x{opcode:02x}) cut off at the end of the file")
                return  # else the file ends between two records: whole, but unfinished
            except _DAMAGE as error:
                if report.has_footer:
                    self._stop(record_start, f"the closing magic after the footer is wrong: {error}")
                    return
                opcode = self._opcode_at(record_start)
                self._stop(record_start, f"record (opcode 0x{opcode:02x}) does not decode: {error}")
                return
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except _CutOff:  # a chunk whose records run past its own end
                    self._stop(record_start, "record cut off inside a chunk")
                    return
                except Exception as error:  # any codec failure means a damaged chunk
                    self._stop(record_start, f"chunk does not decompress or fails its CRC: {error}")
                    return
                report.chunks += 1
                report.compression.add(record.compression)
                for item in inner:
                    message = self._take(item, topics)
                    if message is not None:
                        yield message
            elif isinstance(record, Header):
                report.profile, report.library = record.profile, record.library
            elif isinstance(record, Metadata):
                report.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, DataEnd):
                report.has_data_end = True
            elif isinstance(record, Footer):
                report.has_footer = True  # mcap reads the closing magic next
            else:
                message = self._take(record, topics)
                if message is not None:
                    yield message
            record_start = exact.position

    def _take(self, record: object, topics: set[str] | None) -> RawMessage | None:
        """Register a schema or channel; the RawMessage of a wanted message with a known channel."""
        if isinstance(record, Schema):
            self._schemas[record.id] = record
        elif isinstance(record, Channel):
            self._add_channel(record)
        elif isinstance(record, Message):
            channel = self.report.channels.get(record.channel_id)
            if channel is not None and (topics is None or channel.topic in topics):
                self.report.messages += 1
                return self._message(channel, record)
        return None

    def _opcode_at(self, offset: int) -> int:
        with open(self.path, "rb") as stream:
            stream.seek(offset)
            byte = stream.read(1)
        return byte[0] if byte else 0

    def _stop(self, offset: int, problem: str) -> None:
        self.report.truncated_at = offset
        self.report.problem = problem

    # --- views ------------------------------------------------------------------------------

    def _add_channel(self, channel: Channel) -> None:
        schema = self._schemas.get(channel.schema_id)
        self.report.channels[channel.id] = ChannelInfo(
            channel.id, channel.schema_id, channel.topic, channel.message_encoding, dict(channel.metadata),
            schema.name if schema else "", schema.data.decode("utf-8", "replace") if schema else "",
            schema.encoding if schema else "")

    @staticmethod
    def _message(channel: ChannelInfo, message: Message) -> RawMessage:
        return RawMessage(channel, message.sequence, message.log_time, message.publish_time, message.data)


def read_bag(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawMessage], ScanReport]:
    """All readable messages of a bag (sorted by log time) and the report.

    Raises BagError for a file that is not MCAP or not a rosbag2 bag (profile other than ros2).
    """
    scanner = BagScanner(path)
    messages = list(scanner.messages(topics))
    if scanner.report.profile not in ("ros2", ""):
        raise errors.BagError(f"{path}: MCAP profile {scanner.report.profile!r} is not 'ros2'")
    messages.sort(key=lambda m: m.log_time)
    return messages, scanner.report
