"""Where one control period's time goes, per node: each step of the loop timed on its own.

In-process (CPU time per call, best of 5 repeats of N calls), on the machine's real code:
- controller: take (decode) a JointState and a SingularityMargins, ControllerCore.update while a
  move runs, encode JointTrajectory + ControllerState;
- watchdog: decode a JointState and a ControllerState, WatchdogCore.on_measured + on_commanded,
  encode two SingularityMargins;
- plant: decode a JointTrajectory, CommandScheduler.push + update (two 1 kHz sub-steps at 500 Hz),
  encode JointState + PoseStamped;
- for comparison, the typed rclpy path these replaced: build + serialize a typed message.
Then rclpy publish of the same bytes with 0, 1 and 4 matched subscribers in other processes
(median wall time per call at 500 Hz): the part of a period spent in the middleware.

Run: `source scripts/env.sh && python bench/bench_period.py [--json out.json]`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 20))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def per_call_us(fn: Callable[[], object], n: int = 2000, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        best = min(best, (time.process_time() - t0) / n)
    return best * 1e6


def core_costs() -> dict[str, float]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from pkm_interfaces.msg import ControllerState
    from rclpy.serialization import serialize_message

    from pkm_controller import controller_core, conversions
    from sim_machine import T0_NS, SimulatedMachine, setpoint  # the cores wired as the nodes wire them

    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(setpoint(0.3, 0.2, 0.3, feed=0.05))
    machine.run(0.5)  # moving: the limiter, the checks and the monitor all work
    state = machine.states[-1]
    joint_state = conversions.JointStateEncoder().encode(state.stamp_ns, state.feedback_joints,
                                                         (0.0,) * 3, (0.0,) * 3)
    report = machine.reports[-1]
    margins_bytes = conversions.MarginsEncoder("commanded", machine.geometry.thresholds,
                                               machine.watchdog.config).encode(report)
    state_bytes = conversions.controller_state_cdr(state)
    command_bytes = conversions.joint_command_cdr(state.stamp_ns, state.reference_joints,
                                                  state.joint_velocities, 0.002)
    core, watchdog, scheduler = machine.controller, machine.watchdog, machine.scheduler
    clock = {"now": machine.now_ns}

    def controller_update() -> None:
        clock["now"] += 2_000_000
        core.update(clock["now"], controller_core.ControllerInputs(
            feedback=controller_core.Feedback(clock["now"], state.feedback_joints),
            watchdog=controller_core.WatchdogVerdict(0, 1.0, "ok")))

    def watchdog_update() -> None:
        clock["now"] += 2_000_000
        watchdog.on_measured(clock["now"], clock["now"], state.feedback_joints)
        watchdog.on_commanded(clock["now"], clock["now"], state.reference_tool, state.goal_tool)

    def plant_update() -> None:
        clock["now"] += 2_000_000
        t = (clock["now"] - T0_NS) * 1e-9
        scheduler.push(t, state.reference_joints, state.joint_velocities)
        scheduler.update(t)

    margins_encoder = conversions.MarginsEncoder("measured", machine.geometry.thresholds,
                                                 machine.watchdog.config)
    pose_encoder = conversions.ToolPoseEncoder(machine.geometry.psi)
    joint_encoder = conversions.JointStateEncoder()
    typed_state = ControllerState()
    return {
        "controller: decode JointState + margins": per_call_us(
            lambda: (conversions.feedback_from_cdr(joint_state),
                     conversions.watchdog_verdict_from_cdr(margins_bytes))),
        "controller: ControllerCore.update (moving)": per_call_us(controller_update),
        "controller: encode JointTrajectory + ControllerState": per_call_us(
            lambda: (conversions.joint_command_cdr(state.stamp_ns, state.reference_joints,
                                                   state.joint_velocities, 0.002),
                     conversions.controller_state_cdr(state))),
        "watchdog: decode JointState + ControllerState": per_call_us(
            lambda: (conversions.feedback_from_cdr(joint_state),
                     conversions.commanded_pose_from_cdr(state_bytes))),
        "watchdog: WatchdogCore measured + commanded": per_call_us(watchdog_update),
        "watchdog: encode 2 SingularityMargins": per_call_us(
            lambda: (margins_encoder.encode(report), margins_encoder.encode(report))),
        "plant: decode JointTrajectory": per_call_us(
            lambda: conversions.joint_command_from_cdr(command_bytes)),
        "plant: CommandScheduler push + update (2 sub-steps)": per_call_us(plant_update),
        "plant: encode JointState + PoseStamped": per_call_us(
            lambda: (joint_encoder.encode(state.stamp_ns, state.feedback_joints, (0.0,) * 3, (0.0,) * 3),
                     pose_encoder.encode(state.stamp_ns, state.feedback_tool))),
        "typed (before): build + serialize ControllerState": per_call_us(
            lambda: serialize_message(conversions.fill_controller_state(typed_state, state))),
        "typed (before): build + serialize PoseStamped": per_call_us(
            lambda: serialize_message(conversions.pose_stamped(state.feedback_tool, machine.geometry.psi,
                                                               conversions.ns_to_time(state.stamp_ns)))),
        "reference: rclpy clock now()": per_call_us(_clock_now()),
    }


def _clock_now() -> Callable[[], object]:
    import rclpy

    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node("bench_period_clock")
    return lambda: node.get_clock().now()


def _role_sink(seconds: float) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    from pkm_controller import conversions, topics
    from pkm_controller.nodes._realtime import TakenByLoop, never_called, take_all

    rclpy.init()
    node = rclpy.create_node(f"bench_period_sink_{os.getpid()}")
    sub = node.create_subscription(JointState, "/bench_period", never_called,
                                   conversions.qos_profile(topics.STREAM_QOS), raw=True,
                                   callback_group=TakenByLoop())
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        take_all(sub)
        time.sleep(0.005)
    rclpy.try_shutdown()


def publish_costs() -> dict[str, float]:
    import rclpy
    from sensor_msgs.msg import JointState

    from pkm_controller import conversions, topics

    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node("bench_period_pub")
    pub = node.create_publisher(JointState, "/bench_period", conversions.qos_profile(topics.STREAM_QOS))
    data = conversions.JointStateEncoder().encode(time.time_ns(), (1.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    results: dict[str, float] = {}
    sinks: list[subprocess.Popen[bytes]] = []
    for count in (0, 1, 4):
        while len(sinks) < count:
            sinks.append(subprocess.Popen([sys.executable, __file__, "--role", "sink", "60"]))
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() < count and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        samples = []
        next_t = time.monotonic()
        for _ in range(2500):
            t0 = time.perf_counter()
            pub.publish(data)
            samples.append(time.perf_counter() - t0)
            next_t += 0.002
            time.sleep(max(0.0, next_t - time.monotonic()))
        samples.sort()
        results[f"publish bytes, {count} subscriber(s): median"] = samples[len(samples) // 2] * 1e6
        results[f"publish bytes, {count} subscriber(s): p90"] = samples[int(len(samples) * 0.9)] * 1e6
    for sink in sinks:
        sink.kill()  # by PID; the sinks hold nothing worth a clean shutdown
        sink.wait(10)
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="")
    parser.add_argument("--role", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        _role_sink(float(args.role[1]))
        return 0
    print(f"load average at start {os.getloadavg()[0]:.2f}")
    results = core_costs()
    results.update(publish_costs())
    for name, us in results.items():
        print(f"{name:58s} {us:9.1f} us")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
