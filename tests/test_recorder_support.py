"""Support for the recorder and replay tests (no tests here): deterministic machine messages,
a publisher process, and a rosbags-based bag decoder.

Run as a script it is the test publisher: it publishes every machine message type (the
pkm_interfaces ones, JointTrajectory, JointState, PoseStamped and DiagnosticArray with its byte
`level`) on the machine's topics with their QoS, waits for subscribers first, and writes a JSON
log of what it sent (topic -> list of [index, send time ns]).

    python tests/test_recorder_support.py --rate 1000 --duration 3 --log sent.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]
PUBLISHER_NODE = "bag_test_publisher"

# topic -> (type, divider of the base rate). At a base rate of 1 kHz this is the machine's load:
# the plant publishes at 1 kHz, the controller and the watchdog at 500 Hz, commands slower.
STREAMS: dict[str, tuple[str, int]] = {
    "/pkm_controller/joint_trajectory": ("trajectory_msgs/msg/JointTrajectory", 2),
    "/pkm_controller/controller_state": ("pkm_interfaces/msg/ControllerState", 2),
    "/joint_states": ("sensor_msgs/msg/JointState", 1),
    "/pkm/tool_pose": ("geometry_msgs/msg/PoseStamped", 2),
    "/pkm/margins/commanded": ("pkm_interfaces/msg/SingularityMargins", 2),
    "/pkm/margins/measured": ("pkm_interfaces/msg/SingularityMargins", 2),
    "/pkm/tool_setpoint": ("pkm_interfaces/msg/ToolSetpoint", 20),
    "/pkm/tool_trajectory": ("pkm_interfaces/msg/ToolTrajectory", 100),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", 100),
}


def make_message(topic: str, index: int) -> Any:
    """The index-th message the test publisher sends on a topic (a pure function of both)."""
    from builtin_interfaces.msg import Duration, Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped
    from pkm_interfaces.msg import (
        ControllerState,
        SingularityMargins,
        ToolSetpoint,
        ToolTrajectory,
        ToolWaypoint,
    )
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    u = index * 1e-4
    stamp = Time(sec=1000 + index // 1000, nanosec=(index % 1000) * 1_000_000)
    names = ["rho1", "rho2", "rho3"]
    if topic == "/pkm_controller/joint_trajectory":
        msg = JointTrajectory(joint_names=names)
        msg.header.stamp = stamp
        msg.points = [JointTrajectoryPoint(positions=[u, 2 * u, -u], velocities=[0.1, 0.2, -0.1],
                                           time_from_start=Duration(sec=0, nanosec=1_000_000))]
        return msg
    if topic == "/pkm_controller/controller_state":
        msg = ControllerState(joint_names=names, reference_positions=[u, 2 * u, 3 * u],
                              feedback_positions=[u, 2 * u, 3 * u - 1e-6],
                              error_positions=[0.0, 0.0, 1e-6], mode=ControllerState.MODE_SETPOINT,
                              status=index % 11, reason=f"state {index}", arrived=index % 2 == 0)
        msg.header.stamp = stamp
        msg.header.frame_id = "pkm_base"
        msg.reference_tool = [u, -u, 0.01 * math.sin(u)]
        msg.goal_tool = [0.1, 0.0, 0.0]
        msg.last_command_stamp = stamp
        return msg
    if topic == "/joint_states":
        msg = JointState(name=names, position=[u, 2 * u, 3 * u], velocity=[1.0, 2.0, 3.0],
                         effort=[float(index), 0.0, -1.0])
        msg.header.stamp = stamp
        return msg
    if topic == "/pkm/tool_pose":
        msg = PoseStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = "pkm_base"
        msg.pose.position.x = u
        msg.pose.position.y = -u
        msg.pose.orientation.w = 1.0
        return msg
    if topic.startswith("/pkm/margins/"):
        source = topic.rsplit("/", 1)[1]
        msg = SingularityMargins(source=source, x=u, y=-u, beta=0.0, lambda_1=0.9, lambda_2=1.1,
                                 margin=1.0 - u, binding="lambda_1", lambda_min=1 / 3, lambda_max=3.0,
                                 decelerate_threshold=0.3, halt_threshold=0.1, leaving_multiplier=1.5,
                                 velocity_scale=1.0, status=(index // 500) % 3, reason=f"m{index}")
        msg.header.stamp = stamp
        return msg
    if topic == "/pkm/tool_setpoint":
        msg = ToolSetpoint(x=u, y=2 * u, beta=0.001 * index, feed_rate=0.05)
        msg.header.stamp = stamp
        msg.header.frame_id = "pkm_base"
        return msg
    if topic == "/pkm/tool_trajectory":
        msg = ToolTrajectory(points=[ToolWaypoint(time_from_start=Duration(sec=k), x=k * u, y=0.0,
                                                  beta=0.0, feed_rate=0.0) for k in range(3)])
        msg.header.stamp = stamp
        msg.header.frame_id = "pkm_base"
        return msg
    if topic == "/diagnostics":
        msg = DiagnosticArray()
        msg.header.stamp = stamp
        msg.status = [DiagnosticStatus(level=bytes([index % 4]), name="test: publisher",
                                       message=f"tick {index}", hardware_id="sim",
                                       values=[KeyValue(key="index", value=str(index))])]
        return msg
    raise KeyError(topic)


def to_plain(value: Any) -> Any:
    """A comparable plain form of an rclpy message or a rosbags message (lists, floats, ints)."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        # rosbags' generated classes also carry the constants as fields: ROS constants are
        # upper case, fields lower case (rosidl enforces both).
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not f.name.startswith("__") and not f.name.isupper()}
    if isinstance(value, bytes | bytearray):
        return list(value) if len(value) != 1 else value[0]  # rclpy `byte` fields come as b"\x01"
    if hasattr(value, "tolist"):
        return to_plain(value.tolist())
    if isinstance(value, list | tuple):
        return [to_plain(v) for v in value]
    return value


