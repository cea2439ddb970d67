"""Verbs that run or drive the machine: up, move, run, watch, demo, halt, enable, reset.

Heavy imports (rclpy, the launcher, numpy) happen inside main(), so that `./pkm --help` is fast.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import re
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pkm_controller import errors
from pkm_controller.cli.verb import Verb

NODE_CHOICES = ("controller", "watchdog", "plant", "aggregator", "recorder")
DEFAULT_CHORD_TOLERANCE_MM = 0.01
"""Default of `run --chord-tolerance-mm` (part_program.DEFAULT_CHORD_TOLERANCE, in mm)."""
_EXIT_USAGE = 2  # cli/main.py's EXIT_USAGE
_EXIT_INPUT = 4  # cli/main.py's EXIT_INPUT: a dry run of a program that cannot run
_STATUS_NAMES = {0: "OK", 1: "REFUSED_NON_FINITE", 2: "REFUSED_FRAME", 3: "REFUSED_STALE",
                 4: "REFUSED_OUTSIDE_WORKSPACE", 5: "REFUSED_UNREACHABLE", 6: "REFUSED_JOINT_LIMIT",
                 7: "REFUSED_SINGULARITY", 8: "REFUSED_DISABLED", 9: "HALTED_BY_WATCHDOG", 10: "FAULT"}
_MODE_NAMES = {0: "DISABLED", 1: "HOLD", 2: "SETPOINT", 3: "TRAJECTORY", 4: "HALTED", 5: "FAULT"}
_WATCHDOG_NAMES = {-1: "INVALID_INPUT", 0: "OK", 1: "DECELERATE_APPROACHING", 2: "HALT", 5: "JOINT_BOUND",
                   6: "DECELERATE_LEAVING", 7: "STALE_INPUT"}


def _finite(value: str) -> float:
    """argparse type: a float; NaN and inf are accepted here so that the controller refuses them
    with its own status (the point of the refusal tests), not the parser."""
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None


def _rate(value: str) -> float:
    """A control rate from the command line: a finite number of Hz in [1, 5000]."""
    rate = _finite(value)
    if not 1.0 <= rate <= 5000.0:
        raise argparse.ArgumentTypeError(f"{value} Hz: the control rate must be within [1, 5000] Hz")
    return rate


def _client(name: str, streams: tuple[str, ...] | None = None, aggregated: bool = False) -> Any:
    """A MachineClient; streams = None subscribes to every stream (watch), ("state",) to the
    controller state only (move, run, demo: what they follow, and nothing more to process)."""
    try:
        from pkm_controller.machine_client import MachineClient
    except ImportError as error:  # no rclpy or no pkm_interfaces build
        raise errors.RosEnvironmentError(f"ROS environment missing: {error}") from None
    if streams is None:
        return MachineClient(name, aggregated=aggregated)
    return MachineClient(name, streams=streams, aggregated=aggregated)


def _wait_machine(client: Any, timeout_s: float) -> None:
    if not client.wait_ready(timeout_s, keys=("state",)):
        raise errors.CommandTimeout(
            f"no controller state within {timeout_s:g} s: is the machine up (./pkm up)?")


def _print_result(result: Any, what: str) -> int:
    state = result.state
    if result.outcome == "arrived":
        pose = ", ".join(f"{v:.6f}" for v in state.feedback_tool)
        err = max(abs(float(v)) for v in state.error_positions)
        print(f"{what}: arrived at ({pose}) (m, m, rad) in {result.elapsed_s:.2f} s; "
              f"max joint error {err:.2e} m")
        return 0
    if result.outcome == "timeout":
        raise errors.CommandTimeout(f"{what}: no arrival within the timeout ({result.reason})")
    print(f"{what}: {result.outcome}: {_STATUS_NAMES.get(result.status, result.status)}: {result.reason}")
    return 1


# --- up ------------------------------------------------------------------------------------------

class UpVerb(Verb):
    name = "up"
    help = "bring up the simulated machine (controller, watchdog, plant, aggregator, recorder) until Ctrl-C"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--machine", default="", help="machine YAML file (default: config/machine.yaml)")
        parser.add_argument("--only", nargs="+", choices=NODE_CHOICES, default=(), metavar="NODE",
                            help="start only these nodes (e.g. plant on one host, controller watchdog "
                                 "on another of the same DDS domain)")
        parser.add_argument("--single-process", action="store_true",
                            help="controller, watchdog and plant in one process (one executor)")
        parser.add_argument("--run-name", default="run", help="name of the recorded bag")
        parser.add_argument("--bag", default="", help="bag path (default bags/<UTC time>_<run name>.mcap)")
        parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
        parser.add_argument("--ready-timeout", type=float, default=20.0, help="seconds to wait for the nodes")
        parser.add_argument("--rate", type=_rate, default=None, metavar="HZ",
                            help="control rate of the whole machine, Hz (default: the nodes' parameter "
                                 "files, 500 Hz)")
        parser.add_argument("--realtime-priority", type=int, default=None, choices=range(100), metavar="N",
                            help="SCHED_FIFO priority of the control loops, 1-99, 0 = normal scheduling "
                                 "(default: the nodes' parameter, 50; without root or CAP_SYS_NICE the "
                                 "loops say so and run unprioritised)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.launcher import Launcher, LaunchOptions

        options = LaunchOptions(machine_file=args.machine, only=args.only,
                                single_process=args.single_process, record=not args.no_record,
                                run_name=args.run_name, bag_path=args.bag, rate_hz=args.rate,
                                realtime_priority=args.realtime_priority)
        # The handler only records the signal: anything that takes a lock (threading.Event.set)
        # can deadlock when the signal lands while the main thread holds that lock. SIGTERM is
        # turned into the same clean stop as Ctrl-C.
        stop_signals: list[int] = []
        signal.signal(signal.SIGTERM, lambda signum, _frame: stop_signals.append(signum))
        launcher = Launcher(options)
        try:
            for child in launcher.start():
                print(f"started {child.name} (pid {child.pid}): {' '.join(child.nodes)}", flush=True)
            launcher.wait_ready(args.ready_timeout)
            print("machine up" + (f"; recording to {launcher.bag_path}" if launcher.bag_path else "")
                  + "; Ctrl-C to stop", flush=True)
            signal.signal(signal.SIGINT, lambda signum, _frame: stop_signals.append(signum))
            while not stop_signals:
                dead = [c for c in launcher.children if not c.running()]
                if dead:
                    for child in dead:
                        print(f"{child.name} (pid {child.pid}) exited with code {child.popen.returncode}",
                              file=sys.stderr)
                    break
                time.sleep(0.2)
        except KeyboardInterrupt:
            stop_signals.append(signal.SIGINT)  # Ctrl-C before the machine was up
        finally:
            codes = launcher.stop()
            print("stopped: " + ", ".join(f"{name} (exit {code})" for name, code in codes.items()),
                  flush=True)
            if launcher.bag_path:
                print(f"bag: {launcher.bag_path}")
        return 0 if stop_signals else 1


# --- move, run -----------------------------------------------------------------------------------

class MoveVerb(Verb):
    name = "move"
    help = "send one tool setpoint X Y BETA (m, m, rad) and wait until it arrives or is refused"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("x", type=_finite, help="x, m")
        parser.add_argument("y", type=_finite, help="y, m")
        parser.add_argument("beta", type=_finite, help="beta, rad (degrees with --deg)")
        parser.add_argument("--feed", type=float, default=0.0, help="feed, m/s (0 = controller default)")
        parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for arrival")
        parser.add_argument("--deg", action="store_true", help="BETA in degrees")
        parser.add_argument("--frame", default="pkm_base", help=argparse.SUPPRESS)

    def main(self, args: argparse.Namespace) -> int:
        beta = math.radians(args.beta) if args.deg else args.beta
        client = _client("pkm_move", streams=("state",))
        try:
            _wait_machine(client, min(10.0, args.timeout))
            stamp = client.send_setpoint(args.x, args.y, beta, feed=args.feed, frame_id=args.frame)
            return _print_result(client.wait_result(stamp, args.timeout), "move")
        finally:
            client.close()


MAX_TRAJECTORY_POINTS = 500
"""Most waypoints streamed as one ToolTrajectory: the controller checks every waypoint of a
trajectory within one control period when it arrives, so a longer blended run is sent in pieces
of this many (an exact stop between pieces)."""


def _blended_runs(steps: list[Any], max_points: int = MAX_TRAJECTORY_POINTS) -> list[list[Any]]:
    """Split a program into runs: a dwell or a pause alone; else moves up to and including the
    first one that does not blend into the next (G61; an arc's inner points always blend), so that
    each run of G64 moves (or of an arc's segments) is one trajectory of at most max_points."""
    runs: list[list[Any]] = []
    current: list[Any] = []
    for step in steps:
        if step.kind in ("dwell", "pause"):
            if current:
                runs.append(current)
                current = []
            runs.append([step])
            continue
        current.append(step)
        if not step.blend or len(current) >= max_points:
            runs.append(current)
            current = []
    if current:
        runs.append(current)
    return runs


def _run_label(run: list[Any]) -> str:
    first, last = run[0], run[-1]
    if first.line == last.line:
        label = f"line {first.line} ({first.text.strip()})"
        return label + (f" ({len(run)} arc segments)" if len(run) > 1 else "")
    moves = 1 + sum(1 for a, b in itertools.pairwise(run) if a.line != b.line)
    segments = f", {len(run)} points" if len(run) != moves else ""
    return f"lines {first.line}-{last.line} (blended, {moves} moves{segments})"


def _no_pause(step: Any) -> None:
    print(f"line {step.line} ({step.text.strip()}): program pause: not waiting", flush=True)


def run_program(client: Any, steps: list[Any], timeout_s: float, verbose: bool = True,
                pause: Callable[[Any], None] = _no_pause) -> tuple[int, str]:
    """Stream a part program: a dwell waits; a pause (M0/M1) calls pause(step) (which waits for
    the user, or says why not); a move under G61 is one setpoint that must arrive before the
    next; a run of moves under G64, or an arc's segments, goes as one ToolTrajectory (its corners
    blended by the controller) that must arrive. The timeout does not count the time paused.
    Returns (exit code, verdict)."""
    t0 = time.monotonic()
    paused_s = 0.0
    runs = _blended_runs(steps)
    done = 0
    for run in runs:
        first, last = run[0], run[-1]
        done += len(run)
        label = _run_label(run)
        if first.kind == "dwell":
            if verbose:
                print(f"[{done}/{len(steps)}] {label}: dwell {first.dwell_s:g} s", flush=True)
            time.sleep(first.dwell_s)
            continue
        if first.kind == "pause":
            t_pause = time.monotonic()
            pause(first)
            paused_s += time.monotonic() - t_pause
            continue
        remaining = timeout_s - (time.monotonic() - t0 - paused_s)
        if remaining <= 0:
            raise errors.CommandTimeout(f"program timeout of {timeout_s:g} s reached at {label}")
        # A rapid asks for more than any feed: the controller clamps it to its maximum.
        feeds = [1e3 if step.kind == "rapid" else step.feed for step in run]
        if len(run) == 1:
            stamp = client.send_setpoint(first.x, first.y, first.beta, feed=feeds[0])
        else:
            stamp = client.send_trajectory([(0.0, step.x, step.y, step.beta, feed)
                                            for step, feed in zip(run, feeds, strict=True)])
        result = client.wait_result(stamp, remaining)
        if result.outcome == "timeout":
            raise errors.CommandTimeout(f"{label}: no arrival within the timeout ({result.reason})")
        if not result.ok:
            where = label
            match = re.match(r"waypoint (\d+): ", result.reason)
            if match and len(run) > 1:  # name the program line of the refused waypoint
                bad = run[int(match.group(1))]
                where = f"line {bad.line} ({bad.text.strip()})"
            return 1, (f"{where}: {result.outcome}: {_STATUS_NAMES.get(result.status, result.status)}: "
                       f"{result.reason}")
        if verbose:
            print(f"[{done}/{len(steps)}] {label}: arrived ({last.x:.4f}, {last.y:.4f}, {last.beta:.4f}) "
                  f"in {result.elapsed_s:.2f} s", flush=True)
    return 0, f"program done: {len(steps)} steps in {time.monotonic() - t0:.1f} s"


def _start_pose(client: Any) -> tuple[float, float, float]:
    state = client.get("state")
    return (float(state.reference_tool[0]), float(state.reference_tool[1]), float(state.reference_tool[2]))


def controller_limits() -> tuple[Any, Any]:
    """(trajectory.LimiterConfig, safety.WatchdogConfig) of the controller's parameter file
    (config/controller.yaml; the defaults for what it does not give): the limits a dry run
    estimates with and the thresholds the controller checks setpoints against."""
    import yaml

    from pkm_controller.machine import default_machine_path
    from pkm_controller.safety import WatchdogConfig
    from pkm_controller.trajectory import LimiterConfig

    path = default_machine_path().parent / "controller.yaml"
    params: dict[str, Any] = {}
    if path.is_file():
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
            params = dict(data["pkm_controller"]["ros__parameters"])
        except (OSError, yaml.YAMLError, KeyError, TypeError) as error:
            raise errors.ConfigError(f"{path}: cannot read the controller parameters: {error}") from None
    limiter_keys = ("max_feed", "default_feed", "max_accel", "max_beta_rate", "max_beta_accel",
                    "blend_tolerance")
    watchdog_keys = ("decelerate_threshold", "halt_threshold", "leaving_multiplier")
    try:
        limiter = LimiterConfig(**{k: float(params[k]) for k in limiter_keys if k in params})
        watchdog = WatchdogConfig(**{k: float(params[k]) for k in watchdog_keys if k in params})
    except (TypeError, ValueError) as error:
        raise errors.ConfigError(f"{path}: {error}") from None
    return limiter, watchdog


def _pause_for_user(no_pause: bool) -> Callable[[Any], None]:
    """M0/M1 in `./pkm run`: wait for Enter on a terminal; else say why not and go on."""
    def pause(step: Any) -> None:
        where = f"line {step.line} ({step.text.strip()})"
        if no_pause or not sys.stdin.isatty():
            why = "--no-pause" if no_pause else "standard input is not a terminal"
            print(f"{where}: program pause: not waiting ({why})", flush=True)
            return
        try:
            input(f"{where}: program paused; press Enter to continue ")
        except EOFError:
            print(f"{where}: program pause: end of input, going on", flush=True)
    return pause


class RunVerb(Verb):
    name = "run"
    help = "stream a part program (CSV of waypoints or LinuxCNC G-code) to the machine, or check it"
    description = ("Stream a part program to the machine: every point of the expanded path is checked "
                   "(useful workspace, beta range, margins) before motion starts. With --dry-run, "
                   "parse, expand and check it without a machine and report lines, moves, path "
                   "length, bounding box, estimated duration, words without effect and the first "
                   "error (exit 0: it can run, 4: it cannot).")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("file", help="part program: .csv, .ngc, .gcode, .nc, .tap")
        parser.add_argument("--timeout", type=float, default=300.0,
                            help="seconds for the whole program (pauses not counted)")
        parser.add_argument("--dry-run", action="store_true",
                            help="parse, expand and check the program without a machine (no ROS)")
        parser.add_argument("--json", action="store_true", help="with --dry-run: one JSON object")
        parser.add_argument("--ignore-z", action="store_true",
                            help="accept Z words (2D contour programs): Z-only moves are skipped")
        parser.add_argument("--chord-tolerance-mm", type=float, default=DEFAULT_CHORD_TOLERANCE_MM,
                            help="largest distance between an arc and its segments, mm")
        parser.add_argument("--machine", default="",
                            help="machine file the controller runs (default config/machine.yaml): "
                                 "workspace, beta range, thresholds, work offsets")
        parser.add_argument("--start", nargs=3, type=float, metavar=("X", "Y", "BETA"),
                            help="with --dry-run: start pose, m m rad (default: the centre of the "
                                 "useful workspace, beta 0, where the simulated machine starts)")
        parser.add_argument("--no-pause", action="store_true", help="do not wait for the user at M0/M1")
        parser.add_argument("--no-block-delete", action="store_true",
                            help="run lines that start with '/' (block delete off)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import program_check
        from pkm_controller.machine import load_machine, load_work_offsets
        from pkm_controller.part_program import GcodeOptions, read_part_program

        if args.json and not args.dry_run:
            print("pkm run: error: --json needs --dry-run", file=sys.stderr)
            return _EXIT_USAGE
        if not Path(args.file).is_file():
            raise errors.InputError(f"{args.file}: no such file")
        machine_file = args.machine or None
        geometry = load_machine(machine_file)
        options = GcodeOptions(ignore_z=args.ignore_z, chord_tolerance=args.chord_tolerance_mm * 1e-3,
                               block_delete=not args.no_block_delete,
                               work_offsets=load_work_offsets(machine_file))
        limiter, watchdog = controller_limits()
        if args.dry_run:
            ws = geometry.workspace
            start = (tuple(args.start) if args.start is not None
                     else (ws.center[0], ws.center[1], 0.0) if ws is not None else (0.0, 0.0, 0.0))
            program = read_part_program(args.file, start, options)
            report = program_check.dry_run(program, geometry, watchdog, limiter, start)
            print(json.dumps(report.as_json()) if args.json else program_check.format_report(report))
            return 0 if report.ok else _EXIT_INPUT
        # Parse once before touching ROS, so that a bad line is reported at once (naming it);
        # the second parse below starts from the machine's actual pose.
        first = read_part_program(args.file, (0.0, 0.0, 0.0), options)
        if first.error is not None:
            raise first.error
        client = _client("pkm_run", streams=("state",))
        try:
            _wait_machine(client, 10.0)
            program = read_part_program(args.file, _start_pose(client), options)
            if program.error is not None:
                raise program.error
            steps = list(program.steps)
            refusal = program_check.check_path(steps, geometry, watchdog)
            if refusal is not None:
                print(f"line {refusal.step.line} ({refusal.step.text.strip()}): refused before motion: "
                      f"{refusal.message}")
                return 1
            for word in program.ignored:
                print(f"accepted without effect: {word.word}: {word.reason} "
                      f"(first on line {word.first_line}, {word.count}x)")
            for note in program.notes:
                print(f"note: {note}")
            code, verdict = run_program(client, steps, args.timeout, pause=_pause_for_user(args.no_pause))
            print(verdict)
            return code
        finally:
            client.close()


# --- halt, enable, reset -------------------------------------------------------------------------

def _service_verdict(what: str, response: Any) -> int:
    if response is None:
        raise errors.CommandTimeout(f"{what}: service not available (is the machine up?)")
    print(f"{what}: {'ok' if response.success else 'refused'}: {response.message}")
    return 0 if response.success else 1


class HaltVerb(Verb):
    name = "halt"
    help = "stop motion with a controlled deceleration and hold"

    def main(self, args: argparse.Namespace) -> int:
        client = _client("pkm_halt", streams=())
        try:
            return _service_verdict("halt", client.halt())
        finally:
            client.close()


class EnableVerb(Verb):
    name = "enable"
    help = "enable (or with --off disable) motion"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--off", action="store_true", help="disable motion (hold)")

    def main(self, args: argparse.Namespace) -> int:
        client = _client("pkm_enable", streams=())
        try:
            return _service_verdict("enable", client.enable(not args.off))
        finally:
            client.close()


class ResetVerb(Verb):
    name = "reset"
    help = "clear latched faults of the plant and the controller"

    def main(self, args: argparse.Namespace) -> int:
        client = _client("pkm_reset", streams=())
        try:
            plant, controller = client.reset_faults()
            code = _service_verdict("plant reset", plant) if plant is not None else 0
            return max(code, _service_verdict("controller reset", controller))
        finally:
            client.close()


# --- watch ---------------------------------------------------------------------------------------

_LEVEL_STYLE = {0: "green", 1: "yellow", 2: "red", 3: "magenta"}
_LEVEL_NAME = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def _watchdog_level(status: int) -> int:
    return {0: 0, 1: 1, 6: 1, 5: 1, 2: 2, -1: 2, 7: 3}.get(status, 2)


def aggregated_tree(aggregated: dict[str, Any]) -> Any:
    """A rich Tree of the /diagnostics_agg statuses (by name, full paths such as
    /PKM/Controller/control loop), each path segment a branch with its level and message; the
    root shows the top-level state (diagnostic_aggregator's rule over every item)."""
    from rich.text import Text
    from rich.tree import Tree

    from pkm_controller.conversions import diagnostic_level
    from pkm_controller.diagnostic_analyzers import toplevel_level

    levels = {name: diagnostic_level(status.level) for name, status in aggregated.items()}
    top = toplevel_level(list(levels.values()))
    root = Tree(Text.assemble("/diagnostics_agg  ", (_LEVEL_NAME[top], _LEVEL_STYLE[top]),
                              "" if aggregated else "  (no aggregator: is pkm_diagnostic_aggregator up?)"))
    branches: dict[str, Any] = {"": root}
    for name in sorted(aggregated, key=lambda n: [part for part in n.split("/") if part]):
        parts = [part for part in name.split("/") if part]
        for depth in range(1, len(parts) + 1):
            path = "/".join(parts[:depth])
            if path in branches:
                continue
            status = aggregated.get("/" + path)
            if status is None:
                label = Text(parts[depth - 1])
            else:
                level = levels["/" + path]
                label = Text.assemble(parts[depth - 1], "  ",
                                      (_LEVEL_NAME.get(level, str(level)), _LEVEL_STYLE.get(level, "red")),
                                      "  ", status.message)
            branches[path] = branches["/".join(parts[:depth - 1])].add(label)
    return root


def render_tables(client: Any, side_by_side: bool = True) -> Any:
    """A rich renderable of the machine's live state (margins, joints, controller, diagnostics)
    with the aggregated diagnostics tree beside it (below it when not side_by_side)."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    from pkm_controller.conversions import diagnostic_level

    def cell(value: float, fmt: str = "{:.4f}") -> str:
        return fmt.format(value) if math.isfinite(value) else str(value)

    margins = Table(title="singularity margins (dimensionless)", expand=True)
    for col in ("source", "status", "scale", "margin", "binding", "lambda_1", "lambda_2", "m_a", "m_b",
                "x [m]", "y [m]", "beta [rad]"):
        margins.add_column(col)
    for key in ("commanded", "measured"):
        m = client.get(key)
        if m is None:
            margins.add_row(key, Text("no data", style="magenta"))
            continue
        style = _LEVEL_STYLE[_watchdog_level(int(m.status))]
        margins.add_row(key, Text(_WATCHDOG_NAMES.get(int(m.status), str(m.status)), style=style),
                        cell(m.velocity_scale, "{:.2f}"), Text(cell(m.margin), style=style), m.binding,
                        cell(m.lambda_1), cell(m.lambda_2), cell(m.m_a), cell(m.m_b),
                        cell(m.x), cell(m.y), cell(m.beta))
    joints = Table(title="/joint_states", expand=True)
    for col in ("joint", "position [m]", "velocity [m/s]", "effort [N]", "reference [m]", "error [m]"):
        joints.add_column(col)
    js, state = client.get("joints"), client.get("state")
    if js is not None:
        for i, name in enumerate(js.name):
            ref = f"{state.reference_positions[i]:.6f}" if state is not None else "-"
            err = f"{state.error_positions[i]:.2e}" if state is not None else "-"
            joints.add_row(name, cell(js.position[i], "{:.6f}"), cell(js.velocity[i], "{:.4f}"),
                           cell(js.effort[i], "{:.2f}") if i < len(js.effort) else "-", ref, err)
    controller = Table(title="controller", expand=True)
    for col in ("mode", "status", "reason", "reference (x, y, beta)", "goal", "arrived"):
        controller.add_column(col)
    if state is not None:
        level = 2 if state.status == 10 else (1 if state.status != 0 else 0)
        controller.add_row(_MODE_NAMES.get(state.mode, str(state.mode)),
                           Text(_STATUS_NAMES.get(state.status, str(state.status)),
                                style=_LEVEL_STYLE[level]),
                           state.reason, ", ".join(f"{v:.4f}" for v in state.reference_tool),
                           ", ".join(f"{v:.4f}" for v in state.goal_tool), str(state.arrived))
    diag = Table(title="/diagnostics", expand=True)
    for col in ("name", "level", "message", "hardware_id"):
        diag.add_column(col)
    with client._lock:
        statuses = sorted(client.diagnostics.items())
    for name, status in statuses:
        level = diagnostic_level(status.level)
        diag.add_row(name, Text(_LEVEL_NAME.get(level, str(level)), style=_LEVEL_STYLE.get(level, "red")),
                     status.message, status.hardware_id)
    tables = Group(controller, margins, joints, diag)
    with client._lock:
        aggregated = dict(getattr(client, "aggregated", {}))
    tree = aggregated_tree(aggregated)
    if not side_by_side:
        return Group(tables, tree)
    from rich.table import Table as Grid

    layout = Grid.grid(expand=True)
    layout.add_column(ratio=3)
    layout.add_column(ratio=2)
    layout.add_row(tables, tree)
    return layout


class WatchVerb(Verb):
    name = "watch"
    help = "live terminal table of margins, joint states and diagnostics, beside the aggregated tree"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--once", action="store_true", help="print one snapshot and exit")
        parser.add_argument("--rate", type=float, default=5.0, help="refresh rate, Hz")
        parser.add_argument("--wait", type=float, default=3.0, help="seconds to gather data first (--once)")

    def main(self, args: argparse.Namespace) -> int:
        from rich.console import Console
        from rich.live import Live

        client = _client("pkm_watch", aggregated=True)
        try:
            console = Console()
            wide = console.width >= 160  # the tree beside the tables; below them on a narrow terminal
            if args.once:
                # Diagnostics come at ~1 Hz: gather a little before the snapshot.
                client.wait_for(lambda: client.get("joints") is not None and len(client.diagnostics) >= 3,
                                args.wait)
                time.sleep(min(1.2, args.wait))
                console.print(render_tables(client, side_by_side=wide))
                return 0 if client.get("joints") is not None else 1
            with Live(render_tables(client, wide), console=console, refresh_per_second=args.rate) as live:
                while True:
                    time.sleep(1.0 / args.rate)
                    live.update(render_tables(client, console.width >= 160))
        finally:
            client.close()


# --- demo ----------------------------------------------------------------------------------------

class DemoVerb(Verb):
    name = "demo"
    help = "bring the machine up, run the demo part program, shut down, print a summary and plots"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--program", default="", help="part program (default config/demo_part.ngc)")
        parser.add_argument("--timeout", type=float, default=180.0, help="seconds for the program")
        parser.add_argument("--no-plot", action="store_true", help="skip the figures")
        parser.add_argument("--verbose", action="store_true", help="show the nodes' output")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.summary import format_summary, summarise_bag
        from pkm_controller.launcher import CONFIG_DIR, Launcher, LaunchOptions
        from pkm_controller.part_program import load_part_program

        program = Path(args.program) if args.program else CONFIG_DIR / "demo_part.ngc"
        if not program.is_file():
            raise errors.InputError(f"{program}: no such part program")
        launcher = Launcher(LaunchOptions(run_name="demo", quiet=not args.verbose))
        code, verdict = 1, "not run"
        try:
            for child in launcher.start():
                print(f"started {child.name} (pid {child.pid})", flush=True)
            launcher.wait_ready(30.0)
            print(f"machine up; recording to {launcher.bag_path}", flush=True)
            client = _client("pkm_demo", streams=("state",))
            try:
                _wait_machine(client, 15.0)
                steps = load_part_program(str(program), _start_pose(client))
                print(f"running {program} ({len(steps)} steps)", flush=True)
                code, verdict = run_program(client, steps, args.timeout, verbose=False)
            finally:
                client.close()
        finally:
            codes = launcher.stop()
            print("stopped: " + ", ".join(f"{n} (exit {c})" for n, c in codes.items()), flush=True)
        print(verdict)
        bag = launcher.bag_path
        if not bag or not Path(bag).is_file():
            raise errors.BagError(f"the recorder did not leave a bag (path: {bag})")
        print(format_summary(summarise_bag(bag)))
        print(f"bag: {bag}")
        if not args.no_plot:
            try:
                from pkm_controller.bag import plot as bag_plot
            except ImportError as error:
                print(f"plots skipped: {error}")
            else:
                for figure in bag_plot.plot_bag(bag):
                    print(f"figure: {figure}")
        return code
