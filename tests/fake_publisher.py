"""A foreign process on the machine's domain (issue 9's intruders), run by tests as its own process:

  python tests/fake_publisher.py diagnostics NAME    fake "pkm_plant: axes" ERROR on /diagnostics
  python tests/fake_publisher.py plant_state NAME    fake PlantState STATE_FAULT on /pkm_plant/state
  python tests/fake_publisher.py joint_commands NAME R1 R2 R3
                                                     joint commands to (R1, R2, R3) m, stamped now

It publishes at 50 Hz until stopped (SIGINT), printing "publishing" once it has started.
"""

from __future__ import annotations

import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from pkm_interfaces.msg import PlantState
from rclpy.executors import ExternalShutdownException
from trajectory_msgs.msg import JointTrajectory

from pkm_controller import conversions, topics


def main(argv: list[str]) -> None:
    kind, name = argv[0], argv[1]
    rclpy.init()
    node = rclpy.create_node(name)
    if kind == "diagnostics":
        pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name,
                                    conversions.qos_profile(topics.DIAGNOSTIC_UPDATER_QOS))

        def make() -> object:
            msg = DiagnosticArray(status=[DiagnosticStatus(
                level=DiagnosticStatus.ERROR, name="pkm_plant: axes",
                message="axis rho1: following error (fake)", hardware_id="pkm/fake")])
            msg.header.stamp = node.get_clock().now().to_msg()
            return msg
    elif kind == "plant_state":
        pub = node.create_publisher(PlantState, topics.PLANT_STATE.name,
                                    conversions.qos_profile(topics.PLANT_STATE.qos))

        def make() -> object:
            msg = PlantState(state=PlantState.STATE_FAULT, fault_code=PlantState.FAULT_FOLLOWING_ERROR,
                             reason="axis rho1: following error (fake)", faulted_axes=["rho1"])
            msg.header.stamp = node.get_clock().now().to_msg()
            return msg
    elif kind == "joint_commands":
        target = [float(v) for v in argv[2:5]]
        pub = node.create_publisher(JointTrajectory, topics.JOINT_COMMANDS.name,
                                    conversions.qos_profile(topics.JOINT_COMMANDS.qos))

        def make() -> object:
            return conversions.joint_command(node.get_clock().now().to_msg(), target, [0.0, 0.0, 0.0], 0.002)
    else:
        raise SystemExit(f"unknown kind {kind!r}")
    def publish() -> None:
        if rclpy.ok():  # not while shutting down
            pub.publish(make())

    node.create_timer(0.02, publish)
    print("publishing", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main(sys.argv[1:])
