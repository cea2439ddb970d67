"""pkm_controller.cdr against rclpy's own serialisation (rmw_fastrtps, Fast CDR), without a ROS graph.

For every message type, hypothesis builds rclpy messages with random contents (empty and short
strings that move the alignment, unicode, empty sequences, NaN, infinities, -0.0, the smallest
and largest stamps) and checks that

- the encoders' bytes are those of `serialize_message` byte for byte over the whole message,
  except the padding bytes, which rclpy leaves uninitialised (they are zero here). rclpy's
  buffer can also be a few bytes longer than the message (Fast DDS sizes it with an estimate
  that pads every float64 sequence, even an empty one); those trailing bytes are not part of it;
- `deserialize_message` reads the encoders' bytes back as the same message;
- the decoders read `serialize_message`'s bytes (uninitialised padding and trailing bytes
  included) and the same message in big-endian CDR as the message's fields, bit for bit (NaN
  equals NaN, -0.0 differs from 0.0);
- every truncation of a message, garbled counts and strings, unsupported encapsulations and
  random corruption raise CdrError and nothing else.

Which bytes are padding comes from `reference_cdr`, a small CDR writer written independently of
the module: it walks any message by rclpy's own field reflection. Its output is itself checked
against rclpy (little-endian by serialize_message, big-endian by deserialize_message).
No nodes are started.
"""

from __future__ import annotations

import array
import contextlib
import dataclasses
import random
import struct
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pkm_interfaces.msg import (
    ControllerState,
    PlantState,
    SingularityMargins,
    ToolSetpoint,
    ToolTrajectory,
    ToolWaypoint,
)
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pkm_controller import cdr

NS = 1_000_000_000
MIN_STAMP_NS = -(2**31) * NS  # builtin_interfaces/Time: int32 sec, uint32 nanosec < 10**9 here
MAX_STAMP_NS = (2**31 - 1) * NS + NS - 1

SETTINGS = settings(max_examples=120, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

# Text as ROS strings carry it: any unicode but NUL (a C string ends there) and lone surrogates
# (not UTF-8). Up to 9 characters, so every length mod 4 and 8 occurs, ASCII or not.
TEXT = st.text(st.characters(exclude_characters="\x00", exclude_categories=("Cs",)), max_size=9)
LONG_TEXT = st.text(st.characters(exclude_characters="\x00", exclude_categories=("Cs",)), max_size=40)
NAMES = st.lists(TEXT, max_size=4)
FLOAT = st.floats()  # NaN, +-inf, -0.0 and subnormals included
FLOATS = st.lists(FLOAT, max_size=5)
STAMP = st.one_of(st.sampled_from([0, 1, NS - 1, NS, -1, MIN_STAMP_NS, MAX_STAMP_NS]),
                  st.integers(MIN_STAMP_NS, MAX_STAMP_NS))
DURATION = STAMP
UINT8 = st.integers(0, 255)
INT8 = st.integers(-128, 127)


# --- an independent reference writer --------------------------------------------------------

_PRIMITIVE_CODES = {
    "boolean": "?", "octet": "B", "char": "B", "uint8": "B", "int8": "b", "int16": "h",
    "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q", "float": "f",
    "double": "d",
}


class ReferenceWriter:
    """Plain CDR of any rclpy message, walked by its field reflection; records padding indices."""

    def __init__(self, byte_order: str) -> None:
        self.byte_order = byte_order
        self.data = bytearray(b"\x00\x01\x00\x00" if byte_order == "<" else b"\x00\x00\x00\x00")
        self.padding: set[int] = set()

    def align(self, alignment: int) -> None:
        while (len(self.data) - 4) % alignment:  # counted from the end of the 4-byte header
            self.padding.add(len(self.data))
            self.data.append(0)

    def primitive(self, code: str, value: Any) -> None:
        self.align(struct.calcsize(code))
        self.data += struct.pack(self.byte_order + code, value)

    def string(self, text: str) -> None:
        encoded = text.encode("utf-8") + b"\x00"
        self.primitive("I", len(encoded))
        self.data += encoded

    def value(self, type_name: str, value: Any) -> None:
        if type_name.startswith("sequence<"):
            element_type = type_name[len("sequence<"):-1].split(",")[0]
            self.primitive("I", len(value))
            for element in value:
                self.value(element_type, element)
        elif type_name.endswith("]"):
            element_type, _, length = type_name[:-1].rpartition("[")
            assert len(value) == int(length)
            for element in value:
                self.value(element_type, element)
        elif type_name.startswith("string"):
            self.string(value)
        elif type_name in _PRIMITIVE_CODES:
            self.primitive(_PRIMITIVE_CODES[type_name], value)
        else:
            self.message(value)

    def message(self, msg: Any) -> None:
        for field_name, type_name in msg.get_fields_and_field_types().items():
            self.value(type_name, getattr(msg, field_name))


def reference_cdr(msg: Any, byte_order: str = "<") -> tuple[bytes, frozenset[int]]:
    """(CDR bytes of msg with zero padding, indices of the padding bytes)."""
    writer = ReferenceWriter(byte_order)
    writer.message(msg)
    return bytes(writer.data), frozenset(writer.padding)


# --- checks ---------------------------------------------------------------------------------

def assert_encodes_like_rclpy(encoded: bytes, msg: Any) -> None:
    reference, padding = reference_cdr(msg)
    assert encoded == reference
    serialized = serialize_message(msg)
    assert len(serialized) >= len(encoded)
    rclpy_bytes = bytearray(serialized[:len(encoded)])
    for index in padding:
        rclpy_bytes[index] = 0  # uninitialised in rclpy's buffer
    assert bytes(rclpy_bytes) == encoded
    assert reference_cdr(deserialize_message(encoded, type(msg)))[0] == reference


def canonical(value: Any) -> Any:
    """A comparable form: floats as their IEEE bytes (NaN equals NaN, -0.0 is not 0.0), bools
    kept apart from ints, dataclasses by type and fields, any sequence as a tuple."""
    if isinstance(value, bool | np.bool_):
        return ("bool", bool(value))
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__name__,
                tuple(canonical(getattr(value, field.name)) for field in dataclasses.fields(value)))
    if isinstance(value, tuple | list | array.array | np.ndarray):
        return tuple(canonical(element) for element in value)
    return value


