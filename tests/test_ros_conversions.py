"""Message <-> core-type conversions and the diagnostics helper, without a ROS graph (no nodes:
messages are built and read in this process)."""

from __future__ import annotations

import math

import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import JointState

from pkm_controller import conversions, diagnostics, topics


@pytest.mark.parametrize("beta", [-1.2, -0.3, 0.0, 0.4, 1.5])
@pytest.mark.parametrize("psi", [0.0, math.pi / 4, 2.0])
def test_tool_pose_quaternion_is_a_rotation_about_j(beta, psi):
    msg = conversions.pose_stamped((0.1, -0.2, beta), psi, conversions.ns_to_time(5))
    q = msg.pose.orientation
    assert math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, rel_tol=1e-12)
    # The rotation axis (q.x, q.y, q.z) / sin(beta/2) is j = (cos psi, sin psi, 0).
    if abs(beta) > 1e-9:
        s = math.sin(beta / 2)
        assert math.isclose(q.x / s, math.cos(psi), abs_tol=1e-12)
        assert math.isclose(q.y / s, math.sin(psi), abs_tol=1e-12)
        assert q.z == 0.0
    assert msg.pose.position.z == 0.0 and msg.header.frame_id == topics.BASE_FRAME
    x, y, b = conversions.pose_from_pose_stamped(msg, psi)
    assert (x, y) == (0.1, -0.2) and math.isclose(b, beta, abs_tol=1e-12)


def test_joint_state_is_read_by_name_in_any_order():
    msg = JointState(name=["rho3", "rho1", "rho2"], position=[3.0, 1.0, 2.0], velocity=[0.3, 0.1, 0.2])
    assert conversions.joint_positions(msg) == (1.0, 2.0, 3.0)
    assert conversions.joint_velocities(msg) == (0.1, 0.2, 0.3)


@pytest.mark.parametrize("names,positions", [
    (["rho1", "rho2"], [1.0, 2.0]),                       # a joint missing
    (["rho1", "rho2", "rho3"], [1.0, math.nan, 3.0]),     # lost feedback
    (["rho1", "rho2", "rho3"], [1.0, 2.0]),               # lengths differ
])
def test_unusable_joint_state_gives_none(names, positions):
    assert conversions.joint_positions(JointState(name=names, position=positions)) is None


def test_joint_command_is_one_point_due_one_period_later():
    msg = conversions.joint_command(conversions.ns_to_time(1_000), (-1.0, -0.9, -1.8), (0.1, 0.0, -0.2),
                                    0.002)
    assert msg.joint_names == list(topics.JOINT_NAMES) and len(msg.points) == 1
    assert conversions.duration_to_seconds(msg.points[0].time_from_start) == pytest.approx(0.002)
    assert conversions.command_point(msg) == ((-1.0, -0.9, -1.8), (0.1, 0.0, -0.2))
    msg.points[0].positions = [0.0, math.inf, 0.0]
    assert conversions.command_point(msg) is None


def test_stamp_age_and_zero_stamp():
    assert conversions.stamp_age_s(conversions.ns_to_time(0), 10**9) is None
    now = 2_000_000_000
    assert conversions.stamp_age_s(conversions.ns_to_time(1_500_000_000), now) == pytest.approx(0.5)
    assert conversions.stamp_age_s(conversions.ns_to_time(3_000_000_000), now) == pytest.approx(-1.0)
    t = conversions.ns_to_time(12_345_678_901)
    assert (t.sec, t.nanosec) == (12, 345_678_901) and conversions.time_to_ns(t) == 12_345_678_901


def test_qos_profiles_follow_the_specs():
    stream = conversions.qos_profile(topics.STREAM_QOS)
    assert stream.reliability == ReliabilityPolicy.RELIABLE and stream.depth == topics.STREAM_QOS.depth
    assert stream.durability == DurabilityPolicy.VOLATILE
    latched = conversions.qos_profile(topics.QosSpec(False, 1, True, "test"))
    assert latched.reliability == ReliabilityPolicy.BEST_EFFORT
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_margins_message_carries_thresholds_and_nan_without_margins():
    from pkm_controller import kinematics, safety

    msg = conversions.margins_message(
        stamp=conversions.ns_to_time(1), source="commanded", pose=(0.0, 0.0, 0.0), margins=None,
        margin=-math.inf, binding="assembly", thresholds=kinematics.Thresholds(),
        watchdog=safety.WatchdogConfig(), velocity_scale=0.0, status=-1, reason="no assembly")
    assert math.isnan(msg.lambda_1) and math.isnan(msg.m_b)
    assert msg.halt_threshold == safety.WatchdogConfig().halt_threshold
    assert msg.lambda_max == kinematics.Thresholds().lambda_max and msg.status == -1


def test_status_builder_keeps_the_worst_level():
    status = diagnostics.StatusBuilder()
    status.summary(diagnostics.OK, "fine")
    status.merge_summary(diagnostics.WARN, "slow")
    status.merge_summary(diagnostics.OK, "ignored")
    status.merge_summary(diagnostics.WARN, "late")
    assert (status.level, status.message) == (diagnostics.WARN, "slow; late")
    status.merge_summary(diagnostics.ERROR, "broken")
    assert (status.level, status.message) == (diagnostics.ERROR, "broken")
    status.add("margin [-]", 0.123456789)
    assert status.values == [("margin [-]", "0.123457")]


def test_frequency_and_timestamp_checks():
    freq = diagnostics.FrequencyStatus(500.0, 500.0)
    silent = diagnostics.StatusBuilder()
    freq.run(silent)
    assert silent.level == diagnostics.ERROR  # no events at all
    stamps = diagnostics.TimeStampStatus(max_age_s=0.5)
    stamps.tick(0.1)
    stamps.tick(0.9)
    late = diagnostics.StatusBuilder()
    stamps.run(late)
    assert late.level == diagnostics.ERROR and "past" in late.message
    fresh = diagnostics.StatusBuilder()
    stamps.tick(0.1)
    stamps.run(fresh)
    assert fresh.level == diagnostics.OK
    assert conversions.diagnostic_level(b"\x02") == 2 and conversions.diagnostic_level(3) == 3
