"""Plain CDR (XCDR1) bytes of the pkm stack's messages, built and parsed without rclpy.

Why this exists: publishing a typed rclpy message costs 45-85 us on this machine (the Python ->
C conversion of every field), while `publisher.publish(data)` of bytes that are already
serialised costs about 4 us, and a subscription created with `raw=True` hands its callback the
bytes without converting them. At 500-1000 messages a second per node the difference is most of
a core, so the nodes' real-time path builds and parses the bytes itself with the functions and
encoder classes here. This module imports only the standard library (no rclpy, no message
packages) so that it can be used and tested on its own; tests/test_cdr.py checks every encoder
and decoder against `rclpy.serialization` (rmw_fastrtps, i.e. Fast CDR).

Layout rules (plain CDR as rmw_fastrtps writes it for these types):

- A 4-byte encapsulation header: b"\\x00\\x01" (CDR, little-endian) or b"\\x00\\x00" (CDR,
  big-endian), then two option bytes (written as zero here, ignored when reading). Encoders
  here write little-endian; decoders read either byte order. Other encapsulations (parameter
  lists, XCDR2) are refused with a CdrError.
- Then the payload: the fields in declaration order, nested messages inline (a nested struct has
  no alignment or padding of its own). Every primitive is aligned to its own size (bool, int8
  and uint8: 1; int32, uint32: 4; float64: 8) counted from the start of the payload, i.e. from
  the byte after the header. Padding bytes are written as zero here; rclpy leaves them
  uninitialised, so they are never compared.
- string: uint32 length in bytes including a terminating NUL, the UTF-8 bytes, the NUL.
- sequence<T>: uint32 element count, then the elements. The alignment belongs to the first
  element, so an empty sequence<float64> is only its count, with no padding to 8 after it.
- T[N] (a fixed array): the N elements, no count.
- The message ends with its last field: no padding at the end.

`rclpy.serialization.serialize_message` returns a buffer sized by Fast DDS's size *estimate*,
which can be a few bytes longer than the message (8 bytes for a JointState: the estimate pads
every float64 sequence to 8, even an empty one); those trailing bytes are uninitialised memory
and subscribers ignore them. The encoders here produce the message and nothing more (equal to
that buffer up to the message's length, padding aside); the decoders ignore trailing bytes.

Decoding is as lenient as Fast CDR where it is (a string's NUL may be missing, a length of 0 reads
as ""; the option bytes of the header are ignored) and strict where garbage shows: a bool other
than 0 or 1, a string that is not UTF-8, a count that cannot fit in the bytes left, and any
truncation raise CdrError (never IndexError or struct.error).

Units: stamps are integer nanoseconds since the epoch (`stamp_ns`), split into the CDR Time
(int32 sec, uint32 nanosec) as sec = ns // 10**9 and nanosec = ns % 10**9 (so a negative stamp
has sec < 0 and 0 <= nanosec < 10**9); durations are integer nanoseconds the same way. Lengths
and positions are in metres, angles in radians, velocities in m/s (as in the messages).

Speed (500-1000 calls a second per stream): an encoder object serialises the constant parts of
its messages once (frame_id, joint names, source) and keeps the bytes of each string it has seen
(reason, binding); each call is one `struct.Struct.pack` of the header, the cached bytes, the
stamp and the floats. Its format is built per layout (per combination of sequence lengths and
string byte lengths) from the payload offset at which each field actually falls, since the
padding before a float64 depends on the lengths of everything before it, and is cached. The
decoders unpack runs of float64 with one compiled Struct, the waypoints of a trajectory with
`iter_unpack`, and skip decoding the strings that follow the stamp (frame_id, names) when their
bytes are those of the previous message of the same type.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, NamedTuple, TypeVar

__all__ = [
    "CDR_BE_HEADER",
    "CDR_LE_HEADER",
    "CdrError",
    "ControllerStateData",
    "ControllerStateEncoder",
    "JointStateData",
    "JointStateEncoder",
    "JointTrajectoryData",
    "JointTrajectoryEncoder",
    "JointTrajectoryPointData",
    "PlantStateData",
    "PoseStampedData",
    "PoseStampedEncoder",
    "SingularityMarginsData",
    "SingularityMarginsEncoder",
    "ToolSetpointData",
    "ToolSetpointEncoder",
    "ToolTrajectoryData",
    "ToolTrajectoryView",
    "ToolWaypointData",
    "decode_controller_state",
    "decode_joint_state",
    "decode_joint_trajectory",
    "decode_plant_state",
    "decode_pose_stamped",
    "decode_singularity_margins",
    "decode_tool_setpoint",
    "decode_tool_trajectory",
    "encode_controller_state",
    "encode_joint_state",
    "encode_joint_trajectory",
    "encode_plant_state",
    "encode_pose_stamped",
    "encode_singularity_margins",
    "encode_tool_setpoint",
    "encode_tool_trajectory",
    "open_tool_trajectory",
]

CDR_LE_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation header of little-endian plain CDR (what the encoders write)."""
CDR_BE_HEADER = b"\x00\x00\x00\x00"
"""Encapsulation header of big-endian plain CDR (read by the decoders)."""

Buffer = bytes | bytearray | memoryview
"""What the decoders accept: the bytes of a raw subscription, or any bytes-like view of them."""

_NS_PER_S = 1_000_000_000
_HEADER_SIZE = 4
# Layouts cached per encoder (one per combination of sequence lengths and string lengths);
# past this many the cache is emptied, so that a caller that varies them endlessly costs time
# but not memory.
_MAX_CACHED_LAYOUTS = 64
# Float64 runs up to this length keep their compiled Struct (decoders); longer runs compile one.
_MAX_CACHED_DOUBLE_RUN = 64
# Smallest CDR size of one element, for rejecting garbled counts before reading them: a string
# (its uint32 length), a JointTrajectoryPoint (four sequence counts and a Duration), a ToolWaypoint
# (a Duration and four float64).
_MIN_STRING_SIZE = 4
_MIN_TRAJECTORY_POINT_SIZE = 4 * 4 + 8
_MIN_WAYPOINT_SIZE = 8 + 4 * 8


class CdrError(ValueError):
    """Bytes that are not a valid CDR message of the expected type (truncated, garbled, an
    unsupported encapsulation), or values that the message cannot hold (a stamp outside the int32
    seconds of builtin_interfaces/Time, a fixed array of the wrong length, a non-number)."""


# --- encoding: layouts ------------------------------------------------------------------------

class _ConstantFields:
    """CDR bytes of constant fields (counts and strings) written from a known payload offset,
    padding included, to be cached and inserted into a layout as one blob."""

    __slots__ = ("_buffer", "offset")

    def __init__(self, offset: int) -> None:
        self.offset = offset
        self._buffer = bytearray()

    def _align(self, alignment: int) -> None:
        padding = -self.offset % alignment
        self._buffer += bytes(padding)
        self.offset += padding

    def uint32(self, value: int) -> None:
        self._align(4)
        self._buffer += struct.pack("<I", value)
        self.offset += 4

    def string(self, text: str) -> None:
        encoded = text.encode("utf-8") + b"\x00"
        self.uint32(len(encoded))
        self._buffer += encoded
        self.offset += len(encoded)

    def strings(self, texts: Sequence[str]) -> None:
        self.uint32(len(texts))
        for text in texts:
            self.string(text)

    def value(self) -> bytes:
        return bytes(self._buffer)


