"""Streaming a part program to the machine (`./pkm run`, `./pkm demo`), and the controller limits
a dry run estimates with.

A move under G61 is one ToolSetpoint that must arrive before the next; a run of moves under G64,
or an arc's segments, goes as one ToolTrajectory (its corners blended by the controller) of at
most MAX_TRAJECTORY_POINTS, the program's first one of at most FIRST_TRAJECTORY_POINTS so that
motion starts at once; a longer run goes in pieces, each sent once the controller has taken the
one before and starting at its last waypoint, so that the controller continues the motion
through it (no stop between pieces); a dwell waits; a pause (M0/M1) asks the user or says why not.
The controller state is watched throughout (also during dwells): a latched halt, a fault or a
refusal ends the run at once, naming the program line of the current or refused waypoint.
Poses are (x m, y m, beta rad), feeds m/s, times s.
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

from pkm_controller import errors
from pkm_controller.kinematics import Thresholds
from pkm_controller.part_program import ProgramStep
from pkm_controller.safety import CommandStatus, WatchdogConfig
from pkm_controller.trajectory import LimiterConfig

if TYPE_CHECKING:
    from pkm_controller.machine_client import MachineClient, MoveResult

MAX_TRAJECTORY_POINTS = 2000
"""Most waypoints streamed as one ToolTrajectory; a longer blended run goes in pieces of this
many, each sent when the controller has taken the one before, starting at that one's last
waypoint: the controller then continues the motion through it (a ToolTrajectory that starts at
the last waypoint of the one being executed is appended to it). The controller checks a
trajectory's waypoints intake_points_per_period (50) per period: 2000 take 40 periods (80 ms at
500 Hz) while the piece before is executed; far below its max_trajectory_points (100 000)."""

FIRST_TRAJECTORY_POINTS = 50
"""Most waypoints of the program's first ToolTrajectory: the controller takes them within the
period they arrive in, so motion starts as soon as the program has been checked."""

WAYPOINT_TIME_STEP_S = 1e-6
"""Spacing (s) of the time_from_start of the waypoints sent: a program has no times (each
waypoint goes as soon as the one before is reached), but a ToolTrajectory's times must increase
strictly; 1 us apart never holds the machine back."""

RAPID_FEED = 1e3
"""Feed (m/s) sent for a rapid (G0): more than any feed, so that the controller clamps it to its
maximum."""

_WATCH_PERIOD_S = 0.02
"""How often (s) a dwell looks at the controller state for a halt or a fault."""


def blended_runs(steps: Sequence[ProgramStep], max_points: int = MAX_TRAJECTORY_POINTS,
                 first_points: int | None = None) -> Iterator[list[ProgramStep]]:
    """Split a program into runs, one after another (a generator: the first run is ready before
    the rest of a long program is split): a dwell or a pause alone; else moves up to and
    including the first one that does not blend into the next (G61; an arc's inner points always
    blend), so that each run of G64 moves (or of an arc's segments) is one trajectory of at most
    max_points; the program's first run of moves at most first_points (None: max_points)."""
    current: list[ProgramStep] = []
    limit = max_points if first_points is None else min(first_points, max_points)
    for step in steps:
        if step.kind in ("dwell", "pause"):
            if current:
                yield current
                limit = max_points
                current = []
            yield [step]
            continue
        current.append(step)
        if not step.blend or len(current) >= limit:
            limit = max_points
            yield current
            current = []
    if current:
        yield current


def continues_into(run: Sequence[ProgramStep], following: Sequence[ProgramStep] | None) -> bool:
    """Whether a run of moves was cut by the size of a piece and the following run goes on with
    the same blended motion: its last step blends and the following run is motion too (a run
    ended by an exact stop, a dwell or a pause is not continued)."""
    if following is None or len(run) < 2 or not run[-1].blend:
        return False
    return run[-1].kind not in ("dwell", "pause") and following[0].kind not in ("dwell", "pause")


def _run_label(run: list[ProgramStep]) -> str:
    """The program lines of a run, as the progress and the verdict name them."""
    first, last = run[0], run[-1]
    if first.line == last.line:
        label = f"line {first.line} ({first.text.strip()})"
        return label + (f" ({len(run)} arc segments)" if len(run) > 1 else "")
    moves = 1 + sum(1 for a, b in itertools.pairwise(run) if a.line != b.line)
    segments = f", {len(run)} points" if len(run) != moves else ""
    return f"lines {first.line}-{last.line} (blended, {moves} moves{segments})"


def step_at(run: Sequence[ProgramStep], start: tuple[float, float, float],
            pose: tuple[float, float, float]) -> ProgramStep:
    """The step of a run whose segment (from the previous point, the first from start) passes
    nearest to pose (x m, y m, beta rad): the waypoint the machine was going to when it stopped.
    Distances in (x, y, beta) with beta in rad as metres, as the limiter's path metric nearly."""
    best, best_distance = run[0], math.inf
    previous = start
    for step in run:
        target = (step.x, step.y, step.beta)
        distance = _distance_to_segment(pose, previous, target)
        if distance < best_distance:
            best, best_distance = step, distance
        previous = target
    return best


def _distance_to_segment(p: tuple[float, float, float], a: tuple[float, float, float],
                         b: tuple[float, float, float]) -> float:
    ab = [bi - ai for ai, bi in zip(a, b, strict=True)]
    ap = [pi - ai for ai, pi in zip(a, p, strict=True)]
    length2 = sum(v * v for v in ab)
    along = sum(u * v for u, v in zip(ab, ap, strict=True))
    f = 0.0 if length2 == 0.0 else min(1.0, max(0.0, along / length2))
    return math.dist(p, [ai + f * v for ai, v in zip(a, ab, strict=True)])


def _where(step: ProgramStep) -> str:
    return f"line {step.line} ({step.text.strip()})"


def _stopped_verdict(where: str, result: MoveResult) -> tuple[int, str]:
    from pkm_controller.cli.api.client import result_exit_code

    return (result_exit_code(result),
            f"{where}: {result.outcome}: {CommandStatus.label_of(result.status)}: {result.reason}")


def _say_not_pausing(step: ProgramStep) -> None:
    print(f"line {step.line} ({step.text.strip()}): program pause: not waiting", flush=True)


def run_program(client: MachineClient, steps: list[ProgramStep], timeout_s: float, verbose: bool = True,
                pause: Callable[[ProgramStep], None] = _say_not_pausing) -> tuple[int, str]:
    """Stream a part program: a dwell waits; a pause (M0/M1) calls pause(step) (which waits for
    the user, or says why not); a move under G61 is one setpoint that must arrive before the
    next; a run of moves under G64, or an arc's segments, goes as one ToolTrajectory (its corners
    blended by the controller) that must arrive. The timeout (s) does not count the time paused.
    Returns (exit code, verdict): a halt or a fault of the machine (also during a dwell or
    before the first move) or a refusal ends the run at once, naming the program line
    (cli/api/client.result_exit_code gives the code)."""
    t0 = time.monotonic()
    paused_s = 0.0
    runs = blended_runs(steps, first_points=FIRST_TRAJECTORY_POINTS)
    done = 0
    joint: ProgramStep | None = None  # the last waypoint of the piece this run continues
    following = next(runs, None)
    while following is not None:
        run, following = following, next(runs, None)
        first, last = run[0], run[-1]
        done += len(run)
        label = _run_label(run)
        stopped = client.stopped()
        if stopped is not None:  # halted or faulted before this run: nothing is sent
            return _stopped_verdict(f"{_where(first)}: not started", stopped)
        if first.kind == "dwell":
            if verbose:
                print(f"[{done}/{len(steps)}] {label}: dwell {first.dwell_s:g} s", flush=True)
            end = time.monotonic() + first.dwell_s
            while (left := end - time.monotonic()) > 0.0:
                time.sleep(min(_WATCH_PERIOD_S, left))
                stopped = client.stopped()
                if stopped is not None:
                    return _stopped_verdict(_where(first), stopped)
            continue
        if first.kind == "pause":
            t_pause = time.monotonic()
            pause(first)
            paused_s += time.monotonic() - t_pause
            continue
        remaining = timeout_s - (time.monotonic() - t0 - paused_s)
        if remaining <= 0:
            raise errors.CommandTimeout(f"program timeout of {timeout_s:g} s reached at {label}")
        sent = run if joint is None else [joint, *run]  # a continuation starts where the piece before ends
        feeds = [RAPID_FEED if step.kind == "rapid" else step.feed for step in sent]
        if joint is not None:
            from_pose = (joint.x, joint.y, joint.beta)
        elif client.get("state") is not None:
            from_pose = start_pose(client)
        else:
            from_pose = (first.x, first.y, first.beta)
        if len(sent) == 1:
            stamp = client.send_setpoint(first.x, first.y, first.beta, feed=feeds[0])
        else:
            stamp = client.send_trajectory([(i * WAYPOINT_TIME_STEP_S, step.x, step.y, step.beta, feed)
                                            for i, (step, feed) in enumerate(zip(sent, feeds, strict=True))])
        continued = continues_into(sent, following)
        result = client.wait_result(stamp, remaining, until_taken=continued)
        if result.outcome == "timeout":
            raise errors.CommandTimeout(f"{label}: no arrival within the timeout ({result.reason})")
        if not (result.ok or result.outcome == "taken"):
            where = label
            index = -1 if result.state is None else int(result.state.refused_index)
            if len(sent) > 1 and 0 <= index < len(sent):  # name the program line of the refused waypoint
                where = _where(sent[index])
            elif len(sent) > 1 and result.state is not None:  # stopped on the way: where it was going
                reference = result.state.reference_tool
                where = _where(step_at(sent, from_pose, (float(reference[0]), float(reference[1]),
                                                         float(reference[2]))))
            return _stopped_verdict(where, result)
        joint = last if continued else None
        if verbose:
            what = "taken, the next piece continues it" if continued else "arrived"
            print(f"[{done}/{len(steps)}] {label}: {what} ({last.x:.4f}, {last.y:.4f}, {last.beta:.4f}) "
                  f"in {result.elapsed_s:.2f} s", flush=True)
    return 0, f"program done: {len(steps)} steps in {time.monotonic() - t0:.1f} s"


def start_pose(client: MachineClient) -> tuple[float, float, float]:
    """The controller's current reference (x m, y m, beta rad): where a program starts from."""
    state = client.get("state")
    return (float(state.reference_tool[0]), float(state.reference_tool[1]), float(state.reference_tool[2]))


def pause_for_user(no_pause: bool) -> Callable[[ProgramStep], None]:
    """The pause of M0/M1 in `./pkm run`: wait for Enter on a terminal; else (no_pause, or standard
    input not a terminal) say why not and go on."""
    def pause(step: ProgramStep) -> None:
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


def controller_limits(thresholds: Thresholds) -> tuple[LimiterConfig, WatchdogConfig]:
    """(trajectory.LimiterConfig, safety.WatchdogConfig): the limits of the controller's parameter
    file (config/controller.yaml; the defaults for what it does not give) that a dry run estimates
    with, and the machine's thresholds (its machine file, as the controller reads them) that setpoints
    are checked against."""
    import yaml

    from pkm_controller.machine import default_machine_path, watchdog_config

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
    try:
        limiter = LimiterConfig(**{k: float(params[k]) for k in limiter_keys if k in params})
    except (TypeError, ValueError) as error:
        raise errors.ConfigError(f"{path}: {error}") from None
    return limiter, watchdog_config(thresholds)
