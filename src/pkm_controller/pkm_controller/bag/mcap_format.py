"""MCAP record layouts (https://mcap.dev/spec, version 0), shared by the writer and the reader.

Every record is opcode (uint8), content length (uint64 little endian), content. Strings are a
uint32 byte length and UTF-8; byte arrays likewise (uint32 length) except Chunk.records (uint64);
maps are a uint32 byte length followed by key/value pairs.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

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


class Cursor:
    """Reads MCAP primitive fields from a bytes-like object; IndexError/struct.error past the end."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes | memoryview, pos: int = 0) -> None:
        self.data = data
        self.pos = pos

    def u16(self) -> int:
        (value,) = U16.unpack_from(self.data, self.pos)
        self.pos += 2
        return int(value)

    def u32(self) -> int:
        (value,) = U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return int(value)

    def u64(self) -> int:
        (value,) = U64.unpack_from(self.data, self.pos)
        self.pos += 8
        return int(value)

    def raw(self, size: int) -> bytes:
        if self.pos + size > len(self.data):
            raise IndexError("field runs past the end of its record")
        value = bytes(self.data[self.pos:self.pos + size])
        self.pos += size
        return value

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8")

    def byte_array(self) -> bytes:
        return self.raw(self.u32())

    def string_map(self) -> dict[str, str]:
        end = self.pos + self.u32()
        entries: dict[str, str] = {}
        while self.pos < end:
            key = self.string()
            entries[key] = self.string()
        return entries
