"""Benchmark of the machine on ROS 2 as a user runs it, beside the bare rclpy floor of the same run.

For each layout (one process per node, or controller + watchdog + plant in one process) and each
control rate, with the recorder on and an observer process subscribed to every stream of the
machine (raw, as `ros2 bag record` or a viewer would):
- control rate held and period error, from the header stamps of /pkm_controller/controller_state
  in the recorded bag; the share of periods longer than 1.5 x nominal;
- latency from a setpoint publish to (a) the first ControllerState that shows it accepted and (b)
  the first joint command that moves: on the machine's clock (the header stamp of that state or
  command minus the setpoint's stamp, one process hop) and as received by this client (two hops);
- nominal moves: `--moves` setpoints to random poses across the useful workspace (seeded; combined
  margin >= 0.2, beta inside 80 % of its range) at the maximum feed, and their outcomes (faults);
- the share of measured samples the watchdog evaluated (/pkm/margins/measured vs /joint_states);
- CPU per process (utime + stime from /proc/<pid>/stat over the window), and their sum;
- what the observer received against what the machine published.
Floor, in the same run: an empty rclpy timer at the same rate (its own process) and a bare
ping-pong between two processes (one-way = round trip / 2).
`--demo-minutes M` also loops the demo part program for M minutes and counts faults.
`--foxglove` also starts the live view (`./pkm up --foxglove`: the Foxglove WebSocket server in its
own process) and a real Foxglove protocol client (tests/foxglove_client under node, `--stream
--decode-all`: every channel subscribed, every message decoded, as the app's panels do) streaming
during the whole window; the figures above are then those of the machine with the viewer attached,
plus the CPU of the viewer and of the client and what the client received per topic.

Run: `source scripts/env.sh && python bench/bench_ros.py [--moves 100] [--rates 500 1000]
[--layouts multi single] [--demo-minutes 10] [--foxglove] [--json out.json]`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")

os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

TIMER_ROLE = "timer"
ECHO_ROLE = "echo"
OBSERVER_ROLE = "observer"
MIN_MOVE_MARGIN = 0.2


# --- helper processes (this file re-executed with a role) ------------------------------------------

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


def _role_observer(seconds: float, out: str) -> None:
    """Subscribe raw to every machine topic with the streams' QoS and take every sample (as a
    recorder or a viewer does) until `out`.stop exists, `seconds` pass or SIGTERM/SIGINT comes;
    write to `out` per topic the count and the first and last source timestamps (ns) received."""
    import signal

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pkm_controller import conversions, topics
    from pkm_controller.bag import schemas
    from pkm_controller.nodes._realtime import TakenByLoop, never_called

    # SIGTERM or SIGINT ends the loop like the stop file (with rclpy's handler the loop went on
    # until its deadline: rclpy shut its context down and nothing looked at it).
    ended = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: ended.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_observer")
    group = TakenByLoop()
    subscriptions = {spec.name: node.create_subscription(
        schemas.message_class(spec.type), spec.name, never_called, conversions.qos_profile(spec.qos),
        raw=True, callback_group=group) for spec in topics.MACHINE_TOPICS}
    seen: dict[str, list[int]] = {name: [0, 0, 0] for name in subscriptions}  # count, first, last
    stop = Path(out + ".stop")
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not stop.exists() and not ended.is_set():
        for name, subscription in subscriptions.items():
            record = seen[name]
            with subscription.handle:
                while (result := subscription.handle.take_message(subscription.msg_type, True)) is not None:
                    source = int(result[1].get("source_timestamp") or 0)
                    record[0] += 1
                    record[1] = record[1] or source
                    record[2] = source
        time.sleep(0.002)
    Path(out).write_text(json.dumps(seen))
    node.destroy_node()
    rclpy.try_shutdown()


def _spawn_role(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, __file__, "--role", *args])


# --- statistics ------------------------------------------------------------------------------------

def period_stats(times: np.ndarray, rate: float) -> dict[str, float]:
    """Rate held (Hz), period error |dt - 1/rate| p50/p99/max (ms), share of periods > 1.5 x."""
    dt = np.diff(times)
    if dt.size == 0:
        return {"rate_hz": 0.0, "p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan,
                "long_share": math.nan}
    err = np.abs(dt - 1.0 / rate) * 1e3
    return {"rate_hz": float((len(times) - 1) / (times[-1] - times[0])),
            "p50_ms": float(np.percentile(err, 50)), "p99_ms": float(np.percentile(err, 99)),
            "max_ms": float(err.max()), "long_share": float(np.mean(dt > 1.5 / rate))}


def cpu_seconds(pid: int, children: bool = False) -> float:
    """utime + stime of a process (s); children: of its first child instead (a command run under
    `timeout`)."""
    if children:
        try:
            pid = int(Path(f"/proc/{pid}/task/{pid}/children").read_text().split()[0])
        except (FileNotFoundError, IndexError, ValueError):
            return math.nan
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def distribution(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0, "p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    a = np.array(values)
    return {"n": len(values), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max())}


# --- floors ----------------------------------------------------------------------------------------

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


# --- the machine -----------------------------------------------------------------------------------

def nominal_targets(count: int, seed: int = 8) -> list[tuple[float, float, float]]:
    """Random poses inside the useful workspace (inset 10 %), beta inside 80 % of its range, with a
    combined margin of at least MIN_MOVE_MARGIN (above the decelerate threshold: nominal moves)."""
    from pkm_controller import kinematics, safety
    from pkm_controller.machine import load_machine

    geometry = load_machine(None)
    ws = geometry.workspace
    assert ws is not None
    lo, hi = geometry.beta_range
    rng = random.Random(seed)
    c, s = math.cos(ws.angle), math.sin(ws.angle)
    targets: list[tuple[float, float, float]] = []
    while len(targets) < count:
        u, v = (rng.uniform(-0.45, 0.45) * ws.side for _ in range(2))
        x, y = ws.center[0] + c * u - s * v, ws.center[1] + s * u + c * v
        beta = rng.uniform(0.8 * lo, 0.8 * hi)
        margins = kinematics.margins(geometry, x, y, beta)
        if margins is not None and safety.combined_margin(margins, geometry.thresholds)[0] >= MIN_MOVE_MARGIN:
            targets.append((x, y, beta))
    return targets


class BenchClient:
    """Publishes setpoints and timestamps the controller's answers (raw, EventsExecutor: the client
    must cost the machine little)."""

    def __init__(self) -> None:
        import rclpy
        from pkm_interfaces.msg import ControllerState, ToolSetpoint
        from rclpy.experimental import EventsExecutor
        from trajectory_msgs.msg import JointTrajectory

        from pkm_controller import conversions, topics

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("bench_client", context=self.context)
        self.lock = threading.Lock()
        self.state: Any = None
        self.watch: dict[str, Any] = {}
        stream = conversions.qos_profile(topics.STREAM_QOS)
        self.setpoint_pub = self.node.create_publisher(ToolSetpoint, topics.TOOL_SETPOINT.name,
                                                       conversions.qos_profile(topics.COMMAND_QOS))
        self.node.create_subscription(ControllerState, topics.CONTROLLER_STATE.name, self._on_state, stream,
                                      raw=True)
        self.node.create_subscription(JointTrajectory, topics.JOINT_COMMANDS.name, self._on_command, stream,
                                      raw=True)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except Exception:  # the context shut down under the spin
            pass

    def _on_state(self, data: bytes) -> None:
        from pkm_controller import cdr

        t = time.monotonic()
        state = cdr.decode_controller_state(data)
        with self.lock:
            self.state = state
            watch = self.watch
            if watch and "accepted" not in watch and state.last_command_stamp_ns == watch["stamp_ns"] \
                    and state.status == 0:
                watch["accepted"] = t
                # On the machine's own clock: the stamp of the period that took the setpoint.
                watch["accepted_stamp_ms"] = (state.stamp_ns - watch["stamp_ns"]) * 1e-6

    def _on_command(self, data: bytes) -> None:
        from pkm_controller import cdr

        t = time.monotonic()
        with self.lock:
            watch = self.watch
            if not watch or "moved" in watch:
                return
        command = cdr.decode_joint_trajectory(data)
        positions = command.points[0].positions
        with self.lock:
            if max(abs(a - b) for a, b in zip(positions, watch["rest"], strict=True)) > 1e-9:
                watch["moved"] = t
                watch["moved_stamp_ms"] = (command.stamp_ns - watch["stamp_ns"]) * 1e-6

    def move(self, target: tuple[float, float, float], feed: float, timeout_s: float) -> dict[str, Any]:
        """One setpoint; returns the outcome, both latencies (ms) and the elapsed time."""
        from builtin_interfaces.msg import Time

        from pkm_controller import conversions
        from pkm_controller.safety import CommandStatus

        with self.lock:
            rest = self.state.reference_positions
        stamp_ns = time.time_ns()
        msg = conversions.make_setpoint(*target, feed=feed, stamp=Time(sec=stamp_ns // 10**9,
                                                                      nanosec=stamp_ns % 10**9))
        with self.lock:
            self.watch = {"stamp_ns": stamp_ns, "rest": rest}
        t0 = time.monotonic()
        with self.lock:
            self.watch["sent"] = t0
        self.setpoint_pub.publish(msg)
        outcome = "timeout"
        while time.monotonic() - t0 < timeout_s:
            with self.lock:
                state = self.state
            if state is not None and state.last_command_stamp_ns == stamp_ns:
                if state.status == 10:
                    outcome = "fault"
                    break
                if CommandStatus.is_refusal(state.status):  # REFUSED_HALTED (11) too
                    outcome = "refused"
                    break
                if state.arrived:
                    outcome = "arrived"
                    break
            time.sleep(0.005)
        with self.lock:
            watch, self.watch = self.watch, {}
        result = {"outcome": outcome, "elapsed_s": time.monotonic() - t0,
                  "reason": "" if self.state is None else self.state.reason}
        for key in ("accepted", "moved"):
            if key in watch:
                result[f"{key}_ms"] = (watch[key] - t0) * 1e3
                result[f"{key}_stamp_ms"] = watch[f"{key}_stamp_ms"]
        return result

    def wait_matched(self, timeout_s: float) -> bool:
        from pkm_controller import topics

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            matched = self.setpoint_pub.get_subscription_count()
            if self.state is not None and matched > 0 and \
                    matched >= self.node.count_subscribers(topics.TOOL_SETPOINT.name):
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        import rclpy

        rclpy.try_shutdown(context=self.context)
        self.thread.join(2.0)


def bag_figures(raw: list[Any], t0_ns: int, t1_ns: int, rate: float) -> dict[str, Any]:
    """Rate and jitter from the ControllerState stamps, watchdog coverage, faults, message counts
    within [t0_ns, t1_ns] of a bag's messages (bag.reader.read_bag)."""
    from pkm_controller import cdr, topics
    stamps: list[float] = []
    faults = 0
    counts: dict[str, int] = {}
    for message in raw:
        topic = message.channel.topic
        counts[topic] = counts.get(topic, 0) + 1
        if topic == topics.CONTROLLER_STATE.name:
            state = cdr.decode_controller_state(message.data)
            if t0_ns <= state.stamp_ns <= t1_ns:
                stamps.append(state.stamp_ns * 1e-9)
            faults += state.mode == 5
    in_window = {t: 0 for t in (topics.JOINT_STATES.name, topics.MARGINS_MEASURED.name)}
    for message in raw:
        if message.channel.topic in in_window and t0_ns <= message.publish_time <= t1_ns:
            in_window[message.channel.topic] += 1
    joint_states = in_window[topics.JOINT_STATES.name]
    return {"period": period_stats(np.array(stamps), rate), "fault_states": faults, "counts": counts,
            "controller_loop": controller_loop_stats(raw, t0_ns, t1_ns), "states_in_window": len(stamps),
            "watchdog_measured_share": in_window[topics.MARGINS_MEASURED.name] / joint_states
            if joint_states else math.nan}