class _Layout:
    """A struct format for one message layout, built field by field from the payload offset at
    which each field falls (so that every padding is the one its actual position needs)."""

    __slots__ = ("_formats", "offset")

    def __init__(self, byte_order: str = "<", *, offset: int = 0, encapsulation: bool = True) -> None:
        """offset: payload offset (bytes after the encapsulation header) of the first field.
        With encapsulation the format starts with the 4-byte header as a "4s" field."""
        self._formats = [byte_order, "4s" if encapsulation else ""]
        self.offset = offset

    def align(self, alignment: int) -> None:
        padding = -self.offset % alignment
        if padding:
            self._formats.append(f"{padding}x")
            self.offset += padding

    def primitives(self, code: str, count: int = 1) -> None:
        """count consecutive primitives of struct code `code` (aligned to their size, max 8);
        nothing at all, not even padding, when count is 0."""
        if count == 0:
            return
        size = struct.calcsize(code)
        self.align(min(size, 8))
        self._formats.append(f"{count}{code}")
        self.offset += size * count

    def sequence(self, code: str, count: int) -> None:
        """A sequence of `count` primitives: its uint32 count, then the elements."""
        self.primitives("I")
        self.primitives(code, count)

    def string(self, encoded_size: int) -> None:
        """A string whose CDR bytes (uint32 length, UTF-8, NUL: see _string_bytes) are packed as
        one "Ns" field of encoded_size bytes, after the padding that aligns its length to 4."""
        self.align(4)
        self._formats.append(f"{encoded_size}s")
        self.offset += encoded_size

    def time(self) -> None:
        """A builtin_interfaces/Time or Duration: int32 sec, uint32 nanosec."""
        self.primitives("i")
        self.primitives("I")

    def constant_fields(self) -> _ConstantFields:
        """A writer for constant fields starting at the current offset (add it with `constant`)."""
        return _ConstantFields(self.offset)

    def constant(self, fields: _ConstantFields) -> bytes:
        """Append the bytes of `fields` as one "Ns" field; returns them (the value to pack)."""
        data = fields.value()
        if fields.offset != self.offset + len(data):
            raise AssertionError("constant fields were not written from the layout's offset")
        self._formats.append(f"{len(data)}s")
        self.offset += len(data)
        return data

    def compile(self) -> struct.Struct:
        return struct.Struct("".join(self._formats))


def _header_layout(frame_id: str, *constant_strings: str | Sequence[str]) -> tuple[_Layout, bytes]:
    """The layout of a std_msgs/Header (stamp packed per call, frame_id constant) followed by the
    message's constant strings (a str) or string sequences (a sequence of str), and those constant
    bytes (frame_id and the strings, padding included)."""
    layout = _Layout()
    layout.time()
    fields = layout.constant_fields()
    fields.string(frame_id)
    for value in constant_strings:
        if isinstance(value, str):
            fields.string(value)
        else:
            fields.strings(value)
    return layout, layout.constant(fields)


def _string_bytes(text: str) -> bytes:
    """CDR bytes of a string field without the padding before it: the uint32 length (bytes with
    the NUL), the UTF-8 bytes, the NUL."""
    encoded = text.encode("utf-8")
    return struct.pack("<I", len(encoded) + 1) + encoded + b"\x00"


class _StringCache:
    """The CDR bytes (see _string_bytes) of the strings an encoder has seen, kept up to a bound."""

    __slots__ = ("_bytes",)

    def __init__(self) -> None:
        self._bytes: dict[str, bytes] = {}

    def get(self, text: str) -> bytes:
        cached = self._bytes.get(text)
        if cached is None:
            if len(self._bytes) >= 4 * _MAX_CACHED_LAYOUTS:
                self._bytes.clear()
            cached = self._bytes[text] = _string_bytes(text)
        return cached


def _encoding_error(type_name: str, error: Exception) -> CdrError:
    return CdrError(f"cannot encode {type_name}: {error} (a stamp outside int32 seconds, a fixed "
                    "array of the wrong length, a value of the wrong type or out of range?)")


# --- encoders ---------------------------------------------------------------------------------

class JointStateEncoder:
    """sensor_msgs/JointState bytes for one frame_id and one list of joint names.

    The header's frame_id and the names are serialised once; each `encode` packs the stamp and
    the three float64 sequences with one precompiled struct per combination of their lengths.
    """

    __slots__ = ("_layouts", "_prefix", "frame_id", "names")

    def __init__(self, frame_id: str, names: Sequence[str]) -> None:
        self.frame_id = frame_id
        self.names = tuple(names)
        _, self._prefix = _header_layout(frame_id, self.names)
        self._layouts: dict[tuple[int, int, int], struct.Struct] = {}

    def _layout(self, lengths: tuple[int, int, int]) -> struct.Struct:
        layout, _ = _header_layout(self.frame_id, self.names)
        for count in lengths:
            layout.sequence("d", count)
        if len(self._layouts) >= _MAX_CACHED_LAYOUTS:
            self._layouts.clear()
        compiled = self._layouts[lengths] = layout.compile()
        return compiled

    def encode(self, stamp_ns: int, positions: Sequence[float], velocities: Sequence[float],
               efforts: Sequence[float]) -> bytes:
        """CDR of a JointState stamped `stamp_ns` (ns since the epoch) with these positions (m or
        rad), velocities (m/s or rad/s) and efforts (N or N m); any of them may be empty."""
        lengths = (len(positions), len(velocities), len(efforts))
        compiled = self._layouts.get(lengths) or self._layout(lengths)
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        try:
            return compiled.pack(CDR_LE_HEADER, sec, nanosec, self._prefix, lengths[0], *positions,
                                 lengths[1], *velocities, lengths[2], *efforts)
        except (struct.error, TypeError) as error:
            raise _encoding_error("sensor_msgs/JointState", error) from error


class JointTrajectoryEncoder:
    """trajectory_msgs/JointTrajectory bytes with exactly one point (positions and velocities;
    accelerations and effort empty) for one frame_id and one list of joint names."""

    __slots__ = ("_layouts", "_prefix", "frame_id", "joint_names")

    def __init__(self, frame_id: str, joint_names: Sequence[str]) -> None:
        self.frame_id = frame_id
        self.joint_names = tuple(joint_names)
        self._layouts: dict[tuple[int, int], struct.Struct] = {}
        self._prefix = self._start_layout()[1]

    def _start_layout(self) -> tuple[_Layout, bytes]:
        layout = _Layout()
        layout.time()
        fields = layout.constant_fields()
        fields.string(self.frame_id)
        fields.strings(self.joint_names)
        fields.uint32(1)  # points: one
        return layout, layout.constant(fields)

    def _layout(self, lengths: tuple[int, int]) -> struct.Struct:
        layout, _ = self._start_layout()
        layout.sequence("d", lengths[0])  # positions
        layout.sequence("d", lengths[1])  # velocities
        layout.sequence("d", 0)  # accelerations
        layout.sequence("d", 0)  # effort
        layout.time()  # time_from_start
        if len(self._layouts) >= _MAX_CACHED_LAYOUTS:
            self._layouts.clear()
        compiled = self._layouts[lengths] = layout.compile()
        return compiled

    def encode(self, stamp_ns: int, positions: Sequence[float], velocities: Sequence[float],
               time_from_start_ns: int) -> bytes:
        """CDR of a one-point JointTrajectory stamped `stamp_ns` (ns since the epoch): the point's
        positions (m or rad), velocities (m/s or rad/s) and time_from_start (ns)."""
        lengths = (len(positions), len(velocities))
        compiled = self._layouts.get(lengths) or self._layout(lengths)
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        duration_sec, duration_nanosec = divmod(time_from_start_ns, _NS_PER_S)
        try:
            return compiled.pack(CDR_LE_HEADER, sec, nanosec, self._prefix, lengths[0], *positions,
                                 lengths[1], *velocities, 0, 0, duration_sec, duration_nanosec)
        except (struct.error, TypeError) as error:
            raise _encoding_error("trajectory_msgs/JointTrajectory", error) from error


