"""Every conversion between ROS messages and the core's plain types, and QosSpec -> QoSProfile.

The nodes stay thin: they call these functions and never build messages field by field
themselves. Units are those of the messages: metres, radians, seconds, newtons.

Two kinds: typed rclpy messages (clients, tests, the rare paths) and CDR bytes (the machine's
hot path: raw subscriptions and `publisher.publish(bytes)`, through `pkm_controller.cdr`), both
with the same field conventions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import SupportsInt, overload

from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseStamped, TransformStamped
from pkm_interfaces.msg import ControllerState, SingularityMargins, ToolSetpoint, ToolTrajectory, ToolWaypoint
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pkm_controller import cdr, controller_core, plant_core, plant_model, scene, topics
from pkm_controller.bag.qos import QosProfileData
from pkm_controller.kinematics import Margins, Thresholds, Vec3
from pkm_controller.safety import WatchdogConfig
from pkm_controller.watchdog_core import MarginReport

CONTROL_INPUT_QOS = topics.QosSpec(
    False, 5, False,
    "control input (feedback, commands, margins) of a node that acts on the newest sample only: "
    "a short queue, so that a node that fell behind on a loaded machine drops old samples instead "
    "of acting on a backlog; best effort (see CONTROL_STREAM_INPUT_QOS)")
CONTROL_STREAM_INPUT_QOS = topics.QosSpec(
    False, topics.STREAM_QOS.depth, False,
    "control-rate stream that a control node evaluates sample by sample (the plant's joint "
    "commands, the watchdog's inputs): the stream's depth, best effort")
"""Why best effort: a reliable reader delivers in order, so one lost packet holds back every later
sample until the writer's next heartbeat repairs it (Fast DDS: seconds). Through a link with 20 ms
delay and 5 % loss, a reliable reader of /joint_states got 299 samples in 20 s with gaps up to 3 s,
a best-effort one 9 443 with gaps up to 8 ms (README, Topics and services): a best-effort reader
skips the lost sample and takes the next one a period later. A best-effort
reader matches the reliable writers of the streams, which stay reliable for the recorder (a
reliable reader): the bag still gets every sample. Loss of the whole stream is the stale-input
timeout's job. PlantState stays reliable (topics.STATE_QOS): its fault is sent on change."""