def assert_decodes(decode: Callable[[bytes], Any], msg: Any, expected: Any) -> None:
    want = canonical(expected)
    assert canonical(decode(serialize_message(msg))) == want
    little_endian, _ = reference_cdr(msg, "<")
    assert canonical(decode(memoryview(little_endian))) == want
    assert canonical(decode(bytearray(little_endian))) == want
    big_endian, _ = reference_cdr(msg, ">")
    # The reference big-endian bytes are what rclpy reads as the message...
    assert reference_cdr(deserialize_message(big_endian, type(msg)))[0] == little_endian
    # ... and what the decoder reads as the same fields.
    assert canonical(decode(big_endian)) == want
    for size in range(len(little_endian)):
        with pytest.raises(cdr.CdrError):
            decode(little_endian[:size])


def time_msg(stamp_ns: int) -> Time:
    sec, nanosec = divmod(stamp_ns, NS)
    return Time(sec=sec, nanosec=nanosec)


def duration_msg(duration_ns: int) -> Duration:
    sec, nanosec = divmod(duration_ns, NS)
    return Duration(sec=sec, nanosec=nanosec)


def header(stamp_ns: int, frame_id: str) -> Header:
    return Header(stamp=time_msg(stamp_ns), frame_id=frame_id)


# --- sensor_msgs/JointState -----------------------------------------------------------------

@SETTINGS
@given(stamp_ns=STAMP, frame_id=TEXT, names=NAMES, positions=FLOATS, velocities=FLOATS, efforts=FLOATS)
@example(stamp_ns=0, frame_id="", names=[], positions=[], velocities=[], efforts=[])
@example(stamp_ns=MAX_STAMP_NS, frame_id="pkm_base", names=["rho1", "rho2", "rho3"],
         positions=[0.1, float("nan"), -0.0], velocities=[float("inf"), -float("inf"), 1e-310],
         efforts=[])
def test_joint_state(stamp_ns: int, frame_id: str, names: list[str], positions: list[float],
                     velocities: list[float], efforts: list[float]) -> None:
    msg = JointState(header=header(stamp_ns, frame_id), name=names, position=positions,
                     velocity=velocities, effort=efforts)
    assert_encodes_like_rclpy(
        cdr.encode_joint_state(stamp_ns, frame_id, names, positions, velocities, efforts), msg)
    encoder = cdr.JointStateEncoder(frame_id, names)
    assert_encodes_like_rclpy(encoder.encode(stamp_ns, positions, velocities, efforts), msg)
    assert_encodes_like_rclpy(encoder.encode(stamp_ns, positions, velocities, efforts), msg)  # cached
    expected = cdr.JointStateData(stamp_ns, frame_id, tuple(names), tuple(positions), tuple(velocities),
                                  tuple(efforts))
    assert_decodes(cdr.decode_joint_state, msg, expected)


def test_joint_state_encoder_for_every_combination_of_lengths() -> None:
    # 5**3 = 125 layouts through one encoder: more than it caches, so its cache is emptied too.
    rng = random.Random(1)
    for frame_id in ("", "a", "abcde"):
        encoder = cdr.JointStateEncoder(frame_id, ["rho1", "rho2", "rho3"])
        for lengths in np.ndindex(5, 5, 5):
            values = [[rng.uniform(-1, 1) for _ in range(length)] for length in lengths]
            msg = JointState(header=header(123_456_789_012, frame_id), name=encoder.names,
                             position=values[0], velocity=values[1], effort=values[2])
            assert_encodes_like_rclpy(encoder.encode(123_456_789_012, *values), msg)


# --- trajectory_msgs/JointTrajectory --------------------------------------------------------