class PoseStampedEncoder:
    """geometry_msgs/PoseStamped bytes for one frame_id (one fixed layout: a single pack)."""

    __slots__ = ("_prefix", "_struct", "frame_id")

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        layout, self._prefix = _header_layout(frame_id)
        layout.primitives("d", 3)  # pose.position x, y, z
        layout.primitives("d", 4)  # pose.orientation x, y, z, w
        self._struct = layout.compile()

    def encode(self, stamp_ns: int, position: Sequence[float], orientation: Sequence[float]) -> bytes:
        """CDR of a PoseStamped stamped `stamp_ns` (ns since the epoch): position (x, y, z) in
        metres, orientation the quaternion (x, y, z, w)."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        try:
            return self._struct.pack(CDR_LE_HEADER, sec, nanosec, self._prefix, *position, *orientation)
        except (struct.error, TypeError) as error:
            raise _encoding_error("geometry_msgs/PoseStamped", error) from error


class ToolSetpointEncoder:
    """pkm_interfaces/ToolSetpoint bytes for one frame_id (one fixed layout: a single pack)."""

    __slots__ = ("_prefix", "_struct", "frame_id")

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        layout, self._prefix = _header_layout(frame_id)
        layout.primitives("d", 4)  # x, y, beta, feed_rate
        self._struct = layout.compile()

    def encode(self, stamp_ns: int, x: float, y: float, beta: float, feed_rate: float) -> bytes:
        """CDR of a ToolSetpoint stamped `stamp_ns` (ns since the epoch): x, y in metres, beta in
        radians, feed_rate in m/s (0: the controller's default)."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        try:
            return self._struct.pack(CDR_LE_HEADER, sec, nanosec, self._prefix, x, y, beta, feed_rate)
        except (struct.error, TypeError) as error:
            raise _encoding_error("pkm_interfaces/ToolSetpoint", error) from error


class ControllerStateEncoder:
    """pkm_interfaces/ControllerState bytes for one frame_id and one list of joint names.

    The frame_id and joint names are serialised once, the reason string once per value; each
    `encode` is one pack, with one precompiled struct per combination of the sequence lengths
    and the reason's encoded length (a reason with changing text costs its UTF-8 encoding, not a
    new layout, as long as its length repeats).
    """

    __slots__ = ("_layouts", "_prefix", "_strings", "frame_id", "joint_names")

    def __init__(self, frame_id: str, joint_names: Sequence[str]) -> None:
        self.frame_id = frame_id
        self.joint_names = tuple(joint_names)
        _, self._prefix = _header_layout(frame_id, self.joint_names)
        self._layouts: dict[tuple[int, int, int, int, int], struct.Struct] = {}
        self._strings = _StringCache()

    def _layout(self, key: tuple[int, int, int, int, int]) -> struct.Struct:
        layout, _ = _header_layout(self.frame_id, self.joint_names)
        for count in key[:4]:  # reference_positions, reference_velocities, feedback/error_positions
            layout.sequence("d", count)
        layout.primitives("d", 4 * 3)  # reference_tool, feedback_tool, error_tool, goal_tool
        layout.primitives("B", 2)  # mode, status
        layout.primitives("i")  # refused_index
        layout.string(key[4])  # reason
        layout.time()  # last_command_stamp
        layout.primitives("?")  # arrived
        if len(self._layouts) >= _MAX_CACHED_LAYOUTS:
            self._layouts.clear()
        compiled = self._layouts[key] = layout.compile()
        return compiled

    def encode(self, stamp_ns: int, *, reference_positions: Sequence[float],
               reference_velocities: Sequence[float], feedback_positions: Sequence[float],
               error_positions: Sequence[float], reference_tool: Sequence[float],
               feedback_tool: Sequence[float], error_tool: Sequence[float], goal_tool: Sequence[float],
               mode: int, status: int, reason: str, last_command_stamp_ns: int, arrived: bool,
               refused_index: int = -1) -> bytes:
        """CDR of a ControllerState stamped `stamp_ns` (ns since the epoch). Joint values in m and
        m/s in joint_names order; the *_tool triples are (x m, y m, beta rad); mode and status are
        the uint8 constants of ControllerState.msg; last_command_stamp_ns in ns since the epoch;
        refused_index: the refused waypoint (-1: none)."""
        try:
            reason_bytes = self._strings.get(reason)
            key = (len(reference_positions), len(reference_velocities), len(feedback_positions),
                   len(error_positions), len(reason_bytes))
            compiled = self._layouts.get(key) or self._layout(key)
            sec, nanosec = divmod(stamp_ns, _NS_PER_S)
            command_sec, command_nanosec = divmod(last_command_stamp_ns, _NS_PER_S)
            return compiled.pack(
                CDR_LE_HEADER, sec, nanosec, self._prefix,
                key[0], *reference_positions, key[1], *reference_velocities,
                key[2], *feedback_positions, key[3], *error_positions,
                *reference_tool, *feedback_tool, *error_tool, *goal_tool,
                mode, status, refused_index, reason_bytes, command_sec, command_nanosec, arrived)
        except (struct.error, TypeError, UnicodeEncodeError) as error:
            raise _encoding_error("pkm_interfaces/ControllerState", error) from error


class SingularityMarginsEncoder:
    """pkm_interfaces/SingularityMargins bytes for one frame_id and one source ("commanded" or
    "measured"). The binding and reason strings are serialised once per value; one precompiled
    struct per pair of their encoded lengths."""

    __slots__ = ("_layouts", "_prefix", "_strings", "frame_id", "source")

    def __init__(self, frame_id: str, source: str) -> None:
        self.frame_id = frame_id
        self.source = source
        _, self._prefix = _header_layout(frame_id, source)
        self._layouts: dict[tuple[int, int], struct.Struct] = {}
        self._strings = _StringCache()

    def _layout(self, key: tuple[int, int]) -> struct.Struct:
        layout, _ = _header_layout(self.frame_id, self.source)
        # x, y, beta, lambda_1, lambda_2, det_a, serial_1, serial_2, m_a, m_b, margin
        layout.primitives("d", 11)
        layout.string(key[0])  # binding
        # lambda_min, lambda_max, leg3_min, decelerate/halt_threshold, leaving_multiplier,
        # velocity_scale
        layout.primitives("d", 7)
        layout.primitives("b")  # status
        layout.string(key[1])  # reason
        if len(self._layouts) >= _MAX_CACHED_LAYOUTS:
            self._layouts.clear()
        compiled = self._layouts[key] = layout.compile()
        return compiled

    def encode(self, stamp_ns: int, *, x: float, y: float, beta: float, lambda_1: float,
               lambda_2: float, det_a: float, serial_1: float, serial_2: float, m_a: float,
               m_b: float, margin: float, binding: str, lambda_min: float, lambda_max: float,
               leg3_min: float, decelerate_threshold: float, halt_threshold: float,
               leaving_multiplier: float, velocity_scale: float, status: int, reason: str) -> bytes:
        """CDR of a SingularityMargins stamped `stamp_ns` (ns since the epoch): the pose (x, y in
        m, beta in rad), the dimensionless margins and thresholds, velocity_scale in [0, 1] and
        status, an int8 constant of SingularityMargins.msg."""
        try:
            binding_bytes = self._strings.get(binding)
            reason_bytes = self._strings.get(reason)
            key = (len(binding_bytes), len(reason_bytes))
            compiled = self._layouts.get(key) or self._layout(key)
            sec, nanosec = divmod(stamp_ns, _NS_PER_S)
            return compiled.pack(
                CDR_LE_HEADER, sec, nanosec, self._prefix,
                x, y, beta, lambda_1, lambda_2, det_a, serial_1, serial_2, m_a, m_b, margin,
                binding_bytes, lambda_min, lambda_max, leg3_min, decelerate_threshold,
                halt_threshold, leaving_multiplier, velocity_scale, status, reason_bytes)
        except (struct.error, TypeError, UnicodeEncodeError) as error:
            raise _encoding_error("pkm_interfaces/SingularityMargins", error) from error


# --- encoders as functions (the encoder objects of recent arguments are kept) ---------------

@functools.lru_cache(maxsize=16)
def _joint_state_encoder(frame_id: str, names: tuple[str, ...]) -> JointStateEncoder:
    return JointStateEncoder(frame_id, names)


@functools.lru_cache(maxsize=16)
def _joint_trajectory_encoder(frame_id: str, joint_names: tuple[str, ...]) -> JointTrajectoryEncoder:
    return JointTrajectoryEncoder(frame_id, joint_names)


@functools.lru_cache(maxsize=16)
def _pose_stamped_encoder(frame_id: str) -> PoseStampedEncoder:
    return PoseStampedEncoder(frame_id)


@functools.lru_cache(maxsize=16)
def _tool_setpoint_encoder(frame_id: str) -> ToolSetpointEncoder:
    return ToolSetpointEncoder(frame_id)


@functools.lru_cache(maxsize=16)
def _controller_state_encoder(frame_id: str, joint_names: tuple[str, ...]) -> ControllerStateEncoder:
    return ControllerStateEncoder(frame_id, joint_names)


@functools.lru_cache(maxsize=16)
def _singularity_margins_encoder(frame_id: str, source: str) -> SingularityMarginsEncoder:
    return SingularityMarginsEncoder(frame_id, source)


def encode_joint_state(stamp_ns: int, frame_id: str, names: Sequence[str], positions: Sequence[float],
                       velocities: Sequence[float], efforts: Sequence[float]) -> bytes:
    """CDR of a sensor_msgs/JointState (see JointStateEncoder.encode for units)."""
    return _joint_state_encoder(frame_id, tuple(names)).encode(stamp_ns, positions, velocities, efforts)


def encode_joint_trajectory(stamp_ns: int, frame_id: str, joint_names: Sequence[str],
                            positions: Sequence[float], velocities: Sequence[float],
                            time_from_start_ns: int) -> bytes:
    """CDR of a one-point trajectory_msgs/JointTrajectory (see JointTrajectoryEncoder.encode)."""
    return _joint_trajectory_encoder(frame_id, tuple(joint_names)).encode(
        stamp_ns, positions, velocities, time_from_start_ns)


def encode_pose_stamped(stamp_ns: int, frame_id: str, position: Sequence[float],
                        orientation: Sequence[float]) -> bytes:
    """CDR of a geometry_msgs/PoseStamped: position (x, y, z) m, orientation quaternion (x, y, z, w)."""
    return _pose_stamped_encoder(frame_id).encode(stamp_ns, position, orientation)


def encode_tool_setpoint(stamp_ns: int, frame_id: str, x: float, y: float, beta: float,
                         feed_rate: float) -> bytes:
    """CDR of a pkm_interfaces/ToolSetpoint: x, y m, beta rad, feed_rate m/s (0: default feed)."""
    return _tool_setpoint_encoder(frame_id).encode(stamp_ns, x, y, beta, feed_rate)


def encode_controller_state(*, stamp_ns: int, frame_id: str, joint_names: Sequence[str],
                            reference_positions: Sequence[float], reference_velocities: Sequence[float],
                            feedback_positions: Sequence[float], error_positions: Sequence[float],
                            reference_tool: Sequence[float], feedback_tool: Sequence[float],
                            error_tool: Sequence[float], goal_tool: Sequence[float], mode: int,
                            status: int, reason: str, last_command_stamp_ns: int, arrived: bool,
                            refused_index: int = -1) -> bytes:
    """CDR of a pkm_interfaces/ControllerState, one keyword per field (header as stamp_ns and
    frame_id, last_command_stamp as last_command_stamp_ns); see ControllerStateEncoder.encode."""
    return _controller_state_encoder(frame_id, tuple(joint_names)).encode(
        stamp_ns, reference_positions=reference_positions, reference_velocities=reference_velocities,
        feedback_positions=feedback_positions, error_positions=error_positions,
        reference_tool=reference_tool, feedback_tool=feedback_tool, error_tool=error_tool,
        goal_tool=goal_tool, mode=mode, status=status, reason=reason,
        last_command_stamp_ns=last_command_stamp_ns, arrived=arrived, refused_index=refused_index)


def encode_singularity_margins(*, stamp_ns: int, frame_id: str, source: str, x: float, y: float,
                               beta: float, lambda_1: float, lambda_2: float, det_a: float,
                               serial_1: float, serial_2: float, m_a: float, m_b: float, margin: float,
                               binding: str, lambda_min: float, lambda_max: float, leg3_min: float,
                               decelerate_threshold: float, halt_threshold: float,
                               leaving_multiplier: float, velocity_scale: float, status: int,
                               reason: str) -> bytes:
    """CDR of a pkm_interfaces/SingularityMargins, one keyword per field (header as stamp_ns and
    frame_id); see SingularityMarginsEncoder.encode for units."""
    return _singularity_margins_encoder(frame_id, source).encode(
        stamp_ns, x=x, y=y, beta=beta, lambda_1=lambda_1, lambda_2=lambda_2, det_a=det_a,
        serial_1=serial_1, serial_2=serial_2, m_a=m_a, m_b=m_b, margin=margin, binding=binding,
        lambda_min=lambda_min, lambda_max=lambda_max, leg3_min=leg3_min,
        decelerate_threshold=decelerate_threshold, halt_threshold=halt_threshold,
        leaving_multiplier=leaving_multiplier, velocity_scale=velocity_scale, status=status,
        reason=reason)


class _Writer:
    """CDR bytes written field by field (each primitive aligned to its size from the payload
    start): for the rare messages (a few a second), where a cached layout buys nothing."""

    __slots__ = ("_data",)

    def __init__(self) -> None:
        self._data = bytearray(CDR_LE_HEADER)

    def _align(self, alignment: int) -> None:
        self._data += bytes(-(len(self._data) - _HEADER_SIZE) % alignment)

    def primitive(self, code: str, value: float | int | bool) -> None:
        size = struct.calcsize(code)
        self._align(min(size, 8))
        self._data += struct.pack("<" + code, value)

    def time(self, stamp_ns: int) -> None:
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        self.primitive("i", sec)
        self.primitive("I", nanosec)

    def string(self, text: str) -> None:
        self._align(4)
        self._data += _string_bytes(text)

    def strings(self, texts: Sequence[str]) -> None:
        self.primitive("I", len(texts))
        for text in texts:
            self.string(text)

    def values(self, code: str, values: Sequence[float]) -> None:
        """Consecutive primitives of one type (a fixed-size array, or the elements of a sequence
        or of a struct sequence whose fields all have this type): aligned once, and only when
        there is any (as Fast CDR does for an empty sequence)."""
        if values:
            self._align(min(struct.calcsize(code), 8))
            self._data += struct.pack(f"<{len(values)}{code}", *values)

    def value(self) -> bytes:
        return bytes(self._data)


def encode_plant_state(*, stamp_ns: int, frame_id: str, state: int, fault_code: int, reason: str,
                       faulted_axes: Sequence[str], controller: str, foreign_publishers: Sequence[str],
                       foreign_commands_refused: int, command_age: float) -> bytes:
    """CDR of a pkm_interfaces/PlantState (field meanings in PlantState.msg): state and fault_code
    are its uint8 constants, foreign_commands_refused a uint32 count, command_age in s."""
    try:
        writer = _Writer()
        writer.time(stamp_ns)
        writer.string(frame_id)
        writer.primitive("B", state)
        writer.primitive("B", fault_code)
        writer.string(reason)
        writer.strings(faulted_axes)
        writer.string(controller)
        writer.strings(foreign_publishers)
        writer.primitive("I", foreign_commands_refused)
        writer.primitive("d", command_age)
        return writer.value()
    except (struct.error, TypeError, UnicodeEncodeError) as error:
        raise _encoding_error("pkm_interfaces/PlantState", error) from error


class MarkerData(NamedTuple):
    """The fields of a visualization_msgs/Marker that a scene sets (the others stay at their
    defaults: no texture, no UV coordinates, no mesh): ns, id, type and action (Marker's
    constants), pose position (m) and orientation (quaternion x, y, z, w), scale (m), color
    (r, g, b, a, 0..1), points (m), colors (one per point, or none), text, lifetime (ns; 0 = until
    replaced), frame_locked."""

    ns: str
    marker_id: int
    marker_type: int
    action: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]
    points: Sequence[tuple[float, float, float]] = ()
    colors: Sequence[tuple[float, float, float, float]] = ()
    text: str = ""
    lifetime_ns: int = 0
    frame_locked: bool = False