def qos_profile(spec: topics.QosSpec) -> QoSProfile:
    """The rclpy QoSProfile of a QosSpec (keep-last history of spec.depth samples)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local
                    else DurabilityPolicy.VOLATILE),
    )


def qos_from_profile_data(data: QosProfileData) -> QoSProfile:
    """The rclpy QoSProfile of a recorded (or requested) rosbag2 QoS profile: keep-last of its
    depth; best effort only where the profile says so; transient local only where it says so."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=data.depth,
        reliability=(ReliabilityPolicy.BEST_EFFORT if data.reliability == "best_effort"
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if data.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


# --- time -------------------------------------------------------------------------------------

def time_to_ns(stamp: TimeMsg) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> TimeMsg:
    """Integer nanoseconds -> builtin_interfaces/Time."""
    return TimeMsg(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def seconds_to_duration(seconds: float) -> DurationMsg:
    """Seconds (>= 0) -> builtin_interfaces/Duration."""
    ns = max(0, round(seconds * 1e9))
    return DurationMsg(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def duration_to_seconds(duration: DurationMsg) -> float:
    """builtin_interfaces/Duration -> seconds."""
    return float(duration.sec) + float(duration.nanosec) * 1e-9


def stamp_age_s(stamp: TimeMsg, now_ns: int) -> float | None:
    """Age of a header stamp in seconds (negative: in the future); None for a zero stamp."""
    ns = time_to_ns(stamp)
    if ns == 0:
        return None
    return (now_ns - ns) * 1e-9


def same_stamp(a: TimeMsg, b: TimeMsg) -> bool:
    """True when two stamps are equal to the nanosecond."""
    return int(a.sec) == int(b.sec) and int(a.nanosec) == int(b.nanosec)


# --- tool space -------------------------------------------------------------------------------

def setpoint_pose(msg: ToolSetpoint | ToolWaypoint) -> Vec3:
    """(x, y, beta) of a pkm_interfaces/ToolSetpoint or ToolWaypoint (m, m, rad)."""
    return (float(msg.x), float(msg.y), float(msg.beta))


def make_setpoint(x: float, y: float, beta: float, *, feed: float, stamp: TimeMsg,
                  frame_id: str = topics.BASE_FRAME) -> ToolSetpoint:
    """A pkm_interfaces/ToolSetpoint (m, m, rad, feed m/s; 0 = the controller's default)."""
    msg = ToolSetpoint()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.x, msg.y, msg.beta, msg.feed_rate = float(x), float(y), float(beta), float(feed)
    return msg


def make_trajectory(waypoints: Sequence[tuple[float, float, float, float, float]], *,
                    stamp: TimeMsg, frame_id: str = topics.BASE_FRAME) -> ToolTrajectory:
    """A pkm_interfaces/ToolTrajectory from (time_from_start s, x m, y m, beta rad, feed m/s)."""
    msg = ToolTrajectory()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    for t, x, y, beta, feed in waypoints:
        point = ToolWaypoint()
        point.time_from_start = seconds_to_duration(t)
        point.x, point.y, point.beta, point.feed_rate = float(x), float(y), float(beta), float(feed)
        msg.points.append(point)
    return msg


def pose_stamped(pose: Vec3, psi: float, stamp: TimeMsg, frame_id: str = topics.BASE_FRAME) -> PoseStamped:
    """geometry_msgs/PoseStamped of a tool pose: position (x, y, 0) m, orientation = rotation by
    beta (rad) about j = (cos psi, sin psi, 0), as a unit quaternion."""
    x, y, beta = pose
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(x), float(y), 0.0
    half = 0.5 * beta
    s = math.sin(half)
    msg.pose.orientation.x = math.cos(psi) * s
    msg.pose.orientation.y = math.sin(psi) * s
    msg.pose.orientation.z = 0.0
    msg.pose.orientation.w = math.cos(half)
    return msg


def pose_from_pose_stamped(msg: PoseStamped, psi: float) -> Vec3:
    """Inverse of pose_stamped: (x, y, beta) with beta the signed angle about j (rad)."""
    q = msg.pose.orientation
    return (float(msg.pose.position.x), float(msg.pose.position.y), _beta_of_quaternion(q.x, q.y, q.w, psi))


def _beta_of_quaternion(qx: float, qy: float, qw: float, psi: float) -> float:
    """The signed angle (rad) about j = (cos psi, sin psi, 0) of pose_stamped's quaternion."""
    return 2.0 * math.atan2(qx * math.cos(psi) + qy * math.sin(psi), qw)


# --- joint space ------------------------------------------------------------------------------

def joint_state(stamp: TimeMsg, positions: Sequence[float], velocities: Sequence[float],
                efforts: Sequence[float]) -> JointState:
    """sensor_msgs/JointState of the three actuators (m, m/s, N), names rho1..rho3."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(topics.JOINT_NAMES)
    msg.position = [float(v) for v in positions]
    msg.velocity = [float(v) for v in velocities]
    msg.effort = [float(v) for v in efforts]
    return msg


def joint_positions(msg: JointState) -> Vec3 | None:
    """(rho1, rho2, rho3) in metres from a JointState in any joint order; None when a joint is
    missing or a value is not finite (lost feedback)."""
    return _by_name(msg.name, msg.position)


def joint_velocities(msg: JointState) -> Vec3 | None:
    """(rho1_dot, rho2_dot, rho3_dot) in m/s, or None when missing or not finite."""
    return _by_name(msg.name, msg.velocity)


def _by_name(names: Sequence[str], values: Sequence[float]) -> Vec3 | None:
    if len(values) != len(names):
        return None
    lookup = dict(zip(names, values, strict=True))
    try:
        out = tuple(float(lookup[name]) for name in topics.JOINT_NAMES)
    except KeyError:
        return None
    if not all(math.isfinite(v) for v in out):
        return None
    return (out[0], out[1], out[2])


def joint_command(stamp: TimeMsg, positions: Sequence[float], velocities: Sequence[float],
                  period_s: float) -> JointTrajectory:
    """trajectory_msgs/JointTrajectory with one point (positions m, velocities m/s) due one
    control period after the header stamp, as sent to JointTrajectoryController's
    ~/joint_trajectory topic."""
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.header.frame_id = topics.BASE_FRAME
    msg.joint_names = list(topics.JOINT_NAMES)
    point = JointTrajectoryPoint()
    point.positions = [float(v) for v in positions]
    point.velocities = [float(v) for v in velocities]
    point.time_from_start = seconds_to_duration(period_s)
    msg.points = [point]
    return msg


def command_point(msg: JointTrajectory) -> tuple[Vec3, Vec3] | None:
    """(positions m, velocities m/s) of the first point of a JointTrajectory, reordered to
    rho1..rho3; None when the message is unusable (missing joints, no point, non-finite)."""
    if not msg.points:
        return None
    point = msg.points[0]
    positions = _by_name(msg.joint_names, point.positions)
    if positions is None:
        return None
    if len(point.velocities) == 0:
        return positions, (0.0, 0.0, 0.0)
    velocities = _by_name(msg.joint_names, point.velocities)
    if velocities is None:
        return None
    return positions, velocities


# --- margins ----------------------------------------------------------------------------------

def margins_message(*, stamp: TimeMsg, source: str, pose: Vec3, margins: Margins | None,
                    margin: float, binding: str, thresholds: Thresholds, watchdog: WatchdogConfig,
                    velocity_scale: float, status: int, reason: str) -> SingularityMargins:
    """A pkm_interfaces/SingularityMargins from kinematics.Margins (or None: fields NaN),
    kinematics.Thresholds and safety.WatchdogConfig."""
    msg = SingularityMargins()
    msg.header.stamp = stamp
    msg.header.frame_id = topics.BASE_FRAME
    msg.source = source
    msg.x, msg.y, msg.beta = (float(v) for v in pose)
    nan = float("nan")
    for field in ("lambda_1", "lambda_2", "det_a", "serial_1", "serial_2", "m_a", "m_b"):
        setattr(msg, field, float(getattr(margins, field)) if margins is not None else nan)
    msg.margin = float(margin)
    msg.binding = binding
    msg.lambda_min = float(thresholds.lambda_min)
    msg.lambda_max = float(thresholds.lambda_max)
    msg.leg3_min = float(thresholds.leg3_min)
    msg.decelerate_threshold = float(watchdog.decelerate_threshold)
    msg.halt_threshold = float(watchdog.halt_threshold)
    msg.leaving_multiplier = float(watchdog.leaving_multiplier)
    msg.velocity_scale = float(velocity_scale)
    msg.status = int(status)
    msg.reason = reason
    return msg


# --- diagnostics ------------------------------------------------------------------------------

def diagnostic_level(msg_level: bytes | bytearray | SupportsInt) -> int:
    """DiagnosticStatus.level as an int (rclpy gives a one-byte bytes object)."""
    if isinstance(msg_level, bytes | bytearray):
        return int(msg_level[0]) if msg_level else 0
    return int(msg_level)


# --- CDR bytes of the hot path (raw subscriptions and publishers) -----------------------------

def _positions_by_name(names: Sequence[str], values: Sequence[float]) -> Vec3 | None:
    if len(names) == 3 and tuple(names) == topics.JOINT_NAMES:  # the usual order: no lookup
        out = (float(values[0]), float(values[1]), float(values[2])) if len(values) == 3 else None
        if out is not None and math.isfinite(out[0] + out[1] + out[2]):
            return out
        return None
    return _by_name(names, values)


def feedback_from_cdr(data: bytes) -> controller_core.Feedback:
    """The controller's Feedback from a JointState's CDR: positions rho1..rho3 (m) in any joint
    order, None when a joint is missing or a value is not finite (lost feedback) or the bytes
    are garbled."""
    try:
        msg = cdr.decode_joint_state(data)
    except cdr.CdrError:
        return controller_core.Feedback(0, None)
    return controller_core.Feedback(msg.stamp_ns, _positions_by_name(msg.names, msg.position))


def setpoint_command_from_cdr(data: bytes) -> controller_core.Command:
    """A ToolSetpoint's CDR as a controller Command (garbled bytes: a command with no points, which
    the controller refuses)."""
    try:
        msg = cdr.decode_tool_setpoint(data)
    except cdr.CdrError:
        return controller_core.Command(controller_core.CommandKind.SETPOINT, 0, "", ())
    point = controller_core.CommandPoint(msg.x, msg.y, msg.beta, msg.feed_rate)
    return controller_core.Command(controller_core.CommandKind.SETPOINT, msg.stamp_ns, msg.frame_id, (point,))


class PackedCommandPoints(Sequence[controller_core.CommandPoint]):
    """The waypoints of a ToolTrajectory's CDR as CommandPoints (time_from_start in s), unpacked
    only when indexed: a slice unpacks just its waypoints (cdr.ToolTrajectoryView), so that the
    controller's intake can read a big trajectory a bounded slice per period."""

    __slots__ = ("_view",)

    def __init__(self, view: cdr.ToolTrajectoryView) -> None:
        self._view = view

    def __len__(self) -> int:
        return self._view.count

    @overload
    def __getitem__(self, index: int) -> controller_core.CommandPoint: ...
    @overload
    def __getitem__(self, index: slice) -> list[controller_core.CommandPoint]: ...

    def __getitem__(self, index: int | slice
                    ) -> controller_core.CommandPoint | list[controller_core.CommandPoint]:
        if isinstance(index, slice):
            start, stop, step = index.indices(self._view.count)
            if step != 1:
                return [self[i] for i in range(start, stop, step)]
            point = controller_core.CommandPoint
            return [point(x, y, beta, feed, (sec * 1_000_000_000 + nanosec) * 1e-9)
                    for sec, nanosec, x, y, beta, feed in self._view.records(start, stop)]
        count = self._view.count
        i = index + count if index < 0 else index
        if not 0 <= i < count:
            raise IndexError(f"waypoint {index} of {count}")
        return self[i:i + 1][0]


def trajectory_command_from_cdr(data: bytes) -> controller_core.Command:
    """A ToolTrajectory's CDR as a controller Command (time_from_start in s), its waypoints left
    packed (PackedCommandPoints): this costs the same for 1 and for 100 000 waypoints. Garbled or
    truncated bytes give a command with no points (refused as empty)."""
    kind = controller_core.CommandKind.TRAJECTORY
    try:
        view = cdr.open_tool_trajectory(data)
    except cdr.CdrError:
        return controller_core.Command(kind, 0, "", ())
    return controller_core.Command(kind, view.stamp_ns, view.frame_id, PackedCommandPoints(view))


def watchdog_verdict_from_cdr(data: bytes) -> controller_core.WatchdogVerdict | None:
    """The watchdog's verdict (status, velocity scale, reason) from a SingularityMargins' CDR."""
    try:
        msg = cdr.decode_singularity_margins(data)
    except cdr.CdrError:
        return None
    return controller_core.WatchdogVerdict(int(msg.status), float(msg.velocity_scale), msg.reason)


def commanded_pose_from_cdr(data: bytes) -> tuple[int, Vec3, Vec3] | None:
    """(stamp ns, reference tool pose, goal pose) of a ControllerState's CDR; None when garbled."""
    try:
        msg = cdr.decode_controller_state(data)
    except cdr.CdrError:
        return None
    return msg.stamp_ns, msg.reference_tool, msg.goal_tool


def controller_fault_from_cdr(data: bytes) -> str | None:
    """The fault reason of a ControllerState's CDR when its mode is FAULT, "" for any other mode,
    None when garbled."""
    try:
        msg = cdr.decode_controller_state(data)
    except cdr.CdrError:
        return None
    if msg.mode != controller_core.ControllerMode.FAULT:
        return ""
    return msg.reason or "controller in fault"


def plant_report_from_cdr(data: bytes) -> tuple[str, int, str] | None:
    """(fault reason, header stamp in ns, the controller it serves) of a PlantState's CDR: the
    reason when its state is FAULT, "" for any other state; None when garbled."""
    try:
        msg = cdr.decode_plant_state(data)
    except cdr.CdrError:
        return None
    if msg.state != plant_core.PlantMode.FAULT:
        return "", msg.stamp_ns, msg.controller
    reason = msg.reason or f"fault {plant_model.PlantFault.label_of(msg.fault_code)}"
    return reason, msg.stamp_ns, msg.controller


def plant_state_cdr(stamp_ns: int, status: plant_core.PlantStatus, *, controller: str,
                    foreign_publishers: Sequence[str], foreign_commands_refused: int,
                    command_age_s: float) -> bytes:
    """CDR of the plant's PlantState (see PlantState.msg; command_age_s in s)."""
    return cdr.encode_plant_state(
        stamp_ns=stamp_ns, frame_id="", state=int(status.mode), fault_code=int(status.fault),
        reason=status.reason, faulted_axes=status.faulted_axes, controller=controller,
        foreign_publishers=foreign_publishers, foreign_commands_refused=foreign_commands_refused % 2**32,
        command_age=float(command_age_s))


def joint_command_from_cdr(data: bytes) -> tuple[int, float, Vec3, Vec3] | None:
    """(stamp ns, time_from_start s, positions m, velocities m/s) of the first point of a
    JointTrajectory's CDR, in rho1..rho3 order; None when unusable (garbled, no point, missing
    joints, non-finite)."""
    try:
        msg = cdr.decode_joint_trajectory(data)
    except cdr.CdrError:
        return None
    if not msg.points:
        return None
    point = msg.points[0]
    positions = _positions_by_name(msg.joint_names, point.positions)
    if positions is None:
        return None
    velocities = (0.0, 0.0, 0.0) if not point.velocities else _positions_by_name(msg.joint_names,
                                                                                  point.velocities)
    if velocities is None:
        return None
    return msg.stamp_ns, point.time_from_start_ns * 1e-9, positions, velocities


_JOINT_COMMAND = cdr.JointTrajectoryEncoder(topics.BASE_FRAME, topics.JOINT_NAMES)
_CONTROLLER_STATE = cdr.ControllerStateEncoder(topics.BASE_FRAME, topics.JOINT_NAMES)


def joint_command_cdr(stamp_ns: int, positions: Vec3, velocities: Vec3, period_s: float) -> bytes:
    """CDR of the JointTrajectory of one control period (see joint_command)."""
    return _JOINT_COMMAND.encode(stamp_ns, positions, velocities, round(period_s * 1e9))


def fill_controller_state(msg: ControllerState, state: controller_core.ControllerState) -> ControllerState:
    """Fill a typed pkm_interfaces/ControllerState (new or reused) with the core's state; the typed
    twin of controller_state_cdr (the machine publishes the bytes; benchmarks compare the two)."""
    msg.header.stamp = ns_to_time(state.stamp_ns)
    msg.header.frame_id = topics.BASE_FRAME
    msg.joint_names = list(topics.JOINT_NAMES)
    msg.reference_positions = list(state.reference_joints)
    msg.reference_velocities = list(state.joint_velocities)
    msg.feedback_positions = list(state.feedback_joints)
    msg.error_positions = list(state.error_joints)
    msg.reference_tool, msg.feedback_tool = list(state.reference_tool), list(state.feedback_tool)
    msg.error_tool, msg.goal_tool = list(state.error_tool), list(state.goal_tool)
    msg.mode, msg.status, msg.reason = int(state.mode), int(state.status), state.reason
    msg.refused_index = int(state.refused_index)
    msg.last_command_stamp = ns_to_time(state.last_command_stamp_ns)
    msg.arrived = bool(state.arrived)
    return msg


def controller_state_cdr(state: controller_core.ControllerState) -> bytes:
    """CDR of a ControllerState message of the core's state."""
    return _CONTROLLER_STATE.encode(
        state.stamp_ns, reference_positions=state.reference_joints,
        reference_velocities=state.joint_velocities, feedback_positions=state.feedback_joints,
        error_positions=state.error_joints, reference_tool=state.reference_tool,
        feedback_tool=state.feedback_tool, error_tool=state.error_tool, goal_tool=state.goal_tool,
        mode=int(state.mode), status=int(state.status), reason=state.reason,
        last_command_stamp_ns=state.last_command_stamp_ns, arrived=state.arrived,
        refused_index=state.refused_index)


class JointStateEncoder:
    """CDR of the plant's JointState (names rho1..rho3; m, m/s, N)."""

    def __init__(self) -> None:
        self._encoder = cdr.JointStateEncoder("", topics.JOINT_NAMES)

    def encode(self, stamp_ns: int, positions: Sequence[float], velocities: Sequence[float],
               efforts: Sequence[float]) -> bytes:
        return self._encoder.encode(stamp_ns, positions, velocities, efforts)


class ToolPoseEncoder:
    """CDR of the measured tool pose as PoseStamped (see pose_stamped)."""

    def __init__(self, psi: float) -> None:
        self._encoder = cdr.PoseStampedEncoder(topics.BASE_FRAME)
        self._axis = (math.cos(psi), math.sin(psi))

    def encode(self, stamp_ns: int, pose: Vec3) -> bytes:
        x, y, beta = pose
        s = math.sin(0.5 * beta)
        return self._encoder.encode(stamp_ns, (float(x), float(y), 0.0),
                                    (self._axis[0] * s, self._axis[1] * s, 0.0, math.cos(0.5 * beta)))


_NAN_MARGINS = dict.fromkeys(("lambda_1", "lambda_2", "det_a", "serial_1", "serial_2", "m_a", "m_b"),
                             math.nan)


class MarginsEncoder:
    """CDR of the watchdog's SingularityMargins of one source, with the thresholds in force."""

    def __init__(self, source: str, thresholds: Thresholds, watchdog: WatchdogConfig) -> None:
        self._encoder = cdr.SingularityMarginsEncoder(topics.BASE_FRAME, source)
        self._limits = dict(
            lambda_min=float(thresholds.lambda_min), lambda_max=float(thresholds.lambda_max),
            leg3_min=float(thresholds.leg3_min),
            decelerate_threshold=float(watchdog.decelerate_threshold),
            halt_threshold=float(watchdog.halt_threshold),
            leaving_multiplier=float(watchdog.leaving_multiplier))

    def encode(self, report: MarginReport) -> bytes:
        """CDR of one of the watchdog's reports."""
        m = report.margins
        values = _NAN_MARGINS if m is None else dict(
            lambda_1=m.lambda_1, lambda_2=m.lambda_2, det_a=m.det_a, serial_1=m.serial_1,
            serial_2=m.serial_2, m_a=m.m_a, m_b=m.m_b)
        pose = report.pose or (math.nan, math.nan, math.nan)
        return self._encoder.encode(
            report.stamp_ns, x=float(pose[0]), y=float(pose[1]), beta=float(pose[2]),
            margin=float(report.margin), binding=report.binding, velocity_scale=float(report.velocity_scale),
            status=int(report.status), reason=report.reason, **values, **self._limits)


# --- the 3D scene -----------------------------------------------------------------------------

_IDENTITY = (0.0, 0.0, 0.0, 1.0)
_MARKER_ADD = 0  # visualization_msgs/Marker ADD


def scene_marker_data(spec: scene.MarkerSpec) -> cdr.MarkerData:
    """The visualization_msgs/Marker fields of a scene.MarkerSpec: ADD, identity orientation,
    lifetime 0 = until replaced (every message carries the whole scene, so a marker is always
    replaced)."""
    return cdr.MarkerData(spec.namespace, int(spec.marker_id), int(spec.kind), _MARKER_ADD, spec.position,
                          _IDENTITY, spec.scale, spec.color, spec.points, spec.colors, spec.text)


def scene_marker_array_cdr(specs: Sequence[scene.MarkerSpec], stamp_ns: int,
                           frame_id: str = topics.BASE_FRAME) -> bytes:
    """CDR of the visualization_msgs/MarkerArray of scene markers, all in frame_id (pkm_base), one
    stamp (ns since the epoch)."""
    return cdr.encode_marker_array(stamp_ns, frame_id, [scene_marker_data(spec) for spec in specs])


def tool_transform(pose: cdr.PoseStampedData, child_frame_id: str = topics.TOOL_FRAME) -> TransformStamped:
    """geometry_msgs/TransformStamped pkm_base -> tool of a measured tool pose: the pose's stamp,
    frame, position (m) and quaternion, unchanged (so the transform is /pkm/tool_pose exactly)."""
    msg = TransformStamped()
    msg.header.stamp = ns_to_time(pose.stamp_ns)
    msg.header.frame_id = pose.frame_id
    msg.child_frame_id = child_frame_id
    t = msg.transform.translation
    t.x, t.y, t.z = (float(v) for v in pose.position)
    q = msg.transform.rotation
    q.x, q.y, q.z, q.w = (float(v) for v in pose.orientation)
    return msg


def tool_pose_from_cdr(data: bytes, psi: float) -> tuple[cdr.PoseStampedData, Vec3] | None:
    """(the decoded PoseStamped, (x, y, beta) with beta the signed angle about j = (cos psi,
    sin psi, 0), rad) of a /pkm/tool_pose CDR; None when garbled or not finite."""
    try:
        msg = cdr.decode_pose_stamped(data)
    except cdr.CdrError:
        return None
    qx, qy, _qz, qw = msg.orientation
    pose = (float(msg.position[0]), float(msg.position[1]), _beta_of_quaternion(qx, qy, qw, psi))
    if not all(math.isfinite(v) for v in pose):
        return None
    return msg, pose


def margin_from_cdr(data: bytes) -> float | None:
    """The combined margin (dimensionless) of a SingularityMargins CDR; None when garbled."""
    try:
        return float(cdr.decode_singularity_margins(data).margin)
    except cdr.CdrError:
        return None
