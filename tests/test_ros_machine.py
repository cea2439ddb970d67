"""Integration tests of the machine over real DDS: plant, controller and watchdog in three
processes (one machine for the whole module), driven by a MachineClient in this process."""

from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from pkm_controller import conversions
from pkm_controller.controller_core import ControllerMode
from pkm_controller.machine import load_machine
from pkm_controller.safety import CommandStatus
from ros_client import machine_and_client, max_joint_motion, now_ns, wait_settled

pytestmark = [pytest.mark.ros, pytest.mark.slow]

@pytest.fixture(scope="module")
def machine(tmp_path_factory):
    # Only the streams these tests read: each is 500-1000 Hz of Python callbacks, and a client
    # taking all seven on a loaded 2-core host drops samples (and takes CPU from the machine).
    with machine_and_client(tmp_path_factory.mktemp("machine"), "test_client",
                            streams=("state", "joints", "pose")) as running:
        yield running


@pytest.fixture(scope="module")
def geometry():
    return load_machine(None)


def _inside(geometry, fu: float, fv: float):
    """A point of the useful workspace at fractions (fu, fv) of the half side, in (x, y)."""
    ws = geometry.workspace
    h = 0.5 * ws.side
    c, s = math.cos(ws.angle), math.sin(ws.angle)
    u, v = fu * h, fv * h
    return ws.center[0] + c * u - s * v, ws.center[1] + s * u + c * v


def test_move_arrives_within_tolerance(machine, geometry):
    _, client = machine
    x, y = _inside(geometry, 0.5, -0.3)
    beta = 0.5 * geometry.beta_range[1]
    result = client.move(x, y, beta, feed=0.1, timeout_s=30.0)
    assert result.outcome == "arrived", result
    # Measured pose (direct kinematics of the plant's encoders) within 0.1 mm / 1 mrad of the goal.
    fb = result.state.feedback_tool
    assert abs(fb[0] - x) < 1e-4 and abs(fb[1] - y) < 1e-4 and abs(fb[2] - beta) < 1e-3
    # /pkm/tool_pose (PoseStamped, 1 kHz) agrees once this client has caught up with the stream.
    def pose_close() -> bool:
        pose = client.get("pose")
        x_m, y_m, beta_m = conversions.pose_from_pose_stamped(pose, geometry.psi)
        return abs(x_m - x) < 1e-4 and abs(y_m - y) < 1e-4 and abs(beta_m - beta) < 1e-3
    assert client.wait_for(pose_close, 5.0)
    assert client.get("pose").header.frame_id == "pkm_base"


def _refusal_cases(geometry):
    x_out = geometry.workspace.center[0] + geometry.workspace.side  # beyond the square in any rotation
    return {
        "outside workspace": dict(x=x_out, y=geometry.workspace.center[1], beta=0.0,
                                  status="REFUSED_OUTSIDE_WORKSPACE"),
        "beta outside range": dict(x=geometry.workspace.center[0], y=geometry.workspace.center[1],
                                   beta=geometry.beta_range[1] + 0.3, status="REFUSED_OUTSIDE_WORKSPACE"),
        "nan": dict(x=math.nan, y=0.0, beta=0.0, status="REFUSED_NON_FINITE"),
        "inf": dict(x=0.0, y=math.inf, beta=0.0, status="REFUSED_NON_FINITE"),
        "empty frame": dict(x=geometry.workspace.center[0], y=geometry.workspace.center[1], beta=0.0,
                            frame_id="", status="REFUSED_FRAME"),
        "wrong frame": dict(x=geometry.workspace.center[0], y=geometry.workspace.center[1], beta=0.0,
                            frame_id="map", status="REFUSED_FRAME"),
        "stale stamp": dict(x=geometry.workspace.center[0], y=geometry.workspace.center[1], beta=0.0,
                            age_s=2.0, status="REFUSED_STALE"),
        "nan feed": dict(x=geometry.workspace.center[0], y=geometry.workspace.center[1], beta=0.0,
                         feed=math.nan, status="REFUSED_NON_FINITE"),
        "negative feed": dict(x=geometry.workspace.center[0], y=geometry.workspace.center[1], beta=0.0,
                              feed=-0.1, status="REFUSED_NON_FINITE"),
    }


@pytest.mark.parametrize("case", ["outside workspace", "beta outside range", "nan", "inf", "empty frame",
                                  "wrong frame", "stale stamp", "nan feed", "negative feed"])