def encode_marker_array(stamp_ns: int, frame_id: str, markers: Sequence[MarkerData]) -> bytes:
    """CDR of a visualization_msgs/MarkerArray whose markers all carry the header (stamp_ns ns
    since the epoch, frame_id): the bytes rclpy serialises for the same typed message, its padding
    zero where rclpy leaves it uninitialised, at a fraction of the cost of building one (a scene
    of 20 markers: typed Marker objects and their conversion in publish were most of the scene
    node's CPU)."""
    try:
        writer = _Writer()
        writer.primitive("I", len(markers))
        for marker in markers:
            writer.time(stamp_ns)
            writer.string(frame_id)
            writer.string(marker.ns)
            writer.values("i", (marker.marker_id, marker.marker_type, marker.action))
            writer.values("d", (*marker.position, *marker.orientation, *marker.scale))
            writer.values("f", marker.color)
            writer.time(marker.lifetime_ns)
            writer.primitive("?", marker.frame_locked)
            writer.primitive("I", len(marker.points))
            writer.values("d", [v for point in marker.points for v in point])
            writer.primitive("I", len(marker.colors))
            writer.values("f", [v for color in marker.colors for v in color])
            writer.string("")  # texture_resource
            writer.time(0)  # texture (sensor_msgs/CompressedImage): header stamp, frame_id, format, data
            writer.string("")
            writer.string("")
            writer.primitive("I", 0)
            writer.primitive("I", 0)  # uv_coordinates
            writer.string(marker.text)
            writer.string("")  # mesh_resource
            writer.string("")  # mesh_file (visualization_msgs/MeshFile): filename, data
            writer.primitive("I", 0)
            writer.primitive("?", False)  # mesh_use_embedded_materials
        return writer.value()
    except (struct.error, TypeError, ValueError, OverflowError, UnicodeEncodeError) as error:
        raise _encoding_error("visualization_msgs/MarkerArray", error) from error