@SETTINGS
@given(stamp_ns=STAMP, frame_id=TEXT, joint_names=NAMES, positions=FLOATS, velocities=FLOATS,
       time_from_start_ns=DURATION)
@example(stamp_ns=0, frame_id="", joint_names=[], positions=[], velocities=[], time_from_start_ns=0)
def test_joint_trajectory_of_one_point(stamp_ns: int, frame_id: str, joint_names: list[str],
                                       positions: list[float], velocities: list[float],
                                       time_from_start_ns: int) -> None:
    point = JointTrajectoryPoint(positions=positions, velocities=velocities,
                                 time_from_start=duration_msg(time_from_start_ns))
    msg = JointTrajectory(header=header(stamp_ns, frame_id), joint_names=joint_names, points=[point])
    assert_encodes_like_rclpy(cdr.encode_joint_trajectory(stamp_ns, frame_id, joint_names, positions,
                                                          velocities, time_from_start_ns), msg)
    encoder = cdr.JointTrajectoryEncoder(frame_id, joint_names)
    assert_encodes_like_rclpy(encoder.encode(stamp_ns, positions, velocities, time_from_start_ns), msg)
    expected = cdr.JointTrajectoryData(stamp_ns, frame_id, tuple(joint_names), (
        cdr.JointTrajectoryPointData(tuple(positions), tuple(velocities), (), (), time_from_start_ns),))
    assert_decodes(cdr.decode_joint_trajectory, msg, expected)


@SETTINGS
@given(stamp_ns=STAMP, frame_id=TEXT, joint_names=NAMES,
       points=st.lists(st.tuples(FLOATS, FLOATS, FLOATS, FLOATS, DURATION), max_size=4))
def test_joint_trajectory_decodes_any_number_of_points(
        stamp_ns: int, frame_id: str, joint_names: list[str],
        points: list[tuple[list[float], list[float], list[float], list[float], int]]) -> None:
    msg = JointTrajectory(header=header(stamp_ns, frame_id), joint_names=joint_names, points=[
        JointTrajectoryPoint(positions=p, velocities=v, accelerations=a, effort=e,
                             time_from_start=duration_msg(t)) for p, v, a, e, t in points])
    expected = (stamp_ns, frame_id, tuple(joint_names),
                tuple((tuple(p), tuple(v), tuple(a), tuple(e), t) for p, v, a, e, t in points))
    assert_decodes(cdr.decode_joint_trajectory, msg, expected)
    decoded_stamp_ns, decoded_frame_id, decoded_names, decoded_points = cdr.decode_joint_trajectory(
        serialize_message(msg))  # a plain 4-tuple too
    assert (decoded_stamp_ns, decoded_frame_id, decoded_names) == (stamp_ns, frame_id, tuple(joint_names))
    assert len(decoded_points) == len(points)


# --- geometry_msgs/PoseStamped --------------------------------------------------------------

@SETTINGS
@given(stamp_ns=STAMP, frame_id=TEXT, position=st.tuples(FLOAT, FLOAT, FLOAT),
       orientation=st.tuples(FLOAT, FLOAT, FLOAT, FLOAT))
@example(stamp_ns=MIN_STAMP_NS, frame_id="pkm_base", position=(0.1, -0.2, 0.0),
         orientation=(0.0, 0.0, 0.0, 1.0))
def test_pose_stamped(stamp_ns: int, frame_id: str, position: tuple[float, float, float],
                      orientation: tuple[float, float, float, float]) -> None:
    msg = PoseStamped(header=header(stamp_ns, frame_id))
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = position
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = orientation
    assert_encodes_like_rclpy(cdr.encode_pose_stamped(stamp_ns, frame_id, position, orientation), msg)
    assert_encodes_like_rclpy(cdr.PoseStampedEncoder(frame_id).encode(stamp_ns, position, orientation),
                              msg)
    assert_decodes(cdr.decode_pose_stamped, msg,
                   cdr.PoseStampedData(stamp_ns, frame_id, position, orientation))


# --- pkm_interfaces/ToolSetpoint, ToolTrajectory --------------------------------------------

@SETTINGS
@given(stamp_ns=STAMP, frame_id=TEXT, x=FLOAT, y=FLOAT, beta=FLOAT, feed_rate=FLOAT)
@example(stamp_ns=1, frame_id="pkm_base", x=0.05, y=-0.02, beta=-0.7, feed_rate=0.0)
def test_tool_setpoint(stamp_ns: int, frame_id: str, x: float, y: float, beta: float,
                       feed_rate: float) -> None:
    msg = ToolSetpoint(header=header(stamp_ns, frame_id), x=x, y=y, beta=beta, feed_rate=feed_rate)
    assert_encodes_like_rclpy(cdr.encode_tool_setpoint(stamp_ns, frame_id, x, y, beta, feed_rate), msg)
    assert_encodes_like_rclpy(cdr.ToolSetpointEncoder(frame_id).encode(stamp_ns, x, y, beta, feed_rate),
                              msg)
    assert_decodes(cdr.decode_tool_setpoint, msg,
                   cdr.ToolSetpointData(stamp_ns, frame_id, x, y, beta, feed_rate))


