"""The hot path's bytes are the standard messages: what conversions' CDR encoders write for the
core's plain types, rclpy decodes into the messages the typed conversions build, and what rclpy
serialises, conversions' decoders read back into the core's inputs (no ROS graph)."""

from __future__ import annotations

import math

import pytest
from geometry_msgs.msg import PoseStamped
from pkm_interfaces.msg import ControllerState, SingularityMargins, ToolSetpoint, ToolTrajectory
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pkm_controller import controller_core, conversions, topics
from sim_machine import SimulatedMachine, setpoint


@pytest.fixture(scope="module")
def moving() -> SimulatedMachine:
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(setpoint(0.2, 0.1, 0.2, feed=0.1))
    machine.run(0.4)
    return machine


def test_controller_state_bytes_are_the_typed_message(moving):
    state = moving.states[-1]
    decoded = deserialize_message(conversions.controller_state_cdr(state), ControllerState)
    typed = conversions.fill_controller_state(ControllerState(), state)
    assert decoded == typed
    assert list(decoded.reference_positions) == list(state.reference_joints)
    assert decoded.mode == int(state.mode) and decoded.header.frame_id == topics.BASE_FRAME


def test_joint_command_bytes_are_the_typed_message(moving):
    s = moving.states[-1]
    decoded = deserialize_message(conversions.joint_command_cdr(s.stamp_ns, s.reference_joints,
                                                                s.joint_velocities, 0.002), JointTrajectory)
    typed = conversions.joint_command(conversions.ns_to_time(s.stamp_ns), s.reference_joints,
                                      s.joint_velocities, 0.002)
    assert decoded == typed
    back = conversions.joint_command_from_cdr(serialize_message(typed))
    assert back == (s.stamp_ns, 0.002, s.reference_joints, s.joint_velocities)


def test_joint_state_and_pose_bytes_are_the_typed_messages(moving):
    s = moving.states[-1]
    stamp = conversions.ns_to_time(s.stamp_ns)
    velocities, efforts = (0.1, 0.2, 0.3), (1.0, 2.0, 3.0)
    data = conversions.JointStateEncoder().encode(s.stamp_ns, s.feedback_joints, velocities, efforts)
    typed_joints = conversions.joint_state(stamp, s.feedback_joints, velocities, efforts)
    assert deserialize_message(data, JointState) == typed_joints
    psi = moving.geometry.psi
    data = conversions.ToolPoseEncoder(psi).encode(s.stamp_ns, s.feedback_tool)
    pose = deserialize_message(data, PoseStamped)
    typed = conversions.pose_stamped(s.feedback_tool, psi, stamp)
    assert pose.header == typed.header and pose.pose.position == typed.pose.position
    for axis in "xyzw":
        assert math.isclose(getattr(pose.pose.orientation, axis), getattr(typed.pose.orientation, axis),
                            abs_tol=1e-15)


def test_margins_bytes_carry_the_report_and_the_thresholds(moving):
    report = [r for r in moving.reports if r.source == "commanded"][-1]
    encoder = conversions.MarginsEncoder("commanded", moving.geometry.thresholds, moving.watchdog.config)
    msg = deserialize_message(encoder.encode(report), SingularityMargins)
    assert msg.source == "commanded" and msg.status == int(report.status) and msg.reason == report.reason
    assert (msg.x, msg.y, msg.beta) == report.pose and msg.margin == report.margin
    assert msg.lambda_1 == report.margins.lambda_1
    assert msg.halt_threshold == moving.watchdog.config.halt_threshold
    verdict = conversions.watchdog_verdict_from_cdr(serialize_message(msg))
    expected = controller_core.WatchdogVerdict(int(report.status), report.velocity_scale, report.reason)
    assert verdict == expected


def test_commands_from_typed_messages_and_garbled_bytes():
    stamp = conversions.ns_to_time(1_700_000_000_123_456_789)
    msg = conversions.make_setpoint(0.1, -0.2, 0.3, feed=0.05, stamp=stamp)
    command = conversions.setpoint_command_from_cdr(serialize_message(msg))
    assert command == controller_core.Command(controller_core.CommandKind.SETPOINT, 1_700_000_000_123_456_789,
                                              topics.BASE_FRAME,
                                              (controller_core.CommandPoint(0.1, -0.2, 0.3, 0.05),))
    waypoints = [(0.5, 0.1, 0.0, 0.0, 0.02), (1.25, 0.2, 0.1, 0.0, 0.0)]
    trajectory = conversions.make_trajectory(waypoints, stamp=stamp)
    command = conversions.trajectory_command_from_cdr(serialize_message(trajectory))
    assert [p.time_from_start_s for p in command.points] == [0.5, 1.25]
    assert isinstance(trajectory, ToolTrajectory) and isinstance(msg, ToolSetpoint)
    # The waypoints stay packed until indexed: a slice unpacks only its own.
    assert isinstance(command.points, conversions.PackedCommandPoints) and len(command.points) == 2
    assert command.points[-1] == controller_core.CommandPoint(0.2, 0.1, 0.0, 0.0, 1.25)
    assert command.points[1:5] == [command.points[1]] and command.points[0:0] == []
    with pytest.raises(IndexError):
        command.points[2]
    # Garbled bytes are data, not exceptions: an empty command (refused) or no input.
    assert conversions.setpoint_command_from_cdr(b"\x00\x01\x00\x00\x01").points == ()
    assert conversions.trajectory_command_from_cdr(b"").points == ()
    assert conversions.feedback_from_cdr(b"junk").positions is None
    assert conversions.watchdog_verdict_from_cdr(b"") is None
    assert conversions.commanded_pose_from_cdr(b"\x00\x01") is None
    assert conversions.joint_command_from_cdr(b"\x00") is None


def test_feedback_in_another_joint_order_and_lost_feedback():
    stamp = conversions.ns_to_time(5)
    msg = JointState(name=["rho3", "rho1", "rho2"], position=[3.0, 1.0, 2.0])
    msg.header.stamp = stamp
    assert conversions.feedback_from_cdr(serialize_message(msg)).positions == (1.0, 2.0, 3.0)
    lost = conversions.joint_state(stamp, (math.nan,) * 3, (0.0,) * 3, (0.0,) * 3)
    assert conversions.feedback_from_cdr(serialize_message(lost)) == controller_core.Feedback(5, None)
