"""Benchmark of big inputs: what a 100 000-waypoint trajectory and a 100 000-line program cost,
and what the controller's loop sees while it takes them (issue 9, "No input freezes the loop").

Offline (no ROS), each printed with wall and CPU time:
- decode: cdr.decode_tool_trajectory of 100 000 waypoints at once (what the loop did before)
  beside cdr.open_tool_trajectory plus one slice of intake_points_per_period waypoints;
- check: safety.check_pose per waypoint (us);
- a validating thread: a 2 ms loop in one thread while another thread checks poses, to show why
  the intake runs in the loop in bounded slices and not in a worker thread (the GIL: the loop
  waits for the worker's switch interval, 5 ms);
- intake: a ControllerCore stepped with a made-up clock while it takes a 100 000-waypoint
  trajectory: the longest update and the number of updates longer than 2 x the period, beside
  the same updates without a trajectory;
- time to first motion of a 100 000-line G64 program (bench_part_program.cam_program) as
  `./pkm run` does it: parse, check, split into runs, build the first piece's CDR, and the
  controller's intake of that piece (its first period).

`--live` (needs a machine: `./pkm up` in another shell, same ROS_DOMAIN_ID): sends a
100 000-waypoint trajectory (stamp zero) and reports the controller's own loop counters (its
"control loop" diagnostics: periods, skipped, step overruns, max lateness) across the intake,
the longest gap between its ControllerState stamps, and the time to the trajectory's acceptance.

    python bench/bench_big_inputs.py [--points N] [--lines N] [--json] [--live | --live-only] [--runs N]

Each live run first watches the machine for 5 s without a trajectory (the floor: the same
machine, recorder and observers), then sends the trajectory: gaps between the controller's
period stamps (ControllerState, every period) and its loop counters, for both windows.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from pkm_controller import cdr, controller_core, conversions, machine, trajectory
from pkm_controller.safety import check_pose

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_part_program import cam_program

PERIOD_S = 0.002


def _points(count: int) -> list[tuple[int, float, float, float, float]]:
    """(time ns, x, y, beta, feed) on a circle of radius 10 mm around the centre, 1 us apart."""
    return [(1000 * (i + 1), 0.01 * math.cos(i * 1e-4) - 0.01, 0.01 * math.sin(i * 1e-4), 0.0, 0.05)
            for i in range(count)]


def _timed(function: Any) -> tuple[Any, float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    out = function()
    return out, time.perf_counter() - w0, time.process_time() - c0


def bench_decode(count: int, budget: int) -> dict[str, Any]:
    data = cdr.encode_tool_trajectory(0, "pkm_base", _points(count))
    _, whole_wall, whole_cpu = _timed(lambda: conversions.PackedCommandPoints(
        cdr.open_tool_trajectory(data))[0:count])
    _, slice_wall, slice_cpu = _timed(lambda: conversions.PackedCommandPoints(
        cdr.open_tool_trajectory(data))[0:budget])
    _, old_wall, old_cpu = _timed(lambda: cdr.decode_tool_trajectory(data))
    return {"bytes": len(data), "decode_all_s": {"wall": old_wall, "cpu": old_cpu},
            "unpack_all_as_command_points_s": {"wall": whole_wall, "cpu": whole_cpu},
            "open_and_one_slice_s": {"wall": slice_wall, "cpu": slice_cpu}}


def bench_check(geometry: Any, watchdog: Any, count: int = 5000) -> dict[str, float]:
    points = _points(count)
    _, wall, cpu = _timed(lambda: [check_pose(geometry, x, y, b, watchdog) for _, x, y, b, _ in points])
    return {"check_pose_us": {"wall": wall / count * 1e6, "cpu": cpu / count * 1e6}}


def _loop_lateness(seconds: float) -> dict[str, float]:
    period = round(PERIOD_S * 1e9)
    late: list[int] = []
    deadline = time.monotonic_ns() + period
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        delay = deadline - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay * 1e-9)
        woke = time.monotonic_ns()
        late.append(woke - deadline)
        deadline += period
        if woke - deadline > period:
            deadline += (woke - deadline) // period * period
    late.sort()
    return {"periods": len(late), "p99_late_ms": late[int(0.99 * len(late))] * 1e-6,
            "max_late_ms": late[-1] * 1e-6, "late_over_period": sum(1 for v in late if v > period)}


def bench_worker_thread(geometry: Any, watchdog: Any, seconds: float) -> dict[str, Any]:
    alone = _loop_lateness(seconds)
    stop = threading.Event()

    def worker() -> None:
        while not stop.is_set():
            check_pose(geometry, 0.01, 0.02, 0.0, watchdog)

    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    with_worker = _loop_lateness(seconds)
    stop.set()
    thread.join()
    return {"loop_alone": alone, "loop_beside_a_validating_thread": with_worker,
            "switch_interval_ms": sys.getswitchinterval() * 1e3}


def _core(geometry: Any, watchdog: Any, budget: int) -> controller_core.ControllerCore:
    config = controller_core.ControllerConfig(
        period_s=PERIOD_S, require_watchdog=False, intake_points_per_period=budget,
        limiter=trajectory.LimiterConfig(period_s=PERIOD_S), watchdog=watchdog)
    return controller_core.ControllerCore(config, geometry, base_frame="pkm_base")


def _step(core: controller_core.ControllerCore, now_ns: int, commands: Any = ()) -> tuple[float, float]:
    """One update (feedback = the reference: a perfect plant); (wall s, CPU s of this thread)."""
    joints = core.reference_joints or _start_joints(core)
    inputs = controller_core.ControllerInputs(commands=commands,
                                              feedback=controller_core.Feedback(now_ns, joints))
    t0, c0 = time.perf_counter(), time.thread_time()
    core.update(now_ns, inputs)
    return time.perf_counter() - t0, time.thread_time() - c0


def _start_joints(core: controller_core.ControllerCore) -> tuple[float, float, float]:
    from pkm_controller.kinematics import inverse_kinematics

    joints = inverse_kinematics(core.geometry, 0.0, 0.0, 0.0).joints
    assert joints is not None
    return (float(joints[0]), float(joints[1]), float(joints[2]))


def bench_intake(geometry: Any, watchdog: Any, count: int, budget: int) -> dict[str, Any]:
    data = cdr.encode_tool_trajectory(0, "pkm_base", _points(count))
    core = _core(geometry, watchdog, budget)
    now = 1_700_000_000 * 10**9
    period_ns = round(PERIOD_S * 1e9)
    baseline = []
    for _ in range(500):
        now += period_ns
        baseline.append(_step(core, now))
    now += period_ns
    durations = [_step(core, now, [conversions.trajectory_command_from_cdr(data)])]
    while core.intake_progress() is not None:
        now += period_ns
        durations.append(_step(core, now))

    def summary(pairs: list[tuple[float, float]]) -> dict[str, Any]:
        out: dict[str, Any] = {"updates": len(pairs)}
        for which, values in (("wall", [p[0] for p in pairs]), ("cpu", [p[1] for p in pairs])):
            ordered = sorted(values)
            out[which] = {"mean_ms": sum(values) / len(values) * 1e3,
                          "p99_ms": ordered[int(0.99 * len(values))] * 1e3, "max_ms": ordered[-1] * 1e3,
                          "over_2x_period": sum(1 for v in values if v > 2 * PERIOD_S)}
        return out

    state = core.status_and_mode()
    return {"points": count, "budget": budget, "without_trajectory": summary(baseline),
            "during_intake": summary(durations), "accepted": state[1] == 0 and state[0].name == "TRAJECTORY"}


def bench_first_motion(geometry: Any, watchdog: Any, lines: int) -> dict[str, Any]:
    from pkm_controller.cli.api.program import FIRST_TRAJECTORY_POINTS, WAYPOINT_TIME_STEP_S, blended_runs
    from pkm_controller.part_program import read_part_program
    from pkm_controller.program_check import check_path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "big.ngc"
        path.write_text(cam_program(lines), encoding="utf-8")
        t0w, t0c = time.perf_counter(), time.process_time()
        program = read_part_program(path, (0.0, 0.0, 0.0))
        parsed = time.perf_counter() - t0w
        refusal = check_path(program.steps, geometry, watchdog)
        checked = time.perf_counter() - t0w
        first = next(blended_runs(program.steps, first_points=FIRST_TRAJECTORY_POINTS))
        data = cdr.encode_tool_trajectory(0, "pkm_base", [
            (round(i * WAYPOINT_TIME_STEP_S * 1e9), s.x, s.y, s.beta, s.feed) for i, s in enumerate(first)])
        core = _core(geometry, watchdog, controller_core.ControllerConfig().intake_points_per_period)
        now = 1_700_000_000 * 10**9
        _step(core, now)
        _step(core, now + 2_000_000, [conversions.trajectory_command_from_cdr(data)])
        ready = time.perf_counter() - t0w
        cpu = time.process_time() - t0c
    return {"lines": lines, "points": len(program.steps), "refused": refusal is not None,
            "first_piece_points": len(first), "first_piece_accepted": core.intake_progress() is None
            and core.command_status == 0,
            "parse_s": parsed, "parse_and_check_s": checked, "first_piece_taken_s": ready, "cpu_s": cpu,
            "note": "./pkm run parses once when the machine is at the workspace centre (where it "
                    "starts), else twice (add parse_s); plus connecting to the machine"}


def period_gaps(states: list[Any]) -> dict[str, float]:
    """Gaps between the controller's period stamps of these ControllerStates (sent every period,
    reliably, so a gap is a late period, not a lost sample)."""
    stamps = [conversions.time_to_ns(s.header.stamp) for s in states]
    gaps = sorted((b - a) * 1e-9 for a, b in itertools.pairwise(stamps))
    return {"periods": len(stamps), "max_gap_ms": gaps[-1] * 1e3 if gaps else math.nan,
            "p99_gap_ms": gaps[int(0.99 * (len(gaps) - 1))] * 1e3 if gaps else math.nan,
            "gaps_over_2x": sum(1 for g in gaps if g > 2 * PERIOD_S)}


def bench_live(count: int, timeout_s: float = 120.0) -> dict[str, Any]:
    from pkm_controller import topics
    from pkm_controller.machine_client import MachineClient

    # The controller state only: the viewer on every stream is --foxglove's client (a Python
    # client deserialising every 1 kHz stream would take a core of its own here).
    client = MachineClient("bench_big_inputs", history=100_000, streams=("state",))
    try:
        if not client.wait_ready(15.0, keys=("state",)):
            return {"error": "no machine (start ./pkm up with the same ROS_DOMAIN_ID)"}

        def loop_counters() -> dict[str, float]:
            status = client.diagnostics.get(topics.CONTROLLER_LOOP_STATUS)
            values = {} if status is None else {kv.key: kv.value for kv in status.values}
            keys = {"periods": "periods [-]", "skipped": "periods skipped [-]",
                    "overruns": "step overruns [-]", "max_lateness_s": "max lateness [s]",
                    "max_step_cpu_s": topics.MAX_STEP_CPU_KEY}
            return {name: float(values[key]) for name, key in keys.items() if key in values}

        def delta(after: dict[str, float], before: dict[str, float]) -> dict[str, float]:
            keys = ("periods", "skipped", "overruns")
            return {k: after[k] - before[k] for k in keys if k in after and k in before}

        # The controller's counters come with its diagnostics (1 Hz): wait for the first ones.
        client.wait_for(lambda: bool(loop_counters()), 10.0)
        # The floor: the same machine and observers, no trajectory, as long as the intake takes.
        floor_s = 5.0
        t_floor = time.monotonic()
        floor_before = loop_counters()
        time.sleep(floor_s)
        floor = period_gaps(client.since("state", t_floor))
        time.sleep(1.2)
        floor_counters = delta(loop_counters(), floor_before)

        data = cdr.encode_tool_trajectory(0, topics.BASE_FRAME, _points(count))
        before = loop_counters()
        t0 = time.monotonic()
        client.trajectory_pub.publish(data)

        def accepted() -> bool:
            state = client.get("state")
            return state is not None and conversions.time_to_ns(state.last_command_stamp) == 0 \
                and state.mode == 3
        ok = client.wait_for(accepted, timeout_s)
        taken_s = time.monotonic() - t0
        intake = period_gaps(client.since("state", t0))
        time.sleep(2.5)  # two diagnostics periods, so that the counters cover the intake
        after = loop_counters()
        client.send_setpoint(0.0, 0.0, 0.0)  # replace the long trajectory
        return {"points": count, "accepted": ok, "accepted_after_s": taken_s,
                "floor": {**floor, "counters": floor_counters, "seconds": floor_s},
                "intake": {**intake, "counters": delta(after, before)},
                "max_lateness_s_since_start": after.get("max_lateness_s", math.nan),
                "max_step_cpu_s_since_start": after.get("max_step_cpu_s", math.nan)}
    finally:
        client.close()


def bench_live_program(lines: int, watch_s: float = 12.0) -> dict[str, Any]:
    """`./pkm run` of a `lines`-line G64 program on the running machine: the gaps between the
    controller's period stamps from the run's start for watch_s (s) beside the same length before
    it (the floor), the time to the first motion; then Ctrl-C (a latched halt) and `./pkm resume`."""
    from pkm_controller.machine_client import MachineClient

    pkm = str(Path(__file__).resolve().parents[1] / "pkm")
    client = MachineClient("bench_big_program", history=100_000, streams=("state",))
    try:
        if not client.wait_ready(15.0, keys=("state",)):
            return {"error": "no machine (start ./pkm up with the same ROS_DOMAIN_ID)"}

        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "big.ngc"
            path.write_text(cam_program(lines), encoding="utf-8")
            t_floor = time.monotonic()
            time.sleep(watch_s)
            t0 = time.monotonic()
            floor = period_gaps(client.since("state", t_floor))
            run = subprocess.Popen([pkm, "run", str(path), "--timeout", "600"], stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True)
            # Moving: the first piece's intake is over and the trajectory runs (mode TRAJECTORY).
            moving = client.wait_for(lambda: (state := client.get("state")) is not None and
                                     state.mode in (2, 3), 60.0)
            first_motion_s = time.monotonic() - t0 if moving else math.nan
            time.sleep(max(0.0, watch_s - (time.monotonic() - t0)))
            during = period_gaps(client.since("state", t0))
            run.send_signal(signal.SIGINT)
            out, _ = run.communicate(timeout=60)
        subprocess.run([pkm, "resume"], capture_output=True, timeout=60)
        # Back to the centre, where the program is parsed from: each run then parses once.
        subprocess.run([pkm, "move", "0", "0", "0"], capture_output=True, timeout=120)
        return {"lines": lines, "first_motion_s": first_motion_s, "floor": floor,
                "run": during, "run_exit": run.returncode, "run_output": out.strip()[-200:]}
    finally:
        client.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--lines", type=int, default=100_000)
    parser.add_argument("--thread-seconds", type=float, default=2.0)
    parser.add_argument("--live", action="store_true", help="also measure a running machine")
    parser.add_argument("--live-only", action="store_true", help="only the running machine (--live)")
    parser.add_argument("--runs", type=int, default=1, help="--live: trajectories, one after another")
    parser.add_argument("--foxglove", metavar="URL", default="",
                        help="--live: a Foxglove client streaming every channel of this live view "
                             "(`./pkm up --foxglove`: ws://127.0.0.1:8765) for the whole run")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    viewer = None
    if args.foxglove and (args.live or args.live_only):
        from bench_ros import start_foxglove_client

        viewer = start_foxglove_client(args.foxglove, output=subprocess.DEVNULL)
        time.sleep(3.0)  # connected and subscribed to every channel
    try:
        return _run(args, viewer)
    finally:
        if viewer is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(viewer.pid, signal.SIGINT)
            viewer.wait(20)


def _run(args: argparse.Namespace, viewer: Any) -> int:
    geometry = machine.load_machine(None)
    watchdog = machine.watchdog_config(geometry.thresholds)
    budget = controller_core.ControllerConfig().intake_points_per_period
    result: dict[str, Any] = {"load_average": os.getloadavg(), "python": sys.version.split()[0],
                              "viewer": bool(viewer)}
    if args.live_only:
        result["live"] = [bench_live(args.points) for _ in range(args.runs)]
        result["live_program"] = [bench_live_program(args.lines) for _ in range(args.runs)]
        print(json.dumps(result) if args.json else json.dumps(result, indent=1))
        return 0
    result |= {
        "decode": bench_decode(args.points, budget),
        "check": bench_check(geometry, watchdog),
        "worker_thread": bench_worker_thread(geometry, watchdog, args.thread_seconds),
        "intake": bench_intake(geometry, watchdog, args.points, budget),
        "first_motion": bench_first_motion(geometry, watchdog, args.lines),
    }
    if args.live:
        result["live"] = [bench_live(args.points) for _ in range(args.runs)]
        result["live_program"] = [bench_live_program(args.lines) for _ in range(args.runs)]
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"Python {result['python']}, load average " + " ".join(f"{v:.1f}" for v in result["load_average"]))
    print(json.dumps({k: v for k, v in result.items() if k not in ("load_average", "python")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