def tool_trajectory_msg(stamp_ns: int, frame_id: str,
                        points: Sequence[tuple[int, float, float, float, float]]) -> ToolTrajectory:
    return ToolTrajectory(header=header(stamp_ns, frame_id), points=[
        ToolWaypoint(time_from_start=duration_msg(t), x=x, y=y, beta=beta, feed_rate=feed)
        for t, x, y, beta, feed in points])


def tool_trajectory_data(stamp_ns: int, frame_id: str,
                         points: Sequence[tuple[int, float, float, float, float]]) -> cdr.ToolTrajectoryData:
    return cdr.ToolTrajectoryData(stamp_ns, frame_id, tuple(cdr.ToolWaypointData(*p) for p in points))


@SETTINGS
@given(stamp_ns=STAMP, frame_id=TEXT,
       points=st.lists(st.tuples(DURATION, FLOAT, FLOAT, FLOAT, FLOAT), max_size=5))
@example(stamp_ns=0, frame_id="", points=[])
def test_tool_trajectory(stamp_ns: int, frame_id: str,
                         points: list[tuple[int, float, float, float, float]]) -> None:
    msg = tool_trajectory_msg(stamp_ns, frame_id, points)
    assert_encodes_like_rclpy(cdr.encode_tool_trajectory(stamp_ns, frame_id, points), msg)
    assert_decodes(cdr.decode_tool_trajectory, msg, tool_trajectory_data(stamp_ns, frame_id, points))


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg"])
def test_tool_trajectory_of_many_waypoints(frame_id: str) -> None:
    # frame_ids of 0-3 characters put the first waypoint at a payload offset of 4 mod 8 (4 bytes
    # of padding before its float64, none in the others), 4-7 characters at 0 mod 8 (none at all).
    rng = random.Random(len(frame_id))
    points = [(rng.randrange(0, 100 * NS), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1),
               rng.uniform(-1.5, 1.5), rng.uniform(0.0, 0.2)) for _ in range(300)]
    msg = tool_trajectory_msg(17 * NS + 3, frame_id, points)
    encoded = cdr.encode_tool_trajectory(17 * NS + 3, frame_id, points)
    assert_encodes_like_rclpy(encoded, msg)
    assert cdr.decode_tool_trajectory(serialize_message(msg)) == tool_trajectory_data(
        17 * NS + 3, frame_id, points)
    big_endian, _ = reference_cdr(msg, ">")
    assert cdr.decode_tool_trajectory(big_endian) == tool_trajectory_data(17 * NS + 3, frame_id, points)
    with pytest.raises(cdr.CdrError, match="truncated"):
        cdr.decode_tool_trajectory(encoded[:-1])
    # The view reads the same waypoints a slice at a time, from either byte order.
    for data in (encoded, big_endian):
        view = cdr.open_tool_trajectory(data)
        assert (view.stamp_ns, view.frame_id, len(view)) == (17 * NS + 3, frame_id, 300)
        records = [record for start in range(0, 300, 7) for record in view.records(start, start + 7)]
        assert [(sec * NS + nanosec, x, y, beta, feed)
                for sec, nanosec, x, y, beta, feed in records] == points
        assert view.records(299, 400) == records[299:] and view.records(5, 5) == []
    with pytest.raises(cdr.CdrError, match="truncated"):
        cdr.open_tool_trajectory(encoded[:-1])  # checked at opening: no slice can fail later


@pytest.mark.parametrize("frame_id", ["pkm_base", "base"])
def test_tool_trajectory_of_100000_waypoints_round_trips(frame_id: str) -> None:
    rng = random.Random(7)
    points = [(i * 1_000_000, rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-1.5, 1.5),
               0.05) for i in range(100_000)]
    decoded = cdr.decode_tool_trajectory(cdr.encode_tool_trajectory(5, frame_id, points))
    assert (decoded.stamp_ns, decoded.frame_id) == (5, frame_id)
    assert [(p.time_from_start_ns, p.x, p.y, p.beta, p.feed_rate) for p in decoded.points] == points


# --- pkm_interfaces/ControllerState ---------------------------------------------------------

CONTROLLER_STATE_FIELDS = st.fixed_dictionaries({
    "stamp_ns": STAMP, "frame_id": TEXT, "joint_names": NAMES,
    "reference_positions": FLOATS, "reference_velocities": FLOATS,
    "feedback_positions": FLOATS, "error_positions": FLOATS,
    "reference_tool": st.tuples(FLOAT, FLOAT, FLOAT), "feedback_tool": st.tuples(FLOAT, FLOAT, FLOAT),
    "error_tool": st.tuples(FLOAT, FLOAT, FLOAT), "goal_tool": st.tuples(FLOAT, FLOAT, FLOAT),
    "mode": UINT8, "status": UINT8, "reason": LONG_TEXT, "last_command_stamp_ns": STAMP,
    "arrived": st.booleans(), "refused_index": st.integers(-2**31, 2**31 - 1),
})


