"""Benchmark of the machine on ROS 2, each number beside the bare rclpy floor of the same run.

With the whole machine up (controller, watchdog, plant, recorder; one process each, real DDS):
- control rate held and period jitter (from the stamps of /pkm_controller/controller_state),
  at control_rate_hz 500 and 1000;
- latency from a setpoint publish to the receipt of the first joint command that reflects it
  (client -> controller -> client: two process hops), p50/p99;
- CPU per node (utime + stime from /proc/<pid>/stat over the window).
Floor, measured in the same run: an empty rclpy timer at the same rate (in its own process) and a
bare ping-pong between two processes (one-way = round trip / 2).

Run: `source scripts/env.sh && python bench/bench_ros.py [--seconds 8]`. Prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")

os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

# --- the floor: helper processes (this file re-executed with a role) --------------------------------

TIMER_ROLE = "timer"
ECHO_ROLE = "echo"


def _role_timer(rate: float, seconds: float, out: str) -> None:
    """An empty timer callback at `rate`; writes the callback times (s) to `out` (.npy)."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node("bench_empty_timer")
    times: list[float] = []
    node.create_timer(1.0 / rate, lambda: times.append(time.monotonic()))
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    np.save(out, np.array(times))
    node.destroy_node()
    rclpy.try_shutdown()


