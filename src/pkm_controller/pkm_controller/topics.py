"""Names, types and QoS of every topic and service of the machine, in one place.

Pure data (no rclpy import): nodes turn a `QosSpec` into an rclpy QoSProfile in `conversions`.
Each QoS choice carries its reason. Stream depths are sized so that a recorder or a subscriber
that is briefly descheduled on a 2-core machine loses nothing at the control rate (a depth of 10
lost up to 2 % of a 1 kHz stream, measured on this project's 2-core machine).
"""

from __future__ import annotations

from dataclasses import dataclass

from pkm_controller.kinematics import JOINT_NAMES as JOINT_NAMES  # the joint names on every topic

BASE_FRAME = "pkm_base"
"""Frame of tool setpoints and poses: origin at the isotropic point S, x = e1, y = e2, z = e3."""
TOOL_FRAME = "tool"
"""Frame of the tool body: origin at the tool centre point P, turned by beta about j
(`/pkm/tool_transform`, pkm_base -> tool)."""


@dataclass(frozen=True)
class QosSpec:
    reliable: bool
    depth: int
    transient_local: bool
    reason: str


# Commands must not be dropped, and a late joiner must not act on an old one: reliable, volatile.
# Depth 10 000, on the clients' writers as on the readers: a reliable writer forgets what a slow
# reader has not acknowledged once its history is full, and with depth 100 a burst of 10 000
# setpoints reached the recorder as 7 577 and 8 740 (issue 9); a streamed setpoint source at
# 100 Hz survives a 100 s stall. Memory is taken per sample held, not per slot.
COMMAND_QOS = QosSpec(True, 10000, False, "commands: none may be lost, none replayed to late joiners")
# High-rate streams (500 Hz to 1 kHz): reliable so that the recorder gets every sample. A reliable
# writer drops what a stalled reader has not acknowledged once its history is full; stalls of
# 0.2-0.4 s were measured on a loaded 2-core machine, so keep 1 s of history at 1 kHz. (3 s was
# tried after a CI run's recorder, starved for longer, lost 420 of 12 000 samples of a 1 kHz
# stream: the next CI run failed 11 tests whose commands were never seen answered within 10 s,
# which passed again with 1 s. Likely cause, not isolated: a Python client that follows several
# streams and falls behind works up to the history's length in the past.)
STREAM_QOS = QosSpec(True, 1000, False, "control-rate stream: recorded losslessly, 1 s of slack")
# A node's state at a modest rate and on every change (PlantState, 10 Hz): reliable, volatile;
# depth 10 keeps a second of it for the recorder.
STATE_QOS = QosSpec(True, 10, False, "a node's state at ~10 Hz and on change: reliable, 1 s of history")
# Subscribers of /diagnostics: reliable (compatible with every publisher), depth 10 so that the
# arrays of several nodes arriving together are all taken.
DIAGNOSTICS_QOS = QosSpec(True, 10, False, "diagnostics at ~1 Hz from every node: keep each node's array")
# diagnostic_updater's publisher (Jazzy, Python and C++ alike: create_publisher(DiagnosticArray,
# '/diagnostics', 1)): keep last 1, reliable, volatile. diagnostic_aggregator publishes
# /diagnostics_agg and /diagnostics_toplevel_state with the same depth-1 QoS.
DIAGNOSTIC_UPDATER_QOS = QosSpec(True, 1, False,
                                 "diagnostic_updater's publisher: keep last 1, reliable, volatile")
# rclpy's /rosout publisher is reliable + transient local (depth 1000); a volatile reliable
# subscriber is compatible with it.
ROSOUT_QOS = QosSpec(True, 1000, False, "compatible with rclpy's transient-local /rosout")
# The 3D scene (20 Hz machine, 2 Hz path): reliable so that the recorder gets every scene, depth 30
# = over 1 s of the faster stream (the stalls above); volatile, because every message is the whole
# scene, so a late viewer has it within one period (and a transient-local writer would replay old
# scenes to the recorder).
SCENE_QOS = QosSpec(True, 30, False, "viewer stream at 2-30 Hz: recorded losslessly, 1 s of slack")


@dataclass(frozen=True)
class TopicSpec:
    name: str
    type: str  # "pkg/msg/Type"
    qos: QosSpec
    description: str


TOOL_SETPOINT = TopicSpec("/pkm/tool_setpoint", "pkm_interfaces/msg/ToolSetpoint", COMMAND_QOS,
                          "Cartesian tool setpoint (input)")
TOOL_TRAJECTORY = TopicSpec("/pkm/tool_trajectory", "pkm_interfaces/msg/ToolTrajectory", COMMAND_QOS,
                            "streamed tool trajectory of timed waypoints (input)")
JOINT_COMMANDS = TopicSpec("/pkm_controller/joint_trajectory", "trajectory_msgs/msg/JointTrajectory",
                           STREAM_QOS, "joint commands: one point (positions, velocities) per control period")
CONTROLLER_STATE = TopicSpec("/pkm_controller/controller_state", "pkm_interfaces/msg/ControllerState",
                             STREAM_QOS, "reference, feedback, error, mode and status of the IK controller")
PLANT_STATE = TopicSpec("/pkm_plant/state", "pkm_interfaces/msg/PlantState", STATE_QOS,
                        "the plant's state (ok, stopping, fault and why), its controller, foreign publishers")
