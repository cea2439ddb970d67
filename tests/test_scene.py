"""The 3D scene without a ROS graph: the legs' points against the kinematics, the markers of
scene.SceneModel, the margin bands at the machine's thresholds, the path history, and the
conversion to visualization_msgs/MarkerArray and geometry_msgs/TransformStamped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pkm_controller import conversions, kinematics, scene, topics
from pkm_controller.errors import ConfigError
from pkm_controller.kinematics import Geometry, Thresholds, Workspace
from pkm_controller.machine import load_machine

GEOMETRY = load_machine()  # the default machine file: joint limits and a workspace square
POSES = [(0.0, 0.0, 0.0), (0.1, 0.05, 0.2), (-0.12, 0.08, -0.5), (0.15, -0.1, 0.7)]


def by_key(markers):
    return {(m.namespace, m.marker_id): m for m in markers}


def distance(a, b):
    return math.dist(a, b)


def scene_at(pose, margin=0.5, geometry=GEOMETRY):
    ik = kinematics.inverse_kinematics(geometry, *pose)
    assert ik.joints is not None
    model = scene.SceneModel(geometry)
    model.update(0.0, ik.joints, pose, margin)
    return model, ik.joints


# ---- kinematics.leg_points ------------------------------------------------------------------

@pytest.mark.parametrize("pose", POSES)
def test_leg_points_close_the_legs_at_the_inverse_kinematics(pose):
    ik = kinematics.inverse_kinematics(GEOMETRY, *pose)
    legs = kinematics.leg_points(GEOMETRY, ik.joints, pose)
    g = GEOMETRY
    assert distance(legs.p, legs.a1) == pytest.approx(g.L, abs=1e-12)
    assert distance(legs.p, legs.a2) == pytest.approx(g.L, abs=1e-12)
    assert distance(legs.b3, legs.a3) == pytest.approx(g.L2, abs=1e-12)
    assert distance(legs.p, legs.b3) == pytest.approx(g.L1, abs=1e-12)
    # The working mode and leg 3's branch of the spec: (p - a_i).e_i > 0, B3 above A3.
    assert legs.p[0] - legs.a1[0] > 0 and legs.p[1] - legs.a2[1] > 0
    assert legs.b3[2] > legs.a3[2]
    # The leg-3 margin m_a = h / L2 recomputed from the drawn points.
    assert (legs.b3[2] - legs.a3[2]) / g.L2 == pytest.approx(ik.margins.m_a, abs=1e-12)


def test_leg_points_at_the_isotropic_point_follow_the_placement_rule():
    g = Geometry.paper_default()
    legs = kinematics.leg_points(g, (-g.L, -g.L, -g.L2), (0.0, 0.0, 0.0))
    assert legs.a1 == (-1.0, 0.0, 0.0) and legs.a2 == (0.0, -1.0, 0.0)
    # Placement rule: at P = C, beta = 0, B3 = G and A3 B3 lies along e3.
    assert legs.b3 == pytest.approx(legs.g, abs=1e-15)
    assert legs.a3 == pytest.approx((legs.g[0], legs.g[1], -g.L2), abs=1e-15)
    assert legs.g == pytest.approx((math.sqrt(0.5), -math.sqrt(0.5), 0.0), abs=1e-15)


def test_leg_points_from_the_direct_kinematics_of_the_joints():
    joints = (-0.9, -1.05, -1.7)
    fk = kinematics.direct_kinematics(GEOMETRY, *joints)
    assert fk.pose is not None
    legs = kinematics.leg_points(GEOMETRY, joints, fk.pose)
    assert distance(legs.p, legs.a1) == pytest.approx(GEOMETRY.L, abs=1e-9)
    assert distance(legs.b3, legs.a3) == pytest.approx(GEOMETRY.L2, abs=1e-9)


@pytest.mark.parametrize("beta", [-0.7, 0.0, 0.3])
def test_tool_z_is_z_turned_by_beta_about_j(beta):
    legs = kinematics.leg_points(GEOMETRY, (-1.0, -1.0, -1.8), (0.05, 0.02, beta))
    tool_z = np.array(legs.tool_z)
    j = np.array(legs.axis_j)
    assert np.linalg.norm(tool_z) == pytest.approx(1.0)
    assert float(tool_z @ j) == pytest.approx(0.0, abs=1e-15)
    assert float(tool_z[2]) == pytest.approx(math.cos(beta))
    # Right-hand rule about j: z x tool_z points along j with the sign of beta.
    assert float(np.cross([0.0, 0.0, 1.0], tool_z) @ j) == pytest.approx(math.sin(beta))
    # P - B3 is L1 n turned by the same rotation: perpendicular to the tool's z axis.
    assert float((np.array(legs.p) - np.array(legs.b3)) @ tool_z) == pytest.approx(0.0, abs=1e-12)


# ---- the markers -----------------------------------------------------------------------------

def test_scene_has_the_machines_parts():
    model, _ = scene_at(POSES[1])
    markers = by_key(model.markers())
    namespaces = {ns for ns, _ in markers}
    assert {scene.NS_BASE_FRAME, scene.NS_WORKSPACE, scene.NS_RAILS, scene.NS_SLIDERS, scene.NS_PPA_LEGS,
            scene.NS_PUU_LEG, scene.NS_JOINTS, scene.NS_AXIS_J, scene.NS_TOOL, scene.NS_TCP,
            scene.NS_LABEL} == namespaces
    assert [k for k in markers if k[0] == scene.NS_PPA_LEGS] == [(scene.NS_PPA_LEGS, 1),
                                                                 (scene.NS_PPA_LEGS, 2)]
    assert [k for k in markers if k[0] == scene.NS_PUU_LEG] == [(scene.NS_PUU_LEG, 3)]
    assert len(markers) == len(model.markers()), "a (namespace, id) pair is used twice"


@pytest.mark.parametrize("pose", POSES)
def test_parallelograms_and_sliders_are_at_the_kinematics_points(pose):
    model, joints = scene_at(pose)
    markers = by_key(model.markers())
    legs = kinematics.leg_points(GEOMETRY, joints, pose)
    sliders = markers[(scene.NS_SLIDERS, 0)].points
    assert sliders == (legs.a1, legs.a2, legs.a3)
    assert sliders[0] == (joints[0], 0.0, 0.0) and sliders[1] == (0.0, joints[1], 0.0)
    assert sliders[2][2] == joints[2]
    half = 0.5 * model.config.parallelogram_width_m
    for leg_id, slider in ((1, legs.a1), (2, legs.a2)):
        bars = np.array(markers[(scene.NS_PPA_LEGS, leg_id)].points).reshape(-1, 2, 3)
        # The two long bars run from the slider to P, offset by +-half along z, each of length L.
        for bar, offset in ((bars[0], half), (bars[1], -half)):
            assert bar[0] == pytest.approx(np.add(slider, (0, 0, offset)), abs=1e-15)
            assert bar[1] == pytest.approx(np.add(legs.p, (0, 0, offset)), abs=1e-15)
            assert np.linalg.norm(bar[1] - bar[0]) == pytest.approx(GEOMETRY.L, abs=1e-12)
        midline_start = 0.5 * (bars[0][0] + bars[1][0])
        midline_end = 0.5 * (bars[0][1] + bars[1][1])
        assert midline_start == pytest.approx(slider) and midline_end == pytest.approx(legs.p)
    a3, b3, b3_again, p = markers[(scene.NS_PUU_LEG, 3)].points
    assert (a3, b3, b3_again, p) == (legs.a3, legs.b3, legs.b3, legs.p)
    assert markers[(scene.NS_TCP, 0)].position == (pose[0], pose[1], 0.0)


@pytest.mark.parametrize("beta", [-0.6, 0.0, 0.4])
def test_tool_arrow_and_axis_j(beta):
    model, _ = scene_at((0.05, -0.03, beta))
    markers = by_key(model.markers())
    tail, head = (np.array(p) for p in markers[(scene.NS_TOOL, 0)].points)
    assert tail == pytest.approx([0.05, -0.03, 0.0])
    direction = (head - tail) / np.linalg.norm(head - tail)
    psi = GEOMETRY.psi
    n = np.array([-math.sin(psi), math.cos(psi), 0.0])
    assert direction == pytest.approx(math.cos(beta) * np.array([0, 0, 1.0]) - math.sin(beta) * n)
    start, end = (np.array(p) for p in markers[(scene.NS_AXIS_J, 0)].points)
    axis = (end - start) / np.linalg.norm(end - start)
    assert axis == pytest.approx([math.cos(psi), math.sin(psi), 0.0])
    assert 0.5 * (start + end) == pytest.approx(tail)  # through P


def test_workspace_square_is_the_workspace_corners_closed():
    model, _ = scene_at(POSES[0])
    square = by_key(model.markers())[(scene.NS_WORKSPACE, 0)]
    assert square.kind == scene.MarkerKind.LINE_STRIP
    corners = GEOMETRY.workspace.corners()
    assert square.points == (*((x, y, 0.0) for x, y in corners), (corners[0][0], corners[0][1], 0.0))


def test_rails_span_the_joint_travel():
    model, _ = scene_at(POSES[0])
    rails = np.array(by_key(model.markers())[(scene.NS_RAILS, 0)].points).reshape(3, 2, 3)
    axes = GEOMETRY.joint_limits.axes
    assert rails[0] == pytest.approx(np.array([[axes[0].lower, 0, 0], [axes[0].upper, 0, 0]]))
    assert rails[1] == pytest.approx(np.array([[0, axes[1].lower, 0], [0, axes[1].upper, 0]]))
    g = kinematics.guide_foot(GEOMETRY)
    assert rails[2] == pytest.approx(np.array([[g[0], g[1], axes[2].lower], [g[0], g[1], axes[2].upper]]))


def test_base_frame_axes_are_red_green_blue_along_e1_e2_e3():
    model = scene.SceneModel(GEOMETRY)
    markers = by_key(model.markers())
    for i in range(3):
        arrow = markers[(scene.NS_BASE_FRAME, i)]
        tail, head = arrow.points
        assert tail == (0.0, 0.0, 0.0)
        assert np.argmax(np.abs(head)) == i and head[i] > 0
        assert arrow.color == scene.AXIS_COLOURS[i] and np.argmax(arrow.color[:3]) == i


def test_before_any_input_only_the_fixed_parts_and_a_waiting_label():
    model = scene.SceneModel(GEOMETRY)
    model.update(0.0, None, None, None)
    namespaces = {m.namespace for m in model.markers()}
    assert namespaces == {scene.NS_BASE_FRAME, scene.NS_WORKSPACE, scene.NS_LABEL}
    assert "waiting" in by_key(model.markers())[(scene.NS_LABEL, 0)].text
    assert len(model.path) == 0


def test_a_machine_without_workspace_or_limits_still_draws():
    g = Geometry()  # no workspace square, no joint limits
    model, _ = scene_at((0.0, 0.0, 0.0), geometry=g)
    markers = by_key(model.markers())
    assert (scene.NS_WORKSPACE, 0) not in markers
    rails = np.array(markers[(scene.NS_RAILS, 0)].points).reshape(3, 2, 3)
    assert np.linalg.norm(rails[:, 1] - rails[:, 0], axis=1) == pytest.approx([1.0] * 3)


# ---- margin bands ------------------------------------------------------------------------------

def test_bands_switch_at_the_machines_thresholds():
    t = GEOMETRY.thresholds
    band = scene.margin_band
    assert band(1.0, t) == band(t.decelerate_threshold, t) == scene.MarginBand.INSIDE
    assert band(math.nextafter(t.decelerate_threshold, 0.0), t) == scene.MarginBand.DECELERATE
    assert band(math.nextafter(t.halt_threshold, 1.0), t) == scene.MarginBand.DECELERATE
    assert band(t.halt_threshold, t) == band(-0.5, t) == band(-math.inf, t) == scene.MarginBand.HALT
    assert band(None, t) == band(math.nan, t) == scene.MarginBand.UNKNOWN


def test_bands_follow_other_thresholds():
    t = Thresholds(decelerate_threshold=0.4, halt_threshold=0.2)
    assert scene.margin_band(0.3, t) == scene.MarginBand.DECELERATE
    assert scene.margin_band(0.3, Thresholds()) == scene.MarginBand.INSIDE


def test_the_tool_centre_point_takes_its_bands_colour():
    t = GEOMETRY.thresholds
    for margin, band in ((0.8, scene.MarginBand.INSIDE), (0.5 * (t.decelerate_threshold + t.halt_threshold),
                                                          scene.MarginBand.DECELERATE),
                         (0.0, scene.MarginBand.HALT)):
        model, _ = scene_at(POSES[1], margin=margin)
        assert model.band == band
        assert by_key(model.markers())[(scene.NS_TCP, 0)].color == scene.BAND_COLOURS[band]
    assert len({scene.BAND_COLOURS[b] for b in scene.MarginBand}) == 4


# ---- the path travelled ----------------------------------------------------------------------

def test_path_is_decimated_and_bounded():
    path = scene.PathHistory(max_points=5, min_spacing_m=0.01)
    inside = scene.MarginBand.INSIDE
    assert path.add(0.0, 0.0, inside)
    assert not path.add(0.005, 0.0, inside)  # closer than the spacing
    assert path.add(0.005, 0.0, scene.MarginBand.DECELERATE)  # the band changed: kept
    assert not path.add(math.nan, 0.0, inside)
    for i in range(10):
        path.add(0.1 * (i + 1), 0.0, inside)
    points = path.points()
    assert len(points) == 5 and points[-1][0] == pytest.approx(1.0)  # the oldest went first


def test_path_marker_colours_each_point_by_its_band():
    model = scene.SceneModel(GEOMETRY, scene.SceneConfig(path_max_points=100, path_min_spacing_m=0.001))
    model.update(0.0, None, (0.0, 0.0, 0.0), None)
    assert len(model.path) == 1 and model.path_marker().points == ()  # a strip needs two points
    model.path.clear()
    t = GEOMETRY.thresholds
    margins = [0.9, 0.9, 0.5 * (t.decelerate_threshold + t.halt_threshold), t.halt_threshold]
    for i, margin in enumerate(margins):
        pose = (0.01 * i, 0.0, 0.0)
        model.update(0.05 * i, kinematics.inverse_kinematics(GEOMETRY, *pose).joints, pose, margin)
    marker = model.path_marker()
    assert marker.kind == scene.MarkerKind.LINE_STRIP
    assert marker.points == tuple((0.01 * i, 0.0, 0.0) for i in range(4))
    c = scene.BAND_COLOURS
    assert marker.colors == (c[scene.MarginBand.INSIDE], c[scene.MarginBand.INSIDE],
                             c[scene.MarginBand.DECELERATE], c[scene.MarginBand.HALT])


def test_scene_config_refuses_bad_values():
    with pytest.raises(ConfigError, match="path_max_points"):
        scene.SceneConfig(path_max_points=1)
    with pytest.raises(ConfigError, match="path_min_spacing_m"):
        scene.SceneConfig(path_min_spacing_m=0.0)


# ---- conversions -----------------------------------------------------------------------------

def test_marker_kinds_are_the_messages_type_codes():
    from visualization_msgs.msg import Marker

    for kind in scene.MarkerKind:
        assert getattr(Marker, kind.name) == kind.value


def test_marker_array_carries_every_marker_in_pkm_base():
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    model, _ = scene_at(POSES[2])
    specs = model.markers()
    array = deserialize_message(conversions.scene_marker_array_cdr(specs, 5 * 10**9 + 7), MarkerArray)
    assert len(array.markers) == len(specs)
    for msg, spec in zip(array.markers, specs, strict=True):
        assert msg.header.frame_id == topics.BASE_FRAME
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 7)
        assert (msg.ns, msg.id, msg.type, msg.action) == (spec.namespace, spec.marker_id, int(spec.kind),
                                                         Marker.ADD)
        assert [(p.x, p.y, p.z) for p in msg.points] == list(spec.points)
        assert len(msg.colors) == len(spec.colors)
        assert msg.text == spec.text
        assert msg.pose.orientation.w == 1.0


def test_tool_transform_is_the_tool_pose_unchanged():
    pose = (0.1, -0.05, 0.3)
    data = conversions.ToolPoseEncoder(GEOMETRY.psi).encode(1_234_567_890, pose)
    decoded = conversions.tool_pose_from_cdr(data, GEOMETRY.psi)
    assert decoded is not None
    sample, xyb = decoded
    assert xyb == pytest.approx(pose)
    msg = conversions.tool_transform(sample)
    assert msg.header.frame_id == topics.BASE_FRAME and msg.child_frame_id == topics.TOOL_FRAME
    assert conversions.time_to_ns(msg.header.stamp) == 1_234_567_890
    t, q = msg.transform.translation, msg.transform.rotation
    assert (t.x, t.y, t.z) == sample.position
    assert (q.x, q.y, q.z, q.w) == sample.orientation
    # The rotation turns z into the tool's z axis of the scene.
    legs = kinematics.leg_points(GEOMETRY, (-1.0, -1.0, -1.8), pose)
    x, y, z, w = q.x, q.y, q.z, q.w
    rotated_z = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
    assert rotated_z == pytest.approx(legs.tool_z)


def test_garbled_inputs_give_none():
    assert conversions.tool_pose_from_cdr(b"\x00\x01", GEOMETRY.psi) is None
    assert conversions.margin_from_cdr(b"\x00\x01") is None


def test_workspace_of_a_rotated_square():
    g = Geometry(workspace=Workspace((0.05, 0.0), 0.3, 0.2))
    model = scene.SceneModel(g)
    square = by_key(model.markers())[(scene.NS_WORKSPACE, 0)]
    assert [p[:2] for p in square.points[:4]] == list(g.workspace.corners())