def controller_state_msg(fields: dict[str, Any]) -> ControllerState:
    values = {name: value for name, value in fields.items()
              if name not in ("stamp_ns", "frame_id", "last_command_stamp_ns")}
    return ControllerState(header=header(fields["stamp_ns"], fields["frame_id"]),
                           last_command_stamp=time_msg(fields["last_command_stamp_ns"]), **values)


def controller_state_data(fields: dict[str, Any]) -> cdr.ControllerStateData:
    return cdr.ControllerStateData(**{
        name: tuple(value) if isinstance(value, list) else value for name, value in fields.items()})


@SETTINGS
@given(fields=CONTROLLER_STATE_FIELDS)
@example(fields={
    "stamp_ns": MAX_STAMP_NS, "frame_id": "pkm_base", "joint_names": ["rho1", "rho2", "rho3"],
    "reference_positions": [0.1, 0.2, 0.3], "reference_velocities": [0.0, -0.0, 1e-300],
    "feedback_positions": [float("nan")] * 3, "error_positions": [],
    "reference_tool": (0.0, 0.0, -1.2), "feedback_tool": (float("inf"), 0.0, 0.0),
    "error_tool": (0.0, 0.0, 0.0), "goal_tool": (0.01, 0.02, -0.3), "mode": 5, "status": 10,
    "reason": "déjà vu: β ∉ [−π, π] ⚠", "last_command_stamp_ns": 0, "arrived": True,
    "refused_index": -1})
def test_controller_state(fields: dict[str, Any]) -> None:
    msg = controller_state_msg(fields)
    assert_encodes_like_rclpy(cdr.encode_controller_state(**fields), msg)
    encoder = cdr.ControllerStateEncoder(fields["frame_id"], fields["joint_names"])
    per_call = {name: value for name, value in fields.items()
                if name not in ("stamp_ns", "frame_id", "joint_names")}
    assert_encodes_like_rclpy(encoder.encode(fields["stamp_ns"], **per_call), msg)
    assert_decodes(cdr.decode_controller_state, msg, controller_state_data(fields))


def test_controller_state_encoder_with_many_reasons() -> None:
    # A reason of every length 0-79 (more layouts than the encoder caches) with the stamp after
    # it, and other reasons of the same encoded lengths (the layouts are cached by length).
    reasons = [(n, "r" * n) for n in range(80)] + [(n, "é" + "r" * (n - 2)) for n in range(2, 9)]
    for joint_names in ([], ["rho1"], ["rho1", "rho2", "rho3"]):
        encoder = cdr.ControllerStateEncoder("pkm_base", joint_names)
        for length, reason in reasons:
            fields: dict[str, Any] = {
                "stamp_ns": 10 * NS + length, "frame_id": "pkm_base", "joint_names": joint_names,
                "reference_positions": [0.1] * len(joint_names), "reference_velocities": [0.2] * (length % 4),
                "feedback_positions": [], "error_positions": [0.3] * (length % 3),
                "reference_tool": (1.0, 2.0, 3.0), "feedback_tool": (4.0, 5.0, 6.0),
                "error_tool": (7.0, 8.0, 9.0), "goal_tool": (10.0, 11.0, 12.0), "mode": length % 6,
                "status": length % 11, "reason": reason, "last_command_stamp_ns": length * NS + 1,
                "arrived": length % 2 == 0, "refused_index": length - 40}
            per_call = {name: value for name, value in fields.items()
                        if name not in ("stamp_ns", "frame_id", "joint_names")}
            assert_encodes_like_rclpy(encoder.encode(fields["stamp_ns"], **per_call),
                                      controller_state_msg(fields))


# --- pkm_interfaces/SingularityMargins ------------------------------------------------------

MARGIN_FLOAT_FIELDS = ("x", "y", "beta", "lambda_1", "lambda_2", "det_a", "serial_1", "serial_2", "m_a",
                       "m_b", "margin", "lambda_min", "lambda_max", "leg3_min", "decelerate_threshold",
                       "halt_threshold", "leaving_multiplier", "velocity_scale")
SINGULARITY_MARGINS_FIELDS = st.fixed_dictionaries({
    "stamp_ns": STAMP, "frame_id": TEXT, "source": TEXT, "binding": TEXT, "status": INT8,
    "reason": LONG_TEXT, **{name: FLOAT for name in MARGIN_FLOAT_FIELDS}})


@SETTINGS
@given(fields=SINGULARITY_MARGINS_FIELDS)
@example(fields={
    "stamp_ns": 0, "frame_id": "pkm_base", "source": "commanded", "binding": "lambda_1",
    "status": -1, "reason": "", **{name: float(i) - 3.5 for i, name in enumerate(MARGIN_FLOAT_FIELDS)}})