def test_bad_setpoint_is_refused_and_machine_holds(machine, geometry, case):
    _, client = machine
    spec = _refusal_cases(geometry)[case]
    assert wait_settled(client)
    t0 = now_ns(client)
    stamp = None
    if "age_s" in spec:
        stamp = conversions.ns_to_time(now_ns(client) - int(spec["age_s"] * 1e9))
    stamp = client.send_setpoint(spec["x"], spec["y"], spec["beta"], feed=spec.get("feed", 0.0),
                                 frame_id=spec.get("frame_id", "pkm_base"), stamp=stamp)
    result = client.wait_result(stamp, 10.0)
    assert result.outcome == "refused", result
    assert result.status == CommandStatus[spec["status"]], result
    assert result.reason  # a specific reason, e.g. naming the coordinate
    time.sleep(0.3)
    # The machine holds: no joint moved by more than two encoder counts since the send.
    assert max_joint_motion(client, t0) < 2.5e-6
    # The refusal is on /diagnostics too (the controller publishes at once on a refusal).
    assert client.wait_for(lambda: (d := client.diagnostic("pkm_controller: command")) is not None
                           and "refused" in d.message, 3.0)


def test_cli_move_reports_refusal_with_exit_code_1(machine, geometry):
    proc = subprocess.run([sys.executable, "-m", "pkm_controller.cli.main", "move",
                           str(geometry.workspace.center[0] + geometry.workspace.side), "0", "0",
                           "--timeout", "15"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "REFUSED_OUTSIDE_WORKSPACE" in proc.stdout


def test_plant_fault_stops_motion_and_is_reported(machine, geometry):
    _, client = machine
    results = client.set_parameters("pkm_plant", {"stuck_axis": 0})
    assert results is not None and results[0].successful
    try:
        x, y = _inside(geometry, -0.6, 0.6)
        result = client.move(x, y, 0.0, feed=0.15, timeout_s=20.0)
        assert result.outcome == "fault", result
        assert "rho1" in result.reason
        # The plant's ERROR diagnostics reach this client on their own path (not through the
        # controller that reported the fault first): wait for them.
        assert client.wait_for(lambda: (d := client.diagnostic("pkm_plant: axes")) is not None
                               and conversions.diagnostic_level(d.level) == 2 and "rho1" in d.message, 5.0)
        # Motion stops: after the controlled stop no joint moves.
        assert wait_settled(client, 5.0)
        t0 = now_ns(client)
        time.sleep(0.4)
        assert max_joint_motion(client, t0) < 2.5e-6
        # New commands are refused while faulted.
        refused = client.move(*_inside(geometry, 0.0, 0.0), 0.0, timeout_s=5.0)
        assert refused.outcome in ("refused", "fault")
    finally:
        client.set_parameters("pkm_plant", {"stuck_axis": -1})
        plant, controller = client.reset_faults()
    assert plant.success, plant.message
    assert controller.success, controller.message
    back = client.move(*_inside(geometry, 0.0, 0.0), 0.0, timeout_s=30.0)
    assert back.outcome == "arrived", back


def _passing(samples, target, tol: float, longest_gap_s: float = 0.05):
    """The first time window (s, s) in which a sampled reference path of (t, x, y, beta) samples
    (s, m, m, rad) passed within tol of target in (x, y) and in beta, or None. A client drops
    samples on a loaded host (a CI run missed the 10 ms a blended waypoint is within tol), so
    the path between two samples t_a < t_b is bounded, not assumed: moving at most v (m/s) and
    w (rad/s), the fastest rates between samples closer than 5 ms times 1.5, any point p it
    visits has |p - a| + |p - b| <= v (t_b - t_a), so it lies within v (t_b - t_a) / 2 of
    the chord a-b, and likewise in beta. Gaps longer than longest_gap_s are not bridged (0: only
    a sample itself within tol counts)."""
    close = [(b[0] - a[0], a, b) for a, b in itertools.pairwise(samples) if 0 < b[0] - a[0] < 5e-3]
    v = 1.5 * max((math.dist(a[1:3], b[1:3]) / gap for gap, a, b in close), default=0.0)
    w = 1.5 * max((abs(a[3] - b[3]) / gap for gap, a, b in close), default=0.0)
    for a, b in itertools.pairwise([*samples, None]):
        if math.dist(a[1:3], target[:2]) < tol and abs(a[3] - target[2]) < tol:
            return a[0], a[0]
        if b is None or not 0 < b[0] - a[0] <= longest_gap_s:
            continue
        gap = b[0] - a[0]
        beta_low, beta_high = sorted((a[3], b[3]))
        beta_slack = 0.5 * max(w * gap - (beta_high - beta_low), 0.0) + tol
        if (_segment_distance(target[:2], a[1:3], b[1:3]) <= tol + 0.5 * v * gap
                and beta_low - beta_slack <= target[2] <= beta_high + beta_slack):
            return a[0], b[0]
    return None


def _segment_distance(p, a, b) -> float:
    """Distance from point p to the segment a-b in the plane (m)."""
    ab = (b[0] - a[0], b[1] - a[1])
    length2 = ab[0] ** 2 + ab[1] ** 2
    u = 0.0 if length2 == 0 else min(max(((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / length2, 0.0), 1.0)
    return math.dist(p, (a[0] + u * ab[0], a[1] + u * ab[1]))


def test_streamed_trajectory_visits_its_waypoints_in_order(machine, geometry):
    """A ToolTrajectory of timed waypoints is executed in order, not before each waypoint's
    time_from_start, and ends at its last point (measured). Intermediate waypoints are passed
    within the controller's blend tolerance (0.5 mm, config/controller.yaml), the last exactly."""
    _, client = machine
    assert wait_settled(client)
    beta_hi = 0.4 * geometry.beta_range[1]
    points = [(0.0, *_inside(geometry, 0.3, 0.3), 0.0, 0.1),
              (2.0, *_inside(geometry, -0.3, 0.3), beta_hi, 0.1),
              (3.0, *_inside(geometry, -0.3, -0.3), 0.0, 0.1)]
    t_send = time.monotonic()
    stamp = client.send_trajectory(points)
    result = client.wait_result(stamp, 40.0)
    assert result.outcome == "arrived", result
    t_stamp = conversions.time_to_ns(stamp) * 1e-9
    samples = [(conversions.time_to_ns(s.header.stamp) * 1e-9 - t_stamp, *s.reference_tool)
               for s in client.since("state", t_send)]
    blend = 5e-4 + 1e-6
    passed = []
    for index, (t_wp, x, y, beta, _feed) in enumerate(points):
        last = index == len(points) - 1  # where the reference comes to rest: sampled exactly
        window = _passing(samples, (x, y, beta), 1e-6 if last else blend, 0.0 if last else 0.05)
        assert window is not None, f"reference never reached waypoint at t={t_wp}"
        # Not before its time: it may have been there as late as the window's end.
        assert window[1] >= t_wp - 0.01, (t_wp, window)
        passed.append(window)
    assert [w[0] for w in passed] == sorted(w[0] for w in passed), passed
    fb = result.state.feedback_tool
    x_end, y_end, beta_end = points[-1][1:4]
    assert abs(fb[0] - x_end) < 1e-4 and abs(fb[1] - y_end) < 1e-4 and abs(fb[2] - beta_end) < 1e-3


def test_trajectory_with_a_bad_waypoint_is_refused_whole_and_machine_holds(machine, geometry):
    _, client = machine
    assert wait_settled(client)
    t0 = now_ns(client)
    good = _inside(geometry, 0.2, 0.2)
    outside = (geometry.workspace.center[0] + geometry.workspace.side, geometry.workspace.center[1])
    stamp = client.send_trajectory([(0.0, *good, 0.0, 0.1), (1.0, *outside, 0.0, 0.1),
                                    (2.0, *good, 0.0, -1.0)])
    result = client.wait_result(stamp, 10.0)
    assert result.outcome == "refused", result
    assert result.status == CommandStatus["REFUSED_OUTSIDE_WORKSPACE"], result
    assert "waypoint 1" in result.reason
    time.sleep(0.3)
    assert max_joint_motion(client, t0) < 2.5e-6  # nothing of it was executed


def _gcode_square(geometry, fraction: float, bad_corner: tuple[float, float] | None = None) -> str:
    """A G64 program around a square of the useful workspace (mm, degrees), optionally with one
    corner replaced by bad_corner (m)."""
    corners = [_inside(geometry, fraction, fraction), _inside(geometry, -fraction, fraction),
               _inside(geometry, -fraction, -fraction), _inside(geometry, fraction, -fraction)]
    if bad_corner is not None:
        corners[2] = bad_corner
    lines = ["G21 G90 F2400", "G64"]  # 40 mm/s, a short path: about 12 s
    lines += [f"G1 X{x * 1e3:.4f} Y{y * 1e3:.4f} B0" for x, y in corners]
    return "\n".join(lines) + "\n"


def test_cli_run_streams_g64_moves_as_one_blended_trajectory(machine, geometry, tmp_path):
    _, client = machine
    assert wait_settled(client)
    program = tmp_path / "square.ngc"
    program.write_text(_gcode_square(geometry, 0.1))
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pkm_controller.cli.main", "run", str(program),
                           "--timeout", "120"], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "lines 3-6 (blended, 4 moves): arrived" in proc.stdout
    # The controller ran it as one trajectory and never came to rest at the intermediate corners.
    states = [s for s in client.since("state", t0) if s.mode == ControllerMode.TRAJECTORY]
    assert states
    corners = [_inside(geometry, 0.1, 0.1), _inside(geometry, -0.1, 0.1), _inside(geometry, -0.1, -0.1)]
    for corner in corners[1:]:
        near = [s for s in states if math.dist(s.reference_tool[:2], corner) < 2e-3]
        # Joint-space reference speed near the corner: an exact stop brings it to exactly 0 at
        # the corner (the limiter lands on the waypoint at rest); the blend never does (nominally
        # ~30 mm/s is left after braking into a 0.5 mm blend; a loaded host may slow it further).
        assert near and min(math.hypot(*s.reference_velocities) for s in near) > 0.0


def test_cli_run_names_the_program_line_of_a_refused_blended_move(machine, geometry, tmp_path):
    _, client = machine
    assert wait_settled(client)
    program = tmp_path / "bad.ngc"
    outside = (geometry.workspace.center[0] + geometry.workspace.side, geometry.workspace.center[1])
    program.write_text(_gcode_square(geometry, 0.1, bad_corner=outside))
    proc = subprocess.run([sys.executable, "-m", "pkm_controller.cli.main", "run", str(program),
                           "--timeout", "60"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "line 5 (" in proc.stdout and "REFUSED_OUTSIDE_WORKSPACE" in proc.stdout, proc.stdout


def test_watch_once_shows_margins_joints_and_diagnostics(machine):
    import os

    # rich sizes the table to the terminal; a wide one keeps every column unabridged. The wait
    # is an upper bound: --once prints as soon as every machine node has reported (~1 Hz each).
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.run([sys.executable, "-m", "pkm_controller.cli.main", "watch", "--once",
                           "--wait", "20"], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for word in ("rho1", "rho3", "lambda_1", "m_b", "pkm_watchdog", "pkm_plant"):
        assert word in proc.stdout, (word, proc.stdout)


@pytest.mark.parametrize("stopped", ["plant", "controller"])
def test_a_process_stopped_mid_move_goes_on_with_the_move_without_a_fault(machine, geometry, stopped):
    """A CI run: the plant's process alone descheduled mid-move while the controller went on; the
    plant skipped the commands of the stall as stale and jumped to the newest one (v x stall at
    once): "plant fault: axis rho1: following error 42.893 mm". Here the plant's (or the
    controller's) process group is stopped for 0.4 s at the full feed (for the plant, a 60 mm
    jump before the fix): the move must arrive and nothing fault."""
    procs, client = machine
    assert wait_settled(client, 30.0)
    centre = geometry.workspace.center
    start = client.move(centre[0] - 0.3, centre[1], 0.0, feed=0.1, timeout_s=60.0)
    assert start.outcome == "arrived", start
    t_send = time.monotonic()
    stamp = client.send_setpoint(centre[0] + 0.3, centre[1], 0.0, feed=0.2)
    assert client.wait_for(lambda: max(abs(v) for v in client.get("joints").velocity) > 0.1, 30.0)
    os.killpg(procs[stopped].pid, signal.SIGSTOP)
    try:
        time.sleep(0.4)
    finally:
        os.killpg(procs[stopped].pid, signal.SIGCONT)
    result = client.wait_result(stamp, 60.0)
    assert result.outcome == "arrived", result
    assert not [m.reason for m in client.since("state", t_send) if m.mode == ControllerMode.FAULT]
    # The stall was real: the stopped node's stream (stamped with its clock) has a gap.
    stream = {"plant": "joints", "controller": "state"}[stopped]
    stamps = [conversions.time_to_ns(m.header.stamp) * 1e-9 for m in client.since(stream, t_send)]
    assert max(b - a for a, b in itertools.pairwise(stamps)) >= 0.2


# Kept last in this module: it kills the module's controller.
def test_killing_the_controller_brings_the_plant_to_a_controlled_stop(machine, geometry):
    procs, client = machine
    x, y = _inside(geometry, 0.8, 0.8)
    client.send_setpoint(x, y, 0.0, feed=0.2)
    assert client.wait_for(lambda: max(abs(v) for v in client.get("joints").velocity) > 0.05, 10.0)
    procs["controller"].send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    # Within the plant's command timeout plus the braking time the axes are at rest, and they
    # decelerated (no velocity jump to zero between two samples).
    assert client.wait_for(lambda: max(abs(v) for v in client.get("joints").velocity) < 1e-6, 5.0)
    samples = client.since("joints", t_kill)
    speeds = [max(abs(v) for v in m.velocity) for m in samples]
    dts = [(conversions.time_to_ns(b.header.stamp) - conversions.time_to_ns(a.header.stamp)) * 1e-9
           for a, b in itertools.pairwise(samples)]
    decel = [abs(s1 - s0) / dt for s0, s1, dt in zip(speeds, speeds[1:], dts, strict=False) if dt > 0]
    # The plant's drives brake at up to drive_headroom (1.5, plant.yaml) x the joint limit.
    axis_accel = max(a.acceleration for a in geometry.joint_limits.axes)
    assert max(decel) <= axis_accel * 1.5 * 1.1
    assert client.wait_for(lambda: (d := client.diagnostic("pkm_plant: axes")) is not None
                           and "stale" in d.message, 3.0)