def _waypoint_layout(byte_order: str, offset: int) -> struct.Struct:
    """The struct of one pkm_interfaces/ToolWaypoint starting at payload offset `offset`:
    time_from_start (int32 sec, uint32 nanosec) then x, y, beta, feed_rate (float64), with the
    padding before the float64 that this offset needs. Only offset % 8 matters."""
    layout = _Layout(byte_order, offset=offset % 8, encapsulation=False)
    layout.time()
    layout.primitives("d", 4)
    return layout.compile()


def encode_tool_trajectory(stamp_ns: int, frame_id: str,
                           points: Sequence[tuple[int, float, float, float, float]]) -> bytes:
    """CDR of a pkm_interfaces/ToolTrajectory stamped `stamp_ns` (ns since the epoch); each point
    is (time_from_start ns, x m, y m, beta rad, feed_rate m/s)."""
    layout, prefix = _header_layout(frame_id)
    layout.primitives("I")  # number of points
    sec, nanosec = divmod(stamp_ns, _NS_PER_S)
    offset = layout.offset
    records: dict[int, struct.Struct] = {}  # by payload offset % 8
    try:
        parts = [layout.compile().pack(CDR_LE_HEADER, sec, nanosec, prefix, len(points))]
        for time_from_start_ns, x, y, beta, feed_rate in points:
            record = records.get(offset % 8)
            if record is None:
                record = records[offset % 8] = _waypoint_layout("<", offset)
            duration_sec, duration_nanosec = divmod(time_from_start_ns, _NS_PER_S)
            parts.append(record.pack(duration_sec, duration_nanosec, x, y, beta, feed_rate))
            offset += record.size
    except (struct.error, TypeError, ValueError) as error:
        raise _encoding_error("pkm_interfaces/ToolTrajectory", error) from error
    return b"".join(parts)