def test_singularity_margins(fields: dict[str, Any]) -> None:
    values = {name: value for name, value in fields.items() if name not in ("stamp_ns", "frame_id")}
    msg = SingularityMargins(header=header(fields["stamp_ns"], fields["frame_id"]), **values)
    assert_encodes_like_rclpy(cdr.encode_singularity_margins(**fields), msg)
    encoder = cdr.SingularityMarginsEncoder(fields["frame_id"], fields["source"])
    per_call = {name: value for name, value in values.items() if name != "source"}
    assert_encodes_like_rclpy(encoder.encode(fields["stamp_ns"], **per_call), msg)
    assert_decodes(cdr.decode_singularity_margins, msg, cdr.SingularityMarginsData(**fields))


def test_singularity_margins_encoder_with_many_bindings_and_reasons() -> None:
    encoder = cdr.SingularityMarginsEncoder("pkm_base", "measured")
    for binding in ("", "m_a", "lambda_1", "serial_2", "leg3 ✓"):
        for reason in ("", "ok", "halt: m_a below 0.05", "décélère", "x" * 13):
            fields: dict[str, Any] = {"binding": binding, "reason": reason, "status": -1,
                                      **{name: i * 0.25 for i, name in enumerate(MARGIN_FLOAT_FIELDS)}}
            msg = SingularityMargins(header=header(42, "pkm_base"), source="measured", **fields)
            assert_encodes_like_rclpy(encoder.encode(42, **fields), msg)


# --- pkm_interfaces/PlantState --------------------------------------------------------------

PLANT_STATE_FIELDS = st.fixed_dictionaries({
    "stamp_ns": STAMP, "frame_id": TEXT, "state": UINT8, "fault_code": UINT8, "reason": LONG_TEXT,
    "faulted_axes": NAMES, "controller": TEXT, "foreign_publishers": NAMES,
    "foreign_commands_refused": st.integers(0, 2**32 - 1), "command_age": FLOAT,
})


@SETTINGS
@given(fields=PLANT_STATE_FIELDS)
@example(fields={
    "stamp_ns": MAX_STAMP_NS, "frame_id": "", "state": 2, "fault_code": 1,
    "reason": "axis rho1: following error 31.2 mm beyond its bound 30 mm", "faulted_axes": ["rho1"],
    "controller": "/pkm_controller", "foreign_publishers": ["/intruder", "/é"],
    "foreign_commands_refused": 2**32 - 1, "command_age": float("inf")})
def test_plant_state(fields: dict[str, Any]) -> None:
    values = {name: value for name, value in fields.items() if name not in ("stamp_ns", "frame_id")}
    msg = PlantState(header=header(fields["stamp_ns"], fields["frame_id"]), **values)
    assert_encodes_like_rclpy(cdr.encode_plant_state(**fields), msg)
    expected = cdr.PlantStateData(**{name: tuple(value) if isinstance(value, list) else value
                                     for name, value in fields.items()})
    assert_decodes(cdr.decode_plant_state, msg, expected)


# --- visualization_msgs/MarkerArray (the scene) ------------------------------------------------

FLOAT32 = st.floats(width=32)
POINT3 = st.tuples(FLOAT, FLOAT, FLOAT)
RGBA = st.tuples(FLOAT32, FLOAT32, FLOAT32, FLOAT32)
MARKER = st.builds(
    cdr.MarkerData, ns=TEXT, marker_id=st.integers(-(2**31), 2**31 - 1), marker_type=st.integers(0, 12),
    action=st.sampled_from([0, 2, 3]), position=POINT3, orientation=st.tuples(FLOAT, FLOAT, FLOAT, FLOAT),
    scale=POINT3, color=RGBA, points=st.lists(POINT3, max_size=3), colors=st.lists(RGBA, max_size=3),
    text=TEXT, lifetime_ns=DURATION, frame_locked=st.booleans())


def marker_array_msg(stamp_ns: int, frame_id: str, markers: Sequence[cdr.MarkerData]) -> Any:
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    def color(rgba: tuple[float, float, float, float]) -> ColorRGBA:
        return ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])

    array = MarkerArray()
    for data in markers:
        msg = Marker(header=header(stamp_ns, frame_id), ns=data.ns, id=data.marker_id, type=data.marker_type,
                     action=data.action, lifetime=duration_msg(data.lifetime_ns),
                     frame_locked=data.frame_locked, text=data.text)
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = data.position
        q.x, q.y, q.z, q.w = data.orientation
        msg.scale.x, msg.scale.y, msg.scale.z = data.scale
        msg.color = color(data.color)
        msg.points = [Point(x=x, y=y, z=z) for x, y, z in data.points]
        msg.colors = [color(rgba) for rgba in data.colors]
        array.markers.append(msg)
    return array


@SETTINGS
@given(stamp_ns=STAMP, frame_id=TEXT, markers=st.lists(MARKER, max_size=4))
@example(stamp_ns=0, frame_id="", markers=[])
@example(stamp_ns=MAX_STAMP_NS, frame_id="pkm_base", markers=[
    cdr.MarkerData("legs", 3, 5, 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.012, 0.0, 0.0),
                   (0.2, 0.4, 0.9, 1.0), [(0.1, 0.2, 0.0), (0.3, -0.1, 0.5)], [], ""),
    cdr.MarkerData("label", 9, 9, 0, (0.1, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.05),
                   (1.0, 1.0, 1.0, 1.0), [], [], "margin 0.42")])