def client_coverage(raw: list[Any], report: dict[str, Any]) -> dict[str, tuple[int, int]]:
    """Per topic: (messages the Foxglove client received, messages the bag holds published within
    the client's first and last message). The client's times are the viewer's receipt, a few ms
    after publication on a quiet host: a message or two at each edge may differ."""
    coverage: dict[str, tuple[int, int]] = {}
    for topic, count in report.get("received", {}).items():
        first, last = report.get("window", {}).get(topic, (0, 0))
        recorded = sum(1 for m in raw if m.channel.topic == topic and first <= m.publish_time <= last)
        coverage[topic] = (int(count), recorded)
    return coverage


def observer_coverage(raw: list[Any], observed: dict[str, list[int]]) -> dict[str, tuple[int, int]]:
    """Per stream: (samples the observer received, samples the bag holds published within the
    observer's first and last receipt)."""
    coverage: dict[str, tuple[int, int]] = {}
    for topic, (count, first, last) in observed.items():
        if count < 100:
            continue
        published = sum(1 for m in raw if m.channel.topic == topic and first <= m.publish_time <= last)
        coverage[topic] = (count, published)
    return coverage


def controller_loop_stats(raw: list[Any], t0_ns: int, t1_ns: int) -> dict[str, float]:
    """The controller's own loop counters (its "control loop" diagnostics) at the window's ends:
    periods run and skipped, step overruns, in the window; the largest lateness (s) since start.
    Beside the bag's stamps they tell a late period from a sample the recorder did not get."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from pkm_controller import topics

    samples: list[tuple[int, dict[str, str]]] = []
    for message in raw:
        if message.channel.topic != topics.DIAGNOSTICS.name:
            continue
        for status in deserialize_message(message.data, DiagnosticArray).status:
            if status.name == topics.CONTROLLER_LOOP_STATUS:
                samples.append((message.publish_time, {kv.key: kv.value for kv in status.values}))
    before = [v for t, v in samples if t <= t0_ns]
    after = [v for t, v in samples if t <= t1_ns]
    if not before or not after or "periods [-]" not in after[-1]:
        return {}
    first, last = before[-1], after[-1]
    keys = {"periods": "periods [-]", "skipped": "periods skipped [-]", "overruns": "step overruns [-]"}
    out = {name: float(last[key]) - float(first[key]) for name, key in keys.items()}
    out["max_lateness_ms"] = float(last["max lateness [s]"]) * 1e3
    out["mean_step_ms"] = float(last["mean step [s]"]) * 1e3
    if topics.MAX_STEP_CPU_KEY in last:
        out["max_step_cpu_ms"] = float(last[topics.MAX_STEP_CPU_KEY]) * 1e3
    return out


FOXGLOVE_CLIENT_DIR = ROOT / "tests" / "foxglove_client"


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def start_foxglove_client(url: str, output: Any = subprocess.PIPE) -> subprocess.Popen[bytes]:
    """The node Foxglove client streaming (and decoding) every channel until SIGINT; installs its
    pinned packages first (`npm ci`) when they are missing. output: where its stdout goes (a
    file for a long run: a pipe nobody reads fills at 64 KB and stalls the client)."""
    import shutil

    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        raise SystemExit("--foxglove needs node and npm (the Foxglove protocol client of "
                         "tests/foxglove_client)")
    if not (FOXGLOVE_CLIENT_DIR / "node_modules" / ".package-lock.json").is_file():
        subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=FOXGLOVE_CLIENT_DIR, check=True,
                       timeout=300)
    return subprocess.Popen(["timeout", "--signal=INT", "7200", node, "client.mjs", "--url", url, "--stream",
                             "--decode-all", "--timeout", "7000"], cwd=FOXGLOVE_CLIENT_DIR,
                            stdout=output, start_new_session=True)


def stop_foxglove_client(client: subprocess.Popen[bytes]) -> dict[str, Any]:
    """SIGINT to its process group (by PID); its JSON report (received per topic, errors)."""
    import signal

    with contextlib.suppress(ProcessLookupError):
        os.killpg(client.pid, signal.SIGINT)
    try:
        out, _ = client.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(client.pid, signal.SIGKILL)
        out, _ = client.communicate()
    lines = out.decode(errors="replace").strip().splitlines()
    return json.loads(lines[-1]) if lines else {"received": {}, "errors": ["client printed nothing"]}


def measure_machine(rate: float, layout: str, moves: int, feed: float, priority: int,
                    foxglove: bool = False) -> dict[str, Any]:
    from pkm_controller.bag.reader import read_bag
    from pkm_controller.launcher import Launcher, LaunchOptions

    targets = nominal_targets(moves)
    with tempfile.TemporaryDirectory() as tmp:
        bag = str(Path(tmp) / "bench.mcap")
        options = LaunchOptions(run_name="bench", bag_path=bag, quiet=True, rate_hz=rate,
                                single_process=layout == "single", realtime_priority=priority,
                                foxglove=foxglove, foxglove_port=_free_port() if foxglove else 0)
        launcher = Launcher(options)
        launcher.start()
        observer_out = str(Path(tmp) / "observer.json")
        observer = None
        client = None
        viewer_client = None
        viewer_report: dict[str, Any] = {}
        try:
            launcher.wait_ready(40.0)
            observer = _spawn_role(OBSERVER_ROLE, "3600", observer_out)
            if foxglove:
                assert launcher.viewer_address is not None
                viewer_client = start_foxglove_client(launcher.viewer_address)
            client = BenchClient()
            assert client.wait_matched(20.0), "machine not ready"
            time.sleep(2.0)  # the observer's subscriptions match (and the viewer's client subscribes)
            cpu0 = {c.name: cpu_seconds(c.pid) for c in launcher.children}
            cpu0["observer"] = cpu_seconds(observer.pid)
            if viewer_client is not None:
                cpu0["foxglove client"] = cpu_seconds(viewer_client.pid, children=True)
            t0_wall, t0_ns = time.monotonic(), time.time_ns()
            results = [client.move(target, feed, 30.0) for target in targets]
            window = time.monotonic() - t0_wall
            t1_ns = time.time_ns()
            cpu = {c.name: 100.0 * (cpu_seconds(c.pid) - cpu0[c.name]) / window for c in launcher.children}
            cpu["observer"] = 100.0 * (cpu_seconds(observer.pid) - cpu0["observer"]) / window
            if viewer_client is not None:
                cpu["foxglove client"] = 100.0 * (cpu_seconds(viewer_client.pid, children=True)
                                                  - cpu0["foxglove client"]) / window
        finally:
            if client is not None:
                client.close()
            if viewer_client is not None:
                viewer_report = stop_foxglove_client(viewer_client)
            if observer is not None:
                Path(observer_out + ".stop").touch()
                observer.wait(60)  # 20 s was not enough under a load of 20 on 2 cores
            launcher.stop()
        raw, _ = read_bag(bag)  # read once: every figure below comes from these messages
        figures = bag_figures(raw, t0_ns, t1_ns, rate)
        observed = json.loads(Path(observer_out).read_text()) if Path(observer_out).exists() else {}
        figures["observer"] = observer_coverage(raw, observed)
        if foxglove:
            figures["foxglove"] = {"coverage": client_coverage(raw, viewer_report),
                                   "errors": viewer_report.get("errors", [])[:5]}
    outcomes: dict[str, int] = {}
    for r in results:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    failures = [r for r in results if r["outcome"] != "arrived"][:5]
    machine_cpu = sum(v for k, v in cpu.items() if k in ("controller", "watchdog", "plant", "machine"))
    return {"rate": rate, "layout": layout, "priority": priority, "moves": len(results), "window_s": window,
            "outcomes": outcomes, "failures": failures,
            "accepted": distribution([r["accepted_ms"] for r in results if "accepted_ms" in r]),
            "moved": distribution([r["moved_ms"] for r in results if "moved_ms" in r]),
            "accepted_on_machine": distribution([r["accepted_stamp_ms"] for r in results
                                                 if "accepted_stamp_ms" in r]),
            "moved_on_machine": distribution([r["moved_stamp_ms"] for r in results if "moved_stamp_ms" in r]),
            "cpu_percent": cpu, "machine_cpu_percent": machine_cpu,
            "machine_and_recorder_cpu_percent": machine_cpu + cpu.get("recorder", 0.0),
            "foxglove": foxglove, **figures}


def measure_demo_loop(minutes: float) -> dict[str, Any]:
    """Loop the demo part program on the machine (500 Hz, recorder and observer on)."""
    from pkm_controller.bag.reader import read_bag
    from pkm_controller.cli.api.program import run_program, start_pose
    from pkm_controller.launcher import Launcher, LaunchOptions
    from pkm_controller.machine_client import MachineClient
    from pkm_controller.part_program import load_part_program

    program = ROOT / "src/pkm_controller/config/demo_part.ngc"
    with tempfile.TemporaryDirectory() as tmp:
        launcher = Launcher(LaunchOptions(run_name="bench_demo", bag_path=str(Path(tmp) / "demo.mcap"),
                                          quiet=True))
        launcher.start()
        observer_out = str(Path(tmp) / "observer.json")
        observer = None
        runs: list[tuple[int, str]] = []
        t0 = time.monotonic()
        try:
            launcher.wait_ready(40.0)
            observer = _spawn_role(OBSERVER_ROLE, str(minutes * 60 + 600), observer_out)
            with MachineClient("bench_demo_client", streams=("state",)) as client:
                assert client.wait_ready(20.0, keys=("state",)), "machine not ready"
                while time.monotonic() - t0 < minutes * 60:
                    steps = load_part_program(program, start_pose(client))
                    runs.append(run_program(client, steps, 300.0, verbose=False))
        finally:
            if observer is not None:
                Path(observer_out + ".stop").touch()
                observer.wait(20)
            launcher.stop()
        figures = bag_figures(read_bag(str(Path(tmp) / "demo.mcap"))[0], 0, 2**63, 500.0)
    return {"minutes": (time.monotonic() - t0) / 60, "runs": len(runs),
            "failed_runs": [message for code, message in runs if code != 0][:5],
            "fault_states": figures["fault_states"], "period": figures["period"],
            "watchdog_measured_share": figures["watchdog_measured_share"]}


def print_machine(m: dict[str, Any], floor: dict[str, float], pingpong: dict[str, float]) -> None:
    p = m["period"]
    fifo = f", SCHED_FIFO {m['priority']}" if m["priority"] else ", normal scheduling"
    print(f"\n== {m['layout']}-process, control rate {m['rate']:g} Hz{fifo} ({m['moves']} moves, "
          f"{m['window_s']:.0f} s)")
    print(f"{'':34s} {'machine':>12s} {'bare rclpy floor':>18s}")
    print(f"{'rate held [Hz]':34s} {p['rate_hz']:12.1f} {floor['rate_hz']:18.1f}")
    for key in ("p50_ms", "p99_ms", "max_ms"):
        print(f"{'period error ' + key[:-3] + ' [ms]':34s} {p[key]:12.3f} {floor[key]:18.3f}")
    long_machine, long_floor = 100 * p["long_share"], 100 * floor["long_share"]
    print(f"{'periods > 1.5 x nominal [%]':34s} {long_machine:12.3f} {long_floor:18.3f}")
    for key, what in (("accepted_on_machine", "machine: setpoint -> accepting state"),
                      ("moved_on_machine", "machine: setpoint -> first command"),
                      ("accepted", "client: setpoint -> accepted state"),
                      ("moved", "client: setpoint -> first command")):
        d = m[key]
        print(f"{what + ' p50/p99/max [ms]':34s} {d['p50_ms']:.2f} / {d['p99_ms']:.2f} / {d['max_ms']:.2f}"
              f"   (n={d['n']}; floor one way p50 {pingpong['p50_ms']:.2f}, p99 {pingpong['p99_ms']:.2f})")
    print(f"{'move outcomes':34s} {m['outcomes']}  fault states in the bag: {m['fault_states']}")
    for failure in m["failures"]:
        print(f"    {failure}")
    print(f"{'watchdog measured samples [%]':34s} {100 * m['watchdog_measured_share']:12.2f}")
    loop = m.get("controller_loop") or {}
    if loop:
        print(f"{'controller loop (own counters)':34s} {loop['periods']:.0f} periods, {loop['skipped']:.0f} "
              f"skipped, {loop['overruns']:.0f} overruns, mean step {loop['mean_step_ms']:.3f} ms, max "
              f"lateness {loop['max_lateness_ms']:.2f} ms; states recorded {m['states_in_window']}")
    for name, value in m["cpu_percent"].items():
        print(f"{'CPU ' + name + ' [% of a core]':34s} {value:12.1f}")
    print(f"{'CPU machine nodes [% of a core]':34s} {m['machine_cpu_percent']:12.1f}"
          f"  (with the recorder: {m['machine_and_recorder_cpu_percent']:.1f})")
    print("observer received / published in its window: "
          + ", ".join(f"{t} {got}/{published}" for t, (got, published) in m["observer"].items()))
    if m.get("foxglove"):
        fox = m["foxglove"] if isinstance(m["foxglove"], dict) else {}
        coverage = sorted(fox.get("coverage", {}).items())
        print("foxglove client received / recorded in its window: "
              + ", ".join(f"{t} {got}/{recorded}" for t, (got, recorded) in coverage))
        if fox.get("errors"):
            print(f"foxglove client errors: {fox['errors']}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=30,
                        help="nominal moves per configuration (0: no configuration, e.g. the demo loop only)")
    parser.add_argument("--feed", type=float, default=0.2, help="feed of the moves, m/s")
    parser.add_argument("--rates", type=float, nargs="+", default=[500.0, 1000.0])
    parser.add_argument("--layouts", nargs="+", default=["multi", "single"], choices=["multi", "single"])
    parser.add_argument("--floor-seconds", type=float, default=8.0,
                        help="window of each floor measurement, s")
    parser.add_argument("--realtime-priority", type=int, nargs="+", default=[50],
                        help="SCHED_FIFO priorities of the loops to measure (0 = normal scheduling)")
    parser.add_argument("--demo-minutes", type=float, default=0.0, help="also loop the demo part this long")
    parser.add_argument("--json", default="", help="also write the results to this file")
    parser.add_argument("--foxglove", action="store_true",
                        help="with the live view on and a Foxglove client streaming every channel")
    parser.add_argument("--role", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        role, *rest = args.role
        if role == TIMER_ROLE:
            _role_timer(float(rest[0]), float(rest[1]), rest[2])
        elif role == ECHO_ROLE:
            _role_echo(float(rest[0]))
        elif role == OBSERVER_ROLE:
            _role_observer(float(rest[0]), rest[1])
        return 0
    load = os.getloadavg()
    print(f"host: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at start")
    results: dict[str, Any] = {"load_average_start": load}
    pingpong = measure_ping_pong(args.floor_seconds)
    results["pingpong_floor"] = pingpong
    for priority in args.realtime_priority if args.moves > 0 else ():
        for layout in args.layouts:
            for rate in args.rates:
                floor = measure_timer_floor(rate, args.floor_seconds)
                machine = measure_machine(rate, layout, args.moves, args.feed, priority, args.foxglove)
                results[f"timer_floor_{rate:g}_{layout}_{priority}"] = floor
                results[f"machine_{rate:g}_{layout}_{priority}"] = machine
                print_machine(machine, floor, pingpong)
    print(f"\nping-pong floor: {pingpong['sent']} sent at 500 Hz, {pingpong['lost']} lost, one way p50 "
          f"{pingpong['p50_ms']:.3f} ms, p99 {pingpong['p99_ms']:.3f} ms")
    if args.demo_minutes > 0:
        demo = measure_demo_loop(args.demo_minutes)
        results["demo_loop"] = demo
        print(f"\n== demo part in a loop: {demo['runs']} runs in {demo['minutes']:.1f} min, failed runs "
              f"{len(demo['failed_runs'])} {demo['failed_runs']}, fault states {demo['fault_states']}, "
              f"rate {demo['period']['rate_hz']:.1f} Hz, periods > 1.5 x "
              f"{100 * demo['period']['long_share']:.3f} %, watchdog measured "
              f"{100 * demo['watchdog_measured_share']:.2f} %")
    load = os.getloadavg()
    print(f"load average at end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    results["load_average_end"] = load
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