# --- decoding ---------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class JointStateData:
    """A sensor_msgs/JointState: stamp in ns since the epoch; values in the message's units."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class JointTrajectoryPointData(NamedTuple):
    """A trajectory_msgs/JointTrajectoryPoint; time_from_start in ns."""

    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    accelerations: tuple[float, ...]
    effort: tuple[float, ...]
    time_from_start_ns: int


class JointTrajectoryData(NamedTuple):
    """A trajectory_msgs/JointTrajectory: (stamp_ns, frame_id, joint_names, points)."""

    stamp_ns: int
    frame_id: str
    joint_names: tuple[str, ...]
    points: tuple[JointTrajectoryPointData, ...]


@dataclass(frozen=True, slots=True)
class PoseStampedData:
    """A geometry_msgs/PoseStamped: position (x, y, z) m, orientation quaternion (x, y, z, w)."""

    stamp_ns: int
    frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class ToolSetpointData:
    """A pkm_interfaces/ToolSetpoint: x, y m, beta rad, feed_rate m/s."""

    stamp_ns: int
    frame_id: str
    x: float
    y: float
    beta: float
    feed_rate: float


@dataclass(frozen=True, slots=True)
class ToolWaypointData:
    """A pkm_interfaces/ToolWaypoint: time_from_start ns, x, y m, beta rad, feed_rate m/s."""

    time_from_start_ns: int
    x: float
    y: float
    beta: float
    feed_rate: float


@dataclass(frozen=True, slots=True)
class ToolTrajectoryData:
    """A pkm_interfaces/ToolTrajectory: stamp ns since the epoch and its waypoints."""

    stamp_ns: int
    frame_id: str
    points: tuple[ToolWaypointData, ...]


@dataclass(frozen=True, slots=True)
class ControllerStateData:
    """A pkm_interfaces/ControllerState (field meanings and units in ControllerState.msg)."""

    stamp_ns: int
    frame_id: str
    joint_names: tuple[str, ...]
    reference_positions: tuple[float, ...]
    reference_velocities: tuple[float, ...]
    feedback_positions: tuple[float, ...]
    error_positions: tuple[float, ...]
    reference_tool: tuple[float, float, float]
    feedback_tool: tuple[float, float, float]
    error_tool: tuple[float, float, float]
    goal_tool: tuple[float, float, float]
    mode: int
    status: int
    reason: str
    last_command_stamp_ns: int
    arrived: bool
    refused_index: int = -1


@dataclass(frozen=True, slots=True)
class SingularityMarginsData:
    """A pkm_interfaces/SingularityMargins (field meanings and units in SingularityMargins.msg)."""

    stamp_ns: int
    frame_id: str
    source: str
    x: float
    y: float
    beta: float
    lambda_1: float
    lambda_2: float
    det_a: float
    serial_1: float
    serial_2: float
    m_a: float
    m_b: float
    margin: float
    binding: str
    lambda_min: float
    lambda_max: float
    leg3_min: float
    decelerate_threshold: float
    halt_threshold: float
    leaving_multiplier: float
    velocity_scale: float
    status: int
    reason: str


@dataclass(frozen=True, slots=True)
class PlantStateData:
    """A pkm_interfaces/PlantState (field meanings and units in PlantState.msg)."""

    stamp_ns: int
    frame_id: str
    state: int
    fault_code: int
    reason: str
    faulted_axes: tuple[str, ...]
    controller: str
    foreign_publishers: tuple[str, ...]
    foreign_commands_refused: int
    command_age: float


class _Unpackers:
    """Compiled structs of one byte order ("<" or ">")."""

    def __init__(self, byte_order: str) -> None:
        self.byte_order = byte_order
        self.uint32 = struct.Struct(byte_order + "I")
        self.int32 = struct.Struct(byte_order + "i")
        self.time = struct.Struct(byte_order + "iI")
        self.uint8 = struct.Struct(byte_order + "B")
        self.int8 = struct.Struct(byte_order + "b")
        self.two_uint8 = struct.Struct(byte_order + "BB")
        self._double_runs: dict[int, struct.Struct] = {}
        self._waypoints: dict[int, struct.Struct] = {}

    def doubles(self, count: int) -> struct.Struct:
        """The struct of `count` consecutive float64 (no padding: the caller aligns to 8)."""
        compiled = self._double_runs.get(count)
        if compiled is None:
            compiled = struct.Struct(f"{self.byte_order}{count}d")
            if count <= _MAX_CACHED_DOUBLE_RUN:
                self._double_runs[count] = compiled
        return compiled

    def waypoint(self, offset: int) -> struct.Struct:
        """The struct of a ToolWaypoint starting at payload offset `offset` (padding included)."""
        compiled = self._waypoints.get(offset % 8)
        if compiled is None:
            compiled = self._waypoints[offset % 8] = _waypoint_layout(self.byte_order, offset)
        return compiled


_LITTLE_ENDIAN = _Unpackers("<")
_BIG_ENDIAN = _Unpackers(">")


_Value = TypeVar("_Value")


class _StringFieldsMemo(Generic[_Value]):
    """The raw bytes and decoded values of the string fields that follow the stamp in the last
    message of one type decoded (frame_id, and names or source), so that a stream whose strings
    do not change skips decoding them: equal bytes at the same offset, in the same byte order,
    decode to equal values. One entry, replaced as a whole (one reference store), so that threads
    decoding different streams can share it."""

    __slots__ = ("last",)

    def __init__(self) -> None:
        self.last: tuple[_Unpackers, bytes, _Value] | None = None


class _Reader:
    """Reads CDR fields in order from the bytes of one message.

    `position` indexes the data; the payload starts at index 4, so a field aligned to n bytes in
    the payload starts at an index i with (i - 4) % n == 0, after (4 - i) % n bytes of padding:
    -i & 3 for n = 4 (4 is a multiple of 4) and (4 - i) & 7 for n = 8.
    """

    __slots__ = ("_data", "_end", "_unpack", "position")

    def __init__(self, data: Buffer) -> None:
        if len(data) < _HEADER_SIZE:
            raise CdrError(f"{len(data)} bytes: shorter than the 4-byte encapsulation header")
        if data[0] != 0 or data[1] > 1:
            raise CdrError(f"unsupported encapsulation 0x{bytes(data[:2]).hex()}: only plain CDR is "
                           "read (0x0001 little-endian, 0x0000 big-endian), not parameter lists or XCDR2")
        self._unpack = _LITTLE_ENDIAN if data[1] == 1 else _BIG_ENDIAN
        self._data = data
        self._end = len(data)
        self.position = _HEADER_SIZE

    def _truncated(self, what: str, size: int, position: int) -> CdrError:
        return CdrError(f"truncated: {what} needs {size} bytes at payload offset "
                        f"{position - _HEADER_SIZE}, {self._end - position} left")

    def _check_count(self, count: int, min_element_size: int, what: str) -> None:
        if count * min_element_size > self._end - self.position:
            raise CdrError(f"garbled or truncated: {count} {what} cannot fit in the "
                           f"{self._end - self.position} bytes left")

    def uint32(self) -> int:
        position = self.position
        position += -position & 3
        value: int = self._unpack.uint32.unpack_from(self._data, position)[0]
        self.position = position + 4
        return value

    def time_ns(self) -> int:
        """A builtin_interfaces/Time or Duration, in ns."""
        position = self.position
        position += -position & 3
        sec, nanosec = self._unpack.time.unpack_from(self._data, position)
        self.position = position + 8
        stamp_ns: int = sec * _NS_PER_S + nanosec
        return stamp_ns

    def string(self) -> str:
        data = self._data
        position = self.position
        position += -position & 3
        length: int = self._unpack.uint32.unpack_from(data, position)[0]
        start = position + 4
        end = start + length
        if end > self._end:
            raise self._truncated("a string", length, start)
        self.position = end
        # The NUL is dropped when present (as Fast CDR does: it also reads a length of 0 as "").
        if length and data[end - 1] == 0:
            end -= 1
        return str(data[start:end], "utf-8")

    def strings(self) -> tuple[str, ...]:
        count = self.uint32()
        self._check_count(count, _MIN_STRING_SIZE, "strings")
        string = self.string
        return tuple([string() for _ in range(count)])

    def doubles(self, count: int) -> tuple[float, ...]:
        """`count` consecutive float64 (aligned to 8 only when there is at least one)."""
        if count == 0:
            return ()
        position = self.position
        position += (4 - position) & 7
        end = position + 8 * count
        if end > self._end:
            raise self._truncated(f"{count} float64", 8 * count, position)
        values: tuple[float, ...] = self._unpack.doubles(count).unpack_from(self._data, position)
        self.position = end
        return values

    def double_sequence(self) -> tuple[float, ...]:
        """A sequence<float64>: its uint32 count, then (aligned to 8 if any) the values."""
        data = self._data
        position = self.position
        position += -position & 3
        count: int = self._unpack.uint32.unpack_from(data, position)[0]
        position += 4
        if count == 0:
            self.position = position
            return ()
        position += (4 - position) & 7
        end = position + 8 * count  # checked before a Struct of `count` float64 is compiled
        if end > self._end:
            raise self._truncated(f"{count} float64", 8 * count, position)
        values: tuple[float, ...] = self._unpack.doubles(count).unpack_from(data, position)
        self.position = end
        return values

    def memoized(self, memo: _StringFieldsMemo[_Value], read: Callable[[_Reader], _Value]) -> _Value:
        """read(self), or the value memo holds for the same bytes at this position."""
        start = self.position
        last = memo.last
        if last is not None and last[0] is self._unpack:
            end = start + len(last[1])
            if self._data[start:end] == last[1]:
                self.position = end
                return last[2]
        value = read(self)
        memo.last = (self._unpack, bytes(self._data[start:self.position]), value)
        return value

    def uint8_pair(self) -> tuple[int, int]:
        first, second = self._unpack.two_uint8.unpack_from(self._data, self.position)
        self.position += 2
        return first, second

    def int32(self) -> int:
        position = self.position
        position += -position & 3
        value: int = self._unpack.int32.unpack_from(self._data, position)[0]
        self.position = position + 4
        return value

    def int8(self) -> int:
        value: int = self._unpack.int8.unpack_from(self._data, self.position)[0]
        self.position += 1
        return value

    def boolean(self) -> bool:
        value: int = self._unpack.uint8.unpack_from(self._data, self.position)[0]
        if value > 1:
            raise CdrError(f"garbled: a bool of value {value} at payload offset "
                           f"{self.position - _HEADER_SIZE}")
        self.position += 1
        return value == 1

    def joint_trajectory_points(self) -> tuple[JointTrajectoryPointData, ...]:
        count = self.uint32()
        self._check_count(count, _MIN_TRAJECTORY_POINT_SIZE, "JointTrajectoryPoints")
        return tuple([
            JointTrajectoryPointData(self.double_sequence(), self.double_sequence(),
                                     self.double_sequence(), self.double_sequence(), self.time_ns())
            for _ in range(count)])

    def tool_waypoints(self) -> tuple[ToolWaypointData, ...]:
        """A sequence<pkm_interfaces/ToolWaypoint>, read in bulk: records are read one by one
        only while their layout changes with their offset (the first one may need padding before
        its float64); from the first record whose size keeps the next one at the same offset
        modulo 8, all the rest have its layout and are unpacked with one iter_unpack."""
        count = self.uint32()
        self._check_count(count, _MIN_WAYPOINT_SIZE, "ToolWaypoints")
        records: list[tuple[int, int, float, float, float, float]] = []
        left = count
        while left:
            position = self.position
            offset = position - _HEADER_SIZE
            record = self._unpack.waypoint(offset)
            if (offset + record.size) % 8 == offset % 8:
                end = position + record.size * left
                if end > self._end:
                    raise self._truncated(f"{left} ToolWaypoints", record.size * left, position)
                records.extend(record.iter_unpack(memoryview(self._data)[position:end]))
                self.position = end
                break
            if position + record.size > self._end:
                raise self._truncated("a ToolWaypoint", record.size, position)
            records.append(record.unpack_from(self._data, position))
            self.position = position + record.size
            left -= 1
        return tuple([ToolWaypointData(sec * _NS_PER_S + nanosec, x, y, beta, feed_rate)
                      for sec, nanosec, x, y, beta, feed_rate in records])


def _read_frame_id(reader: _Reader) -> str:
    return reader.string()


def _read_frame_id_and_names(reader: _Reader) -> tuple[str, tuple[str, ...]]:
    return reader.string(), reader.strings()


def _read_frame_id_and_string(reader: _Reader) -> tuple[str, str]:
    return reader.string(), reader.string()


_JOINT_STATE_STRINGS: _StringFieldsMemo[tuple[str, tuple[str, ...]]] = _StringFieldsMemo()
_JOINT_TRAJECTORY_STRINGS: _StringFieldsMemo[tuple[str, tuple[str, ...]]] = _StringFieldsMemo()
_CONTROLLER_STATE_STRINGS: _StringFieldsMemo[tuple[str, tuple[str, ...]]] = _StringFieldsMemo()
_SINGULARITY_MARGINS_STRINGS: _StringFieldsMemo[tuple[str, str]] = _StringFieldsMemo()
_POSE_STAMPED_FRAME: _StringFieldsMemo[str] = _StringFieldsMemo()
_TOOL_SETPOINT_FRAME: _StringFieldsMemo[str] = _StringFieldsMemo()
_TOOL_TRAJECTORY_FRAME: _StringFieldsMemo[str] = _StringFieldsMemo()

_DECODING_ERRORS = (CdrError, struct.error, UnicodeDecodeError)


def _decoding_error(type_name: str, error: Exception) -> CdrError:
    return CdrError(f"not a valid CDR {type_name}: {error}")


def decode_joint_state(data: Buffer) -> JointStateData:
    """A sensor_msgs/JointState from its CDR bytes (either byte order; trailing bytes ignored)."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id, names = reader.memoized(_JOINT_STATE_STRINGS, _read_frame_id_and_names)
        return JointStateData(stamp_ns, frame_id, names, reader.double_sequence(),
                              reader.double_sequence(), reader.double_sequence())
    except _DECODING_ERRORS as error:
        raise _decoding_error("sensor_msgs/JointState", error) from error