def test_marker_array(stamp_ns: int, frame_id: str, markers: list[cdr.MarkerData]) -> None:
    assert_encodes_like_rclpy(cdr.encode_marker_array(stamp_ns, frame_id, markers),
                              marker_array_msg(stamp_ns, frame_id, markers))


# --- errors ---------------------------------------------------------------------------------

def sample_messages() -> dict[Callable[[bytes], Any], bytes]:
    """One valid message of each type (non-empty strings and sequences), by its decoder."""
    return {
        cdr.decode_joint_state: cdr.encode_joint_state(5, "pkm_base", ["rho1", "rho2"], [1.0, 2.0],
                                                       [0.5], []),
        cdr.decode_joint_trajectory: cdr.encode_joint_trajectory(5, "pkm_base", ["rho1"], [1.0], [2.0], 7),
        cdr.decode_pose_stamped: cdr.encode_pose_stamped(5, "pkm_base", (1.0, 2.0, 3.0),
                                                         (0.0, 0.0, 0.0, 1.0)),
        cdr.decode_tool_setpoint: cdr.encode_tool_setpoint(5, "pkm_base", 0.1, 0.2, -0.3, 0.0),
        cdr.decode_tool_trajectory: cdr.encode_tool_trajectory(5, "pkm_base", [(1, 0.1, 0.2, 0.3, 0.4)] * 3),
        cdr.decode_controller_state: cdr.encode_controller_state(
            stamp_ns=5, frame_id="pkm_base", joint_names=["rho1", "rho2", "rho3"],
            reference_positions=[1.0, 2.0, 3.0], reference_velocities=[0.0] * 3,
            feedback_positions=[1.0] * 3, error_positions=[0.0] * 3, reference_tool=(0.0, 0.0, 0.0),
            feedback_tool=(0.0, 0.0, 0.0), error_tool=(0.0, 0.0, 0.0), goal_tool=(0.0, 0.0, 0.0),
            mode=2, status=0, reason="ok", last_command_stamp_ns=3, arrived=False, refused_index=7),
        cdr.decode_plant_state: cdr.encode_plant_state(
            stamp_ns=5, frame_id="", state=2, fault_code=1, reason="rho1", faulted_axes=["rho1"],
            controller="/pkm_controller", foreign_publishers=["/x"], foreign_commands_refused=3,
            command_age=0.25),
        cdr.decode_singularity_margins: cdr.encode_singularity_margins(
            stamp_ns=5, frame_id="pkm_base", source="measured", binding="leg3", status=0, reason="fine",
            **{name: 0.5 for name in MARGIN_FLOAT_FIELDS}),
    }


SAMPLES = sample_messages()


@pytest.mark.parametrize("decode", list(SAMPLES), ids=lambda decode: decode.__name__)
def test_unsupported_encapsulations_are_refused(decode: Callable[[bytes], Any]) -> None:
    payload = SAMPLES[decode][4:]
    for kind in (b"\x00\x02", b"\x00\x03", b"\x00\x07", b"\x00\x0b", b"\x01\x00"):  # PL_CDR, XCDR2, junk
        with pytest.raises(cdr.CdrError, match="unsupported encapsulation"):
            decode(kind + b"\x00\x00" + payload)
    for size in range(4):
        with pytest.raises(cdr.CdrError, match="encapsulation header"):
            decode(SAMPLES[decode][:size])
    decode(SAMPLES[decode][:2] + b"\x00\x03" + payload)  # option bytes are ignored
    decode(SAMPLES[decode] + b"\xff" * 9)  # trailing bytes too


@pytest.mark.parametrize("decode", list(SAMPLES), ids=lambda decode: decode.__name__)
def test_random_corruption_raises_only_cdr_error(decode: Callable[[bytes], Any]) -> None:
    rng = random.Random(decode.__name__)
    valid = SAMPLES[decode]
    for _ in range(2000):
        data = bytearray(valid)
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(4, len(data))] = rng.choice((0x00, 0x01, 0x7f, 0x80, 0xff, rng.randrange(256)))
        if rng.random() < 0.3:
            del data[rng.randrange(4, len(data)):]
        with contextlib.suppress(cdr.CdrError):
            decode(bytes(data))
    for _ in range(500):
        with contextlib.suppress(cdr.CdrError):
            decode(b"\x00\x01\x00\x00" + rng.randbytes(rng.randrange(0, 200)))