JOINT_STATES = TopicSpec("/joint_states", "sensor_msgs/msg/JointState", STREAM_QOS,
                         "measured joint positions (m), velocities (m/s), efforts (N)")
TOOL_POSE = TopicSpec("/pkm/tool_pose", "geometry_msgs/msg/PoseStamped", STREAM_QOS,
                      "measured tool pose by direct kinematics")
MARGINS_COMMANDED = TopicSpec("/pkm/margins/commanded", "pkm_interfaces/msg/SingularityMargins",
                              STREAM_QOS, "watchdog margins on the commanded pose")
MARGINS_MEASURED = TopicSpec("/pkm/margins/measured", "pkm_interfaces/msg/SingularityMargins",
                             STREAM_QOS, "watchdog margins on the measured pose")
DIAGNOSTICS = TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS,
                        "diagnostics of every node at ~1 Hz")
DIAGNOSTICS_AGG = TopicSpec("/diagnostics_agg", "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTIC_UPDATER_QOS,
                           "diagnostics grouped by the aggregator's analyzers, full paths (/PKM/...), 1 Hz")
DIAGNOSTICS_TOPLEVEL = TopicSpec("/diagnostics_toplevel_state", "diagnostic_msgs/msg/DiagnosticStatus",
                                 DIAGNOSTIC_UPDATER_QOS, "the worst level of /diagnostics_agg, 1 Hz")
ROSOUT = TopicSpec("/rosout", "rcl_interfaces/msg/Log", ROSOUT_QOS, "log messages of every node")
SCENE = TopicSpec("/pkm/scene", "visualization_msgs/msg/MarkerArray", SCENE_QOS,
                  "3D scene of the machine in pkm_base: legs, tool, axis j, base frame, workspace square")
SCENE_PATH = TopicSpec("/pkm/scene/path", "visualization_msgs/msg/MarkerArray", SCENE_QOS,
                       "3D scene: the path travelled, coloured by the measured combined margin")
TOOL_TRANSFORM = TopicSpec("/pkm/tool_transform", "geometry_msgs/msg/TransformStamped", SCENE_QOS,
                           "transform pkm_base -> tool of the measured tool pose (for 3D viewers)")

MACHINE_TOPICS: tuple[TopicSpec, ...] = (
    TOOL_SETPOINT, TOOL_TRAJECTORY, JOINT_COMMANDS, CONTROLLER_STATE, PLANT_STATE, JOINT_STATES, TOOL_POSE,
    MARGINS_COMMANDED, MARGINS_MEASURED, DIAGNOSTICS, DIAGNOSTICS_AGG, DIAGNOSTICS_TOPLEVEL, ROSOUT,
    SCENE, SCENE_PATH, TOOL_TRANSFORM,
)
"""Every topic of the machine; the recorder records all of them."""

COMMAND_TOPICS: tuple[TopicSpec, ...] = (TOOL_SETPOINT, TOOL_TRAJECTORY)
"""The machine's command inputs: what `./pkm replay` plays onto a live machine by default (they go
through the controller's checks); every other topic there needs --onto-live-machine."""

# Services: the standard types (std_srvs), as ros2_control and most drivers use, so that
# `ros2 service call` works with no custom type. A halt latches until resume (or reset_faults).
CONTROLLER_ENABLE = ("/pkm_controller/enable", "std_srvs/srv/SetBool")
CONTROLLER_HALT = ("/pkm_controller/halt", "std_srvs/srv/Trigger")
CONTROLLER_INTERRUPT = ("/pkm_controller/interrupt", "std_srvs/srv/Trigger")
"""A halt whose reason is "interrupted by the client (Ctrl-C)": `./pkm move` and `./pkm run` call
it on SIGINT or SIGTERM (Trigger carries no reason, hence a service of its own)."""
CONTROLLER_RESUME = ("/pkm_controller/resume", "std_srvs/srv/Trigger")
CONTROLLER_RESET_FAULTS = ("/pkm_controller/reset_faults", "std_srvs/srv/Trigger")
PLANT_RESET_FAULTS = ("/pkm_plant/reset_faults", "std_srvs/srv/Trigger")

# Node names.
CONTROLLER_NODE = "pkm_controller"
WATCHDOG_NODE = "pkm_watchdog"
PLANT_NODE = "pkm_plant"
RECORDER_NODE = "pkm_recorder"
AGGREGATOR_NODE = "pkm_diagnostic_aggregator"
SCENE_NODE = "pkm_scene"
VIEWER_NODE = "pkm_foxglove"
"""The live view (nodes/foxglove_node.py): a Foxglove WebSocket server forwarding the topics."""

CONTROLLER_COMMAND_STATUS = f"{CONTROLLER_NODE}: command"
"""The controller's diagnostic status of its command intake. Its `COMMAND_SUBSCRIBERS_KEY`
values are the subscribers of each command topic in the controller's view of the graph (which
includes the recorder long before a new client's view does): a client waits until it has matched
that many before it publishes, so that the bag gets its first command too."""
COMMAND_SUBSCRIBERS_KEY = "subscribers of {topic} [-]"
CONTROLLER_LOOP_STATUS = f"{CONTROLLER_NODE}: control loop"
"""The controller's diagnostic status of its loop (periods, skipped periods, step times)."""
MAX_STEP_CPU_KEY = "max step CPU [s]"
"""Its key of the most CPU time one control period's step used since the start (s, the loop
thread's own CPU time): what the step did, not how long the host kept it from the core."""