def decode_joint_trajectory(data: Buffer) -> JointTrajectoryData:
    """A trajectory_msgs/JointTrajectory (any number of points) from its CDR bytes:
    (stamp_ns, frame_id, joint_names, points), each point
    (positions, velocities, accelerations, effort, time_from_start_ns)."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id, joint_names = reader.memoized(_JOINT_TRAJECTORY_STRINGS, _read_frame_id_and_names)
        return JointTrajectoryData(stamp_ns, frame_id, joint_names, reader.joint_trajectory_points())
    except _DECODING_ERRORS as error:
        raise _decoding_error("trajectory_msgs/JointTrajectory", error) from error


def decode_pose_stamped(data: Buffer) -> PoseStampedData:
    """A geometry_msgs/PoseStamped from its CDR bytes."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id = reader.memoized(_POSE_STAMPED_FRAME, _read_frame_id)
        px, py, pz, qx, qy, qz, qw = reader.doubles(7)
        return PoseStampedData(stamp_ns, frame_id, (px, py, pz), (qx, qy, qz, qw))
    except _DECODING_ERRORS as error:
        raise _decoding_error("geometry_msgs/PoseStamped", error) from error


def decode_tool_setpoint(data: Buffer) -> ToolSetpointData:
    """A pkm_interfaces/ToolSetpoint from its CDR bytes."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id = reader.memoized(_TOOL_SETPOINT_FRAME, _read_frame_id)
        x, y, beta, feed_rate = reader.doubles(4)
        return ToolSetpointData(stamp_ns, frame_id, x, y, beta, feed_rate)
    except _DECODING_ERRORS as error:
        raise _decoding_error("pkm_interfaces/ToolSetpoint", error) from error


def decode_tool_trajectory(data: Buffer) -> ToolTrajectoryData:
    """A pkm_interfaces/ToolTrajectory from its CDR bytes (the waypoints unpacked in bulk)."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id = reader.memoized(_TOOL_TRAJECTORY_FRAME, _read_frame_id)
        return ToolTrajectoryData(stamp_ns, frame_id, reader.tool_waypoints())
    except _DECODING_ERRORS as error:
        raise _decoding_error("pkm_interfaces/ToolTrajectory", error) from error