def test_garbled_fields_raise_cdr_error() -> None:
    joint_state = bytearray(SAMPLES[cdr.decode_joint_state])
    # Payload offset 8: the frame_id's length, then "pkm_base\0" from offset 12.
    garbled = bytearray(joint_state)
    garbled[4 + 12] = 0xFF  # not UTF-8
    with pytest.raises(cdr.CdrError, match="utf-8"):
        cdr.decode_joint_state(bytes(garbled))
    garbled = bytearray(joint_state)
    garbled[4 + 8:4 + 12] = struct.pack("<I", 1000)  # a string longer than the message
    with pytest.raises(cdr.CdrError, match="truncated"):
        cdr.decode_joint_state(bytes(garbled))
    garbled = bytearray(joint_state)
    garbled[4 + 24:4 + 28] = b"\xff\xff\xff\xff"  # names count: 4 billion strings
    with pytest.raises(cdr.CdrError, match="cannot fit"):
        cdr.decode_joint_state(bytes(garbled))
    controller_state = bytearray(SAMPLES[cdr.decode_controller_state])
    controller_state[-1] = 2  # arrived: a bool is 0 or 1
    with pytest.raises(cdr.CdrError, match="bool"):
        cdr.decode_controller_state(bytes(controller_state))


def test_decoders_remember_strings_only_for_identical_bytes() -> None:
    # The decoders skip decoding frame_id and names when their bytes repeat those of the last
    # message: a message whose strings differ, or the same bytes in the other byte order (where
    # they mean other lengths), must still be decoded from its own bytes.
    first = cdr.encode_joint_state(1, "", ["rho1", "rho2"], [1.0, 2.0], [], [])
    assert cdr.decode_joint_state(first).names == ("rho1", "rho2")
    second = cdr.encode_joint_state(2, "", ["rho1", "rho3"], [1.0, 2.0], [], [])
    assert cdr.decode_joint_state(second).names == ("rho1", "rho3")
    assert cdr.decode_joint_state(second).names == ("rho1", "rho3")
    assert cdr.decode_joint_state(first).names == ("rho1", "rho2")
    # The bytes after the stamp of a little-endian JointState with frame_id "" and no names
    # (01000000 00 000000 00000000) open a valid big-endian one with a frame_id of 2**24 bytes.
    little = cdr.encode_joint_state(4, "", [], [], [], [])
    frame_id = "\x00" * 8 + "a" * (2**24 - 9)
    big = (b"\x00\x00\x00\x00" + struct.pack(">iI", 0, 4) + struct.pack(">I", 2**24)
           + frame_id.encode() + b"\x00" + struct.pack(">4I", 0, 0, 0, 0))
    assert big[12:24] == little[12:24]  # what the decoder remembers of `little`
    assert cdr.decode_joint_state(little) == cdr.JointStateData(4, "", (), (), (), ())
    assert cdr.decode_joint_state(big) == cdr.JointStateData(4, frame_id, (), (), (), ())
    msg = JointState(header=header(3, ""), name=["rho1", "rho2"], position=[1.0, 2.0])
    big_endian, _ = reference_cdr(msg, ">")
    assert cdr.decode_joint_state(big_endian) == cdr.decode_joint_state(serialize_message(msg))


def test_values_the_messages_cannot_hold_raise_cdr_error() -> None:
    with pytest.raises(cdr.CdrError):
        cdr.encode_tool_setpoint(MAX_STAMP_NS + 1, "pkm_base", 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(cdr.CdrError):
        cdr.encode_tool_setpoint(MIN_STAMP_NS - 1, "pkm_base", 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(cdr.CdrError):
        cdr.encode_pose_stamped(0, "pkm_base", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))  # a 3-element quaternion
    with pytest.raises(cdr.CdrError):
        cdr.encode_joint_state(0, "pkm_base", ["rho1"], ["one"], [], [])
    with pytest.raises(cdr.CdrError):
        cdr.encode_joint_trajectory(0, "pkm_base", ["rho1"], [1.0], [0.0], 2**31 * NS)
    with pytest.raises(cdr.CdrError):
        cdr.encode_tool_trajectory(0, "pkm_base", [(0, 0.0, 0.0, 0.0)])
    fields = {"stamp_ns": 0, "frame_id": "", "joint_names": [], "reference_positions": [],
              "reference_velocities": [], "feedback_positions": [], "error_positions": [],
              "reference_tool": (0.0, 0.0, 0.0), "feedback_tool": (0.0, 0.0, 0.0),
              "error_tool": (0.0, 0.0, 0.0), "goal_tool": (0.0, 0.0, 0.0), "mode": 256, "status": 0,
              "reason": "", "last_command_stamp_ns": 0, "arrived": False, "refused_index": -1}
    with pytest.raises(cdr.CdrError):
        cdr.encode_controller_state(**fields)  # mode is a uint8
    with pytest.raises(cdr.CdrError):
        cdr.encode_controller_state(**{**fields, "mode": 0, "reason": "\udc80"})  # not UTF-8 encodable


def test_imports_only_the_standard_library() -> None:
    # A fresh interpreter, so that what this test module imported does not hide an import.
    probe = ("import sys; before = set(sys.modules); import pkm_controller.cdr; "
             "print(' '.join(sorted({m.split('.')[0] for m in set(sys.modules) - before})))")
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True, text=True,
                         timeout=60)
    foreign = {name for name in out.stdout.split()
               if name not in sys.stdlib_module_names and not name.startswith("_")}
    assert foreign == {"pkm_controller"}