def rosbags_typestore() -> Any:
    """The Jazzy typestore plus the pkm_interfaces types, registered from their .msg files."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for path in sorted((REPO_ROOT / "src" / "pkm_interfaces" / "msg").glob("*.msg")):
        store.register(get_types_from_msg(path.read_text(), f"pkm_interfaces/msg/{path.stem}"))
    return store


def decode_bag(path: Path) -> dict[str, list[tuple[int, int, Any]]]:
    """topic -> [(log time ns, publish time ns, plain message)] of every message, via rosbags.

    Every message is decoded (AnyReader over the `.mcap` file); a decoding failure raises.
    """
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, int, Any]]] = {}
    with AnyReader([path], default_typestore=rosbags_typestore()) as reader:
        for connection, log_time, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((log_time, 0, to_plain(message)))
    return out


def _publisher_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rate", type=float, default=500.0, help="base rate, Hz")
    parser.add_argument("--duration", type=float, default=3.0, help="s of publishing")
    parser.add_argument("--log", type=Path, required=True)
    parser.add_argument("--wait-subscribers", type=float, default=15.0)
    parser.add_argument("--topics", default="", help="comma-separated subset of STREAMS")
    parser.add_argument("--history-s", type=float, default=2.0,
                        help="publisher history of at least this many seconds of samples (0: the contract's)")
    options = parser.parse_args(argv)

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from pkm_controller import topics
    from pkm_controller.bag.schemas import message_class as get_message
    from pkm_controller.conversions import qos_profile

    rclpy.init()
    node = rclpy.create_node(PUBLISHER_NODE)
    qos_of = {spec.name: spec.qos for spec in topics.MACHINE_TOPICS}
    chosen = {t: STREAMS[t] for t in options.topics.split(",") if t} or STREAMS
    # The machine's QoS (topics.py), except the history depth: a reliable keep-last writer drops
    # samples a stalled reader has not acknowledged once its history wraps, and STREAM_QOS's 200
    # samples (0.2 s at 1 kHz) did not ride out the 0.2-0.4 s stalls of this loaded 2-core host.
    # The recorder is what is under test here, so each writer keeps history_s of samples.
    def publisher_qos(topic: str, divider: int) -> Any:
        profile = qos_profile(qos_of[topic])
        profile.depth = max(profile.depth, int(options.history_s * options.rate / divider))
        return profile

    publishers = {topic: node.create_publisher(get_message(type_name), topic, publisher_qos(topic, divider))
                  for topic, (type_name, divider) in chosen.items()}
    sent: dict[str, list[list[int]]] = {topic: [] for topic in chosen}
    sent["/rosout"] = []
    try:
        deadline = time.monotonic() + options.wait_subscribers
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in publishers.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.5)  # let reliable matching settle on both sides
        print("publishing", flush=True)
        period = 1.0 / options.rate
        total = int(options.duration * options.rate)
        start = time.monotonic()
        for tick in range(total):
            target = start + tick * period
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for topic, (_, divider) in chosen.items():
                if tick % divider == 0:
                    index = tick // divider
                    publishers[topic].publish(make_message(topic, index))
                    sent[topic].append([index, time.time_ns()])
            if tick % 200 == 0:
                node.get_logger().info(f"tick {tick}")
                sent["/rosout"].append([tick, time.time_ns()])
        time.sleep(0.5)  # let the last samples be delivered before the writers go away
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        options.log.write_text(json.dumps(sent))
        node.destroy_node()
        rclpy.try_shutdown()
    print("done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_publisher_main(sys.argv[1:]))
