"""3D scene node (pkm_scene): the machine as ROS topics a 3D viewer (Foxglove, RViz) shows and the
recorder records.

The drawing is in scene.SceneModel (ROS-free). This node is a viewer's shell, off the control
path: normal scheduling, no loop thread, nothing the machine waits for. Its inputs are raw
subscriptions that the executor never runs (`_realtime.TakenByLoop`) with a short queue
(conversions.CONTROL_INPUT_QOS): at each publish period (publish_rate_hz, 20 Hz) a timer takes
only the newest /joint_states, /pkm/tool_pose and /pkm/margins/measured (older samples are
dropped by DDS, never deserialised), so the 500 Hz streams cost it nothing per sample. Outputs:
- /pkm/scene (visualization_msgs/MarkerArray, pkm_base): base frame, workspace square, rails,
  sliders, the two PPa parallelograms, the PUU leg, axis j, the tool's z axis, the tool centre
  point coloured by the margin band, a label;
- /pkm/tool_transform (geometry_msgs/TransformStamped pkm_base -> tool): the newest measured tool
  pose as it is on /pkm/tool_pose (same stamp, position and quaternion);
- /pkm/scene/path (visualization_msgs/MarkerArray) at path_rate_hz (2 Hz; a topic of its own so
  that the up to path_max_points points are not rebuilt 20 times a second): the path travelled,
  bounded (path_max_points) and decimated (path_min_spacing_m), each point coloured by its band.
Diagnostics: "pkm_scene: scene" (WARN while no joint states arrive).
"""

from __future__ import annotations

import time
from typing import Any

from geometry_msgs.msg import PoseStamped, TransformStamped
from pkm_interfaces.msg import SingularityMargins
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from pkm_controller import conversions, diagnostics, parameters, scene, topics
from pkm_controller.nodes._realtime import TakenByLoop, never_called, take_newest
from pkm_controller.nodes._runner import PkmNode, declare_parameters, run_node

INPUT_SILENCE_WARN_S = 1.0
"""Joint states silent for longer than this (s): the scene is stale (WARN on diagnostics)."""


class SceneNode(PkmNode):
    """Thin: take the newest inputs, update the scene model, publish. Parameters: parameters.SCENE."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.SCENE_NODE, **kwargs)
        declared = declare_parameters(self, parameters.SCENE)  # nothing settable while running
        value = declared.values
        self.geometry = declared.machine
        self.model = scene.SceneModel(self.geometry, scene.SceneConfig(
            path_max_points=value["path_max_points"], path_min_spacing_m=value["path_min_spacing_m"]))
        self.publish_rate_hz: float = value["publish_rate_hz"]
        newest_only = conversions.qos_profile(conversions.CONTROL_INPUT_QOS)
        inputs = TakenByLoop()
        self.joint_sub = self.create_subscription(JointState, topics.JOINT_STATES.name, never_called,
                                                  newest_only, raw=True, callback_group=inputs)
        self.pose_sub = self.create_subscription(PoseStamped, topics.TOOL_POSE.name, never_called,
                                                 newest_only, raw=True, callback_group=inputs)
        self.margins_sub = self.create_subscription(
            SingularityMargins, topics.MARGINS_MEASURED.name, never_called, newest_only, raw=True,
            callback_group=inputs)
        self.scene_pub = self.create_publisher(MarkerArray, topics.SCENE.name,
                                               conversions.qos_profile(topics.SCENE.qos))
        self.path_pub = self.create_publisher(MarkerArray, topics.SCENE_PATH.name,
                                              conversions.qos_profile(topics.SCENE_PATH.qos))
        self.transform_pub = self.create_publisher(TransformStamped, topics.TOOL_TRANSFORM.name,
                                                   conversions.qos_profile(topics.TOOL_TRANSFORM.qos))
        self.published = 0
        self.last_joints_s: float | None = None
        self.last_pose_s: float | None = None
        self.create_timer(1.0 / self.publish_rate_hz, self._publish_scene)
        self.create_timer(1.0 / value["path_rate_hz"], self._publish_path)
        self.updater = diagnostics.Updater(self, hardware_id=f"pkm/{self.geometry.name}")
        self.updater.add("scene", self._diag_scene)
        self.get_logger().info(f"scene of {self.geometry.name} at {self.publish_rate_hz:g} Hz on "
                               f"{topics.SCENE.name}, path on {topics.SCENE_PATH.name}")

    def _publish_scene(self) -> None:
        now = time.monotonic()
        joints = None
        data = take_newest(self.joint_sub)
        if data is not None:
            joints = conversions.feedback_from_cdr(data).positions  # None: lost feedback
            if joints is not None:
                self.last_joints_s = now
        pose_sample = None
        data = take_newest(self.pose_sub)
        if data is not None:
            pose_sample = conversions.tool_pose_from_cdr(data, self.geometry.psi)
            if pose_sample is not None:
                self.last_pose_s = now
        data = take_newest(self.margins_sub)
        margin = conversions.margin_from_cdr(data) if data is not None else None
        self.model.update(now, joints, pose_sample[1] if pose_sample else None, margin)
        stamp_ns = self.get_clock().now().nanoseconds
        self.scene_pub.publish(conversions.scene_marker_array_cdr(self.model.markers(), stamp_ns))
        if pose_sample is not None:
            self.transform_pub.publish(conversions.tool_transform(pose_sample[0]))
        self.published += 1

    def _publish_path(self) -> None:
        # Sent even when unchanged: a viewer that connects later (volatile QoS) gets it within a period.
        stamp_ns = self.get_clock().now().nanoseconds
        self.path_pub.publish(conversions.scene_marker_array_cdr((self.model.path_marker(),), stamp_ns))

    def _diag_scene(self, status: diagnostics.StatusBuilder) -> None:
        now = time.monotonic()
        status.summary(diagnostics.OK, f"publishing at {self.publish_rate_hz:g} Hz")
        if self.last_joints_s is None or now - self.last_joints_s > INPUT_SILENCE_WARN_S:
            status.merge_summary(diagnostics.WARN,
                                 f"no valid joint states for over {INPUT_SILENCE_WARN_S:g} s: the scene "
                                 "shows the last known pose (is pkm_plant running, is its feedback lost?)")
        status.add("scenes published [-]", self.published)
        status.add("path points [-]", len(self.model.path))
        status.add("margin band", self.model.band.value)
        for what, last in (("joint_states", self.last_joints_s), ("tool_pose", self.last_pose_s)):
            status.add(f"{what} age [s]", "never" if last is None else round(now - last, 3))


def main(args: list[str] | None = None) -> None:
    run_node(SceneNode, args)


if __name__ == "__main__":
    main()