WaypointRecord = tuple[int, int, float, float, float, float]
"""One ToolWaypoint as a ToolTrajectoryView reads it: (time_from_start sec, nanosec, x m, y m,
beta rad, feed_rate m/s)."""


class ToolTrajectoryView:
    """A pkm_interfaces/ToolTrajectory whose waypoints are unpacked on demand, a slice at a time.

    `open_tool_trajectory` reads the header and the waypoint count and checks that all the
    waypoints fit in the bytes (so `records` never fails); `records(start, stop)` then unpacks
    only waypoints [start, stop). Why: decoding 100 000 waypoints at once takes 0.2-0.5 s here,
    which a control period cannot spend; the controller's intake reads a bounded slice per
    period. The view keeps a reference to the message's bytes until it is dropped."""

    __slots__ = ("_base", "_data", "_head", "_record", "count", "frame_id", "stamp_ns")

    def __init__(self, reader: _Reader, stamp_ns: int, frame_id: str, count: int) -> None:
        self.stamp_ns = stamp_ns
        self.frame_id = frame_id
        self.count = count
        self._data = reader._data
        # Leading records whose layout depends on their offset (at most one: the padding before
        # the first float64), then one regular layout for all the others.
        self._head: list[WaypointRecord] = []
        record = reader._unpack.waypoint(0)
        while len(self._head) < count:
            position = reader.position
            offset = position - _HEADER_SIZE
            record = reader._unpack.waypoint(offset)
            if (offset + record.size) % 8 == offset % 8:
                break
            if position + record.size > reader._end:
                raise reader._truncated("a ToolWaypoint", record.size, position)
            self._head.append(record.unpack_from(self._data, position))
            reader.position = position + record.size
        self._record = record
        self._base = reader.position
        left = count - len(self._head)
        if self._base + record.size * left > reader._end:
            raise reader._truncated(f"{left} ToolWaypoints", record.size * left, self._base)

    def __len__(self) -> int:
        return self.count

    def records(self, start: int, stop: int) -> list[WaypointRecord]:
        """Waypoints [start, stop) (clamped to [0, count]) as WaypointRecord tuples."""
        start, stop = max(0, start), min(self.count, stop)
        if start >= stop:
            return []
        head = len(self._head)
        out = self._head[start:min(stop, head)]
        first, last = max(start, head) - head, stop - head
        if last > first:
            size = self._record.size
            view = memoryview(self._data)[self._base + first * size:self._base + last * size]
            out.extend(self._record.iter_unpack(view))
        return out


def open_tool_trajectory(data: Buffer) -> ToolTrajectoryView:
    """A pkm_interfaces/ToolTrajectory's header and waypoint count, its waypoints left packed
    (see ToolTrajectoryView); raises CdrError on bytes that cannot hold them."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id = reader.memoized(_TOOL_TRAJECTORY_FRAME, _read_frame_id)
        count = reader.uint32()
        reader._check_count(count, _MIN_WAYPOINT_SIZE, "ToolWaypoints")
        return ToolTrajectoryView(reader, stamp_ns, frame_id, count)
    except _DECODING_ERRORS as error:
        raise _decoding_error("pkm_interfaces/ToolTrajectory", error) from error


def decode_controller_state(data: Buffer) -> ControllerStateData:
    """A pkm_interfaces/ControllerState from its CDR bytes."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id, joint_names = reader.memoized(_CONTROLLER_STATE_STRINGS, _read_frame_id_and_names)
        reference_positions = reader.double_sequence()
        reference_velocities = reader.double_sequence()
        feedback_positions = reader.double_sequence()
        error_positions = reader.double_sequence()
        tools = reader.doubles(12)
        mode, status = reader.uint8_pair()
        refused_index = reader.int32()
        reason = reader.string()
        last_command_stamp_ns = reader.time_ns()
        arrived = reader.boolean()
        return ControllerStateData(
            stamp_ns, frame_id, joint_names, reference_positions, reference_velocities,
            feedback_positions, error_positions, (tools[0], tools[1], tools[2]),
            (tools[3], tools[4], tools[5]), (tools[6], tools[7], tools[8]),
            (tools[9], tools[10], tools[11]), mode, status, reason, last_command_stamp_ns, arrived,
            refused_index)
    except _DECODING_ERRORS as error:
        raise _decoding_error("pkm_interfaces/ControllerState", error) from error


def decode_singularity_margins(data: Buffer) -> SingularityMarginsData:
    """A pkm_interfaces/SingularityMargins from its CDR bytes."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id, source = reader.memoized(_SINGULARITY_MARGINS_STRINGS, _read_frame_id_and_string)
        x, y, beta, lambda_1, lambda_2, det_a, serial_1, serial_2, m_a, m_b, margin = reader.doubles(11)
        binding = reader.string()
        (lambda_min, lambda_max, leg3_min, decelerate_threshold, halt_threshold, leaving_multiplier,
         velocity_scale) = reader.doubles(7)
        status = reader.int8()
        reason = reader.string()
        return SingularityMarginsData(
            stamp_ns, frame_id, source, x, y, beta, lambda_1, lambda_2, det_a, serial_1, serial_2,
            m_a, m_b, margin, binding, lambda_min, lambda_max, leg3_min, decelerate_threshold,
            halt_threshold, leaving_multiplier, velocity_scale, status, reason)
    except _DECODING_ERRORS as error:
        raise _decoding_error("pkm_interfaces/SingularityMargins", error) from error


def decode_plant_state(data: Buffer) -> PlantStateData:
    """A pkm_interfaces/PlantState from its CDR bytes."""
    try:
        reader = _Reader(data)
        stamp_ns = reader.time_ns()
        frame_id = reader.string()
        state, fault_code = reader.uint8_pair()
        reason = reader.string()
        faulted_axes = reader.strings()
        controller = reader.string()
        foreign_publishers = reader.strings()
        refused = reader.uint32()
        (command_age,) = reader.doubles(1)
        return PlantStateData(stamp_ns, frame_id, state, fault_code, reason, faulted_axes, controller,
                              foreign_publishers, refused, command_age)
    except _DECODING_ERRORS as error:
        raise _decoding_error("pkm_interfaces/PlantState", error) from error