def _role_echo(seconds: float) -> None:
    """Echo /bench/ping to /bench/pong."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    rclpy.init()
    node = rclpy.create_node("bench_echo")
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Header, "/bench/pong", qos)
    node.create_subscription(Header, "/bench/ping", pub.publish, qos)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()


def _spawn_role(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, __file__, "--role", *args])


# --- statistics ------------------------------------------------------------------------------------

def period_stats(times: np.ndarray, rate: float) -> dict[str, float]:
    """Rate held (Hz) and period error |dt - 1/rate| p50/p99/max (ms)."""
    dt = np.diff(times)
    if dt.size == 0:
        return {"rate_hz": 0.0, "p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    err = np.abs(dt - 1.0 / rate) * 1e3
    return {"rate_hz": float((len(times) - 1) / (times[-1] - times[0])),
            "p50_ms": float(np.percentile(err, 50)), "p99_ms": float(np.percentile(err, 99)),
            "max_ms": float(err.max())}


def cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


# --- measurements ----------------------------------------------------------------------------------

def measure_timer_floor(rate: float, seconds: float) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "times.npy")
        proc = _spawn_role(TIMER_ROLE, str(rate), str(seconds), out)
        proc.wait(seconds + 30)
        return period_stats(np.load(out)[10:], rate)


def measure_ping_pong(seconds: float, rate: float = 500.0) -> dict[str, float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Header

    echo = _spawn_role(ECHO_ROLE, str(seconds + 8))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_ping", context=context)
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    sent: dict[int, float] = {}
    rtts: list[float] = []

    def on_pong(msg: Header) -> None:
        t = sent.pop(int(msg.frame_id), None)
        if t is not None:
            rtts.append(time.monotonic() - t)

    pub = node.create_publisher(Header, "/bench/ping", qos)
    node.create_subscription(Header, "/bench/pong", on_pong, qos)
    deadline = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    time.sleep(1.0)  # let the echo's subscription match too
    seq = 0
    next_send = time.monotonic()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_send:
            seq += 1
            sent[seq] = now
            pub.publish(Header(frame_id=str(seq)))
            next_send += 1.0 / rate
        executor.spin_once(timeout_sec=max(0.0, next_send - time.monotonic()))
    drain = time.monotonic() + 1.0
    while time.monotonic() < drain:
        executor.spin_once(timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    echo.wait(20)
    one_way = np.array(rtts) / 2 * 1e3
    return {"sent": seq, "lost": seq - len(rtts), "p50_ms": float(np.percentile(one_way, 50)),
            "p99_ms": float(np.percentile(one_way, 99))}


def measure_machine(rate: float, seconds: float, moves: int) -> dict[str, object]:
    from pkm_controller.conversions import time_to_ns
    from pkm_controller.launcher import Launcher, LaunchOptions
    from pkm_controller.machine import load_machine
    from pkm_controller.machine_client import MachineClient

    ws = load_machine(None).workspace
    with tempfile.TemporaryDirectory() as tmp:
        options = LaunchOptions(run_name="bench", bag_path=str(Path(tmp) / "bench.mcap"), quiet=True,
                                params={"controller": [f"control_rate_hz:={rate}"]})
        launcher = Launcher(options)
        launcher.start()
        try:
            launcher.wait_ready(40.0)
            client = MachineClient("bench_client")
            latencies: list[float] = []
            first_command: dict[str, float] = {}

            def on_message(key: str, msg: object) -> None:
                if key == "command" and "sent" in first_command and "got" not in first_command:
                    positions = msg.points[0].positions  # type: ignore[attr-defined]
                    if max(abs(a - b) for a, b in zip(positions, first_command["rest"], strict=True)) > 1e-9:
                        first_command["got"] = time.monotonic()

            client.add_listener(on_message)
            try:
                assert client.wait_ready(20.0), "machine not ready"
                time.sleep(1.0)
                cpu0 = {c.name: cpu_seconds(c.pid) for c in launcher.children}
                t0_wall = time.monotonic()
                t0_ns = int(client.node.get_clock().now().nanoseconds)
                # Small moves back and forth: each is a setpoint at rest whose first joint
                # command differs from the rest position.
                for i in range(moves):
                    goal = (ws.center[0] + (0.02 if i % 2 == 0 else -0.02) * ws.side, ws.center[1], 0.0)
                    rest = client.get("command").points[0].positions
                    first_command.clear()
                    first_command["rest"] = tuple(rest)  # type: ignore[assignment]
                    first_command["sent"] = time.monotonic()
                    stamp = client.send_setpoint(*goal, feed=0.05)
                    result = client.wait_result(stamp, 20.0)
                    if "got" in first_command:
                        latencies.append((first_command["got"] - first_command["sent"]) * 1e3)
                    if not result.ok:
                        print(f"  move {i}: {result.outcome}: {result.reason}", file=sys.stderr)
                remaining = seconds - (time.monotonic() - t0_wall)
                if remaining > 0:
                    time.sleep(remaining)
                window = time.monotonic() - t0_wall
                cpu = {c.name: 100.0 * (cpu_seconds(c.pid) - cpu0[c.name]) / window
                       for c in launcher.children}
                stamps = np.array([time_to_ns(m.header.stamp) * 1e-9 for m in client.since("state", 0.0)
                                   if time_to_ns(m.header.stamp) >= t0_ns])
            finally:
                client.close()
        finally:
            launcher.stop()
    stats = period_stats(stamps, rate)
    lat = np.array(latencies)
    return {"rate": rate, "period": stats,
            "latency": {"n": len(lat), "p50_ms": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
                        "p99_ms": float(np.percentile(lat, 99)) if len(lat) else float("nan")},
            "cpu_percent": cpu}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="window per measurement, s")
    parser.add_argument("--moves", type=int, default=12, help="setpoints for the latency")
    parser.add_argument("--rates", type=float, nargs="+", default=[500.0, 1000.0])
    parser.add_argument("--json", default="", help="also write the results to this file")
    parser.add_argument("--role", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        role, *rest = args.role
        if role == TIMER_ROLE:
            _role_timer(float(rest[0]), float(rest[1]), rest[2])
        elif role == ECHO_ROLE:
            _role_echo(float(rest[0]))
        return 0
    load = os.getloadavg()
    print(f"host: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at start")
    results: dict[str, object] = {"load_average_start": load}
    pingpong = measure_ping_pong(args.seconds)
    results["pingpong_floor"] = pingpong
    for rate in args.rates:
        floor = measure_timer_floor(rate, args.seconds)
        machine = measure_machine(rate, args.seconds, args.moves)
        results[f"timer_floor_{rate:g}"] = floor
        results[f"machine_{rate:g}"] = machine
        p = machine["period"]
        print(f"\n== control rate {rate:g} Hz")
        print(f"{'':28s} {'machine':>14s} {'bare rclpy floor':>18s}")
        print(f"{'rate held [Hz]':28s} {p['rate_hz']:14.1f} {floor['rate_hz']:18.1f}")
        for key in ("p50_ms", "p99_ms", "max_ms"):
            print(f"{'period error ' + key[:-3] + ' [ms]':28s} {p[key]:14.3f} {floor[key]:18.3f}")
        lat = machine["latency"]
        print(f"{'latency p50 [ms]':28s} {lat['p50_ms']:14.3f} {pingpong['p50_ms']:18.3f}  "
              f"(setpoint -> first joint command, n={lat['n']}; floor: ping-pong one way)")
        print(f"{'latency p99 [ms]':28s} {lat['p99_ms']:14.3f} {pingpong['p99_ms']:18.3f}")
        for name, value in machine["cpu_percent"].items():
            print(f"{'CPU ' + name + ' [% of a core]':28s} {value:14.1f}")
    print(f"\nping-pong floor: {pingpong['sent']} sent at 500 Hz, {pingpong['lost']} lost")
    load = os.getloadavg()
    print(f"load average at end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    results["load_average_end"] = load
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
