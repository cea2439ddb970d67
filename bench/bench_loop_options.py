"""The options for the control period, measured side by side (what chose nodes/_realtime.py).

One controller-shaped process per option, each doing the same work per period: read the newest
/joint_states sample (a feeder process publishes it at the rate), step the real ControllerCore,
publish a JointTrajectory and a ControllerState, which two sink processes (a recorder and a
viewer stand-in) subscribe to. Options:
- executor-typed: rclpy SingleThreadedExecutor, a timer, typed messages built each period (the
  design before this benchmark);
- events-typed: the same on rclpy.experimental.EventsExecutor;
- loop-typed: a loop thread on absolute deadlines taking its input itself, typed messages
  preallocated and refilled;
- loop-raw: the loop thread, raw CDR in (pkm_controller.cdr decode) and out (publish bytes): the
  machine's design.
Reported per option: CPU of the process (% of a core), rate held and period error p50/p99/max
from its own period start times, and the share of periods longer than 1.5 x nominal.

Run: `source scripts/env.sh && python bench/bench_loop_options.py [--rate 500] [--seconds 10]`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("ROS_DOMAIN_ID", str(121 + os.getpid() % 25))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
CLK_TCK = os.sysconf("SC_CLK_TCK")
OPTIONS = ("executor-typed", "events-typed", "loop-typed", "loop-raw")
INPUT, OUT_COMMAND, OUT_STATE = "/bench_opt/joint_states", "/bench_opt/command", "/bench_opt/state"


def _qos() -> Any:
    from pkm_controller import conversions, topics

    return conversions.qos_profile(topics.STREAM_QOS)


def _role_feeder(rate: float, seconds: float) -> None:
    """Publish the machine's JointState at `rate` (raw CDR: the feeder must not be the bottleneck)."""
    import rclpy
    from sensor_msgs.msg import JointState

    from pkm_controller import conversions
    from pkm_controller.kinematics import inverse_kinematics
    from pkm_controller.machine import load_machine

    rclpy.init()
    node = rclpy.create_node("bench_opt_feeder")
    pub = node.create_publisher(JointState, INPUT, _qos())
    joints = inverse_kinematics(load_machine(None), 0.0, 0.0, 0.0).joints
    encoder = conversions.JointStateEncoder()
    period = 1.0 / rate
    deadline = time.monotonic()
    end = deadline + seconds
    while time.monotonic() < end:
        deadline += period
        time.sleep(max(0.0, deadline - time.monotonic()))
        pub.publish(encoder.encode(time.time_ns(), joints, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    rclpy.try_shutdown()


def _role_sink(seconds: float) -> None:
    """Take every output sample (raw), as a recorder does."""
    import rclpy
    from pkm_interfaces.msg import ControllerState
    from trajectory_msgs.msg import JointTrajectory

    from pkm_controller.nodes._realtime import TakenByLoop, never_called, take_all

    rclpy.init()
    node = rclpy.create_node(f"bench_opt_sink_{os.getpid()}")
    group = TakenByLoop()
    subs = [node.create_subscription(t, n, never_called, _qos(), raw=True, callback_group=group)
            for t, n in ((JointTrajectory, OUT_COMMAND), (ControllerState, OUT_STATE))]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for sub in subs:
            take_all(sub)
        time.sleep(0.005)
    rclpy.try_shutdown()


def _role_option(option: str, rate: float, seconds: float, out: str) -> None:
    """The controller-shaped process of one option; writes its period start times (s) to `out`."""
    import rclpy
    from pkm_interfaces.msg import ControllerState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pkm_controller import controller_core, conversions, safety, topics, trajectory
    from pkm_controller.machine import load_machine
    from pkm_controller.nodes._realtime import ControlLoop, TakenByLoop, never_called, take_newest

    rclpy.init()
    node = rclpy.create_node("bench_opt_controller")
    period = 1.0 / rate
    config = controller_core.ControllerConfig(period_s=period, require_watchdog=False,
                                              limiter=trajectory.LimiterConfig(period_s=period),
                                              watchdog=safety.WatchdogConfig())
    core = controller_core.ControllerCore(config, load_machine(None), base_frame=topics.BASE_FRAME)
    command_pub = node.create_publisher(JointTrajectory, OUT_COMMAND, _qos())
    state_pub = node.create_publisher(ControllerState, OUT_STATE, _qos())
    times: list[float] = []
    latest: dict[str, Any] = {}

    def step_typed(now_ns: int, feedback: Any, prealloc: dict[str, Any] | None) -> None:
        outputs = core.update(now_ns, controller_core.ControllerInputs(feedback=feedback))
        state = outputs.state
        if state is None:
            return
        stamp = conversions.ns_to_time(now_ns)
        if prealloc is None:
            command_pub.publish(conversions.joint_command(stamp, state.reference_joints,
                                                          state.joint_velocities, period))
            state_pub.publish(conversions.fill_controller_state(ControllerState(), state))
        else:
            command = prealloc["command"]
            command.header.stamp = stamp
            command.points[0].positions = list(state.reference_joints)
            command.points[0].velocities = list(state.joint_velocities)
            command_pub.publish(command)
            state_pub.publish(conversions.fill_controller_state(prealloc["state"], state))

    def feedback_of(msg: Any) -> Any:
        positions = conversions.joint_positions(msg)
        return controller_core.Feedback(conversions.time_to_ns(msg.header.stamp), positions)

    if option in ("executor-typed", "events-typed"):
        node.create_subscription(JointState, INPUT, lambda msg: latest.__setitem__("js", msg), _qos())

        def on_timer() -> None:
            now_ns = time.time_ns()
            times.append(now_ns * 1e-9)
            msg = latest.pop("js", None)
            step_typed(now_ns, feedback_of(msg) if msg is not None else None, None)

        node.create_timer(period, on_timer)
        executor = SingleThreadedExecutor() if option == "executor-typed" else EventsExecutor()
        executor.add_node(node)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
    else:
        group = TakenByLoop()
        raw = option == "loop-raw"
        sub = node.create_subscription(JointState, INPUT, never_called, _qos(), raw=raw, callback_group=group)
        prealloc = {"command": conversions.joint_command(conversions.ns_to_time(0), (0.0,) * 3, (0.0,) * 3,
                                                         period), "state": ControllerState()}

        def step(now_ns: int) -> None:
            times.append(now_ns * 1e-9)
            if raw:
                data = take_newest(sub)
                feedback = conversions.feedback_from_cdr(data) if data is not None else None
                outputs = core.update(now_ns, controller_core.ControllerInputs(feedback=feedback))
                if outputs.state is not None:
                    s = outputs.state
                    command_pub.publish(conversions.joint_command_cdr(s.stamp_ns, s.reference_joints,
                                                                      s.joint_velocities, period))
                    state_pub.publish(conversions.controller_state_cdr(s))
            else:
                with sub.handle:
                    msg = None
                    while (taken := sub.handle.take_message(sub.msg_type, False)) is not None:
                        msg = taken[0]
                step_typed(now_ns, feedback_of(msg) if msg is not None else None, prealloc)

        loop = ControlLoop(period, [step], name="bench", logger=node.get_logger())
        loop.start()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        loop.stop()
    Path(out).write_text(json.dumps(times))
    threading.Thread(target=rclpy.try_shutdown, daemon=True).start()
    time.sleep(0.5)


def _spawn(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, __file__, "--role", *args])


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def measure(option: str, rate: float, seconds: float) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "times.json")
        helpers = [_spawn("feeder", str(rate), str(seconds + 6)), _spawn("sink", str(seconds + 6)),
                   _spawn("sink", str(seconds + 6))]
        proc = _spawn("option", option, str(rate), str(seconds + 3), out)
        time.sleep(3.0)  # discovery and start-up
        cpu0, t0 = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(seconds - 1.0)
        cpu = 100.0 * (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - t0)
        proc.wait(seconds + 30)
        for helper in helpers:
            helper.wait(30)
        stamps = np.array(json.loads(Path(out).read_text()))
    stamps = stamps[stamps > stamps[0] + 3.0]
    dt = np.diff(stamps)
    err = np.abs(dt - 1.0 / rate) * 1e3
    return {"cpu_percent": cpu, "rate_hz": float(len(dt) / (stamps[-1] - stamps[0])),
            "p50_ms": float(np.percentile(err, 50)), "p99_ms": float(np.percentile(err, 99)),
            "max_ms": float(err.max()), "long_percent": float(100 * np.mean(dt > 1.5 / rate))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, nargs="+", default=[500.0, 1000.0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--options", nargs="+", default=list(OPTIONS), choices=OPTIONS)
    parser.add_argument("--json", default="")
    parser.add_argument("--role", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        role, *rest = args.role
        if role == "feeder":
            _role_feeder(float(rest[0]), float(rest[1]))
        elif role == "sink":
            _role_sink(float(rest[0]))
        elif role == "option":
            _role_option(rest[0], float(rest[1]), float(rest[2]), rest[3])
        return 0
    load = os.getloadavg()
    print(f"load average at start {load[0]:.2f}")
    results: dict[str, Any] = {}
    print(f"{'option':16s} {'rate':>6s} {'CPU %':>7s} {'held Hz':>9s} {'p50 ms':>7s} {'p99 ms':>7s} "
          f"{'max ms':>7s} {'>1.5x %':>8s}")
    for rate in args.rate:
        for option in args.options:
            r = measure(option, rate, args.seconds)
            results[f"{option}_{rate:g}"] = r
            print(f"{option:16s} {rate:6g} {r['cpu_percent']:7.1f} {r['rate_hz']:9.1f} {r['p50_ms']:7.3f} "
                  f"{r['p99_ms']:7.3f} {r['max_ms']:7.2f} {r['long_percent']:8.3f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
