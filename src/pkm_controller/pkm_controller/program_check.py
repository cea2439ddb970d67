"""Checks and the dry run of a parsed part program: pure, ROS-free (numpy and the core only).

- `check_path`: every point of the expanded path (each move's end, each arc segment's end)
  against safety.check_pose (the useful workspace square, the beta range, reachability, joint
  travel, the margin halt threshold), before any motion: the first failing point is returned with
  its program line. A vectorised screen passes the points that are clearly inside every bound;
  every other point is decided by the scalar check_pose itself, so the verdict and its reason are
  exactly those of the controller's own check.
- `dry_run`: what `./pkm run FILE --dry-run` reports: the number of lines and of moves, the path
  length, the bounding box of (x, y, beta), the estimated duration at the programmed feeds within
  the limiter's limits, the words accepted without effect, and the first error with its line.
- `format_report`: the report as text; `DryRunReport.as_json()` as one JSON object.

The straight segment between two checked points is not sampled: the useful workspace square and
the beta range are convex, so a segment between two points inside them stays inside; the margins
are the design method's (the useful workspace is where they hold over the beta range), and the
watchdog guards them online in any case.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pkm_controller.kinematics import STATUS_CODES, Geometry, Status, Vec3, inverse_kinematics_vec
from pkm_controller.part_program import IgnoredWord, ParsedProgram, ProgramStep
from pkm_controller.safety import Verdict, WatchdogConfig, check_pose, combined_margin_vec
from pkm_controller.trajectory import MIN_FEED, LimiterConfig

# A point is "clearly inside" when it passes the vectorised test by this much (m, rad or
# dimensionless): numpy and the math module may differ in the last bit of a sine or a square
# root, so anything closer to a bound is left to the scalar check_pose.
_CLEAR = 1e-9

_MOTION = ("move", "rapid")
_POSE_FIELDS = tuple(ProgramStep._fields.index(name) for name in ("x", "y", "beta"))


@dataclass(frozen=True)
class PathRefusal:
    """The first point of a program that check_pose refuses: its step (index into the program's
    steps), and the verdict (status and reason)."""

    index: int
    step: ProgramStep
    verdict: Verdict

    @property
    def message(self) -> str:
        return f"{self.verdict.status.name}: {self.verdict.reason}"


def _clearly_ok(geometry: Geometry, watchdog: WatchdogConfig, x: npt.NDArray[np.float64],
                y: npt.NDArray[np.float64], beta: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    """Points that pass every check of check_pose with room to spare (see _CLEAR)."""
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(beta)
    ws = geometry.workspace
    if ws is not None:
        c, s = math.cos(ws.angle), math.sin(ws.angle)
        dx, dy = x - ws.center[0], y - ws.center[1]
        half = 0.5 * ws.side - _CLEAR
        ok &= (np.abs(c * dx + s * dy) <= half) & (np.abs(-s * dx + c * dy) <= half)
    lo, hi = geometry.beta_range
    ok &= (beta >= lo + _CLEAR) & (beta <= hi - _CLEAR)
    if not ok.any():
        return ok
    ik = inverse_kinematics_vec(geometry, np.where(ok, x, 0.0), np.where(ok, y, 0.0),
                                np.where(ok, beta, 0.0))
    ok &= ik.status == STATUS_CODES[Status.OK]
    if geometry.joint_limits is not None:
        for rho, axis in zip((ik.rho1, ik.rho2, ik.rho3), geometry.joint_limits.axes, strict=True):
            ok &= (rho >= axis.lower + _CLEAR) & (rho <= axis.upper - _CLEAR)
    m = ik.margins
    with np.errstate(invalid="ignore"):
        margin = combined_margin_vec(m.lambda_1, m.lambda_2, m.m_a, m.m_b, geometry.thresholds)
        ok &= margin > watchdog.halt_threshold + _CLEAR
    return ok


def check_path(steps: Sequence[ProgramStep], geometry: Geometry,
               watchdog: WatchdogConfig) -> PathRefusal | None:
    """The first move or rapid end point of steps that safety.check_pose refuses, or None when
    every point passes (dwells and pauses hold a pose already checked, or the start pose)."""
    indices = [i for i, step in enumerate(steps) if step.kind in _MOTION]
    if not indices:
        return None
    points = [steps[i] for i in indices]
    # A ProgramStep is a tuple: itemgetter reads a field at C speed (a 220 000-point program:
    # 50 ms instead of 80).
    x, y, beta = (np.fromiter(map(operator.itemgetter(field), points), dtype=np.float64, count=len(points))
                  for field in _POSE_FIELDS)
    clear = _clearly_ok(geometry, watchdog, x, y, beta)
    for j in np.flatnonzero(~clear).tolist():
        step = points[j]
        verdict = check_pose(geometry, step.x, step.y, step.beta, watchdog)
        if not verdict.ok:
            return PathRefusal(indices[j], step, verdict)
    return None


@dataclass(frozen=True)
class DryRunReport:
    """What a dry run found (see the module docstring). moves: program moves (a line's G0, G1,
    G2 or G3; an arc is one move of several points); points: the end points of the expanded path;
    length_m: the tool centre point's path length in (x, y); bbox_min/bbox_max: of (x, y, beta)
    (m, m, rad) over the start pose and every point; duration_s: see `assumptions`;
    error_line/error_message: the first error (a bad line or a refused point), None when the
    program can run."""

    source: str
    lines: int
    moves: int
    points: int
    dwells: int
    dwell_s: float
    pauses: int
    length_m: float
    bbox_min: Vec3
    bbox_max: Vec3
    duration_s: float
    assumptions: str
    ignored: tuple[IgnoredWord, ...]
    notes: tuple[str, ...]
    error_line: int | None
    error_message: str | None

    @property
    def ok(self) -> bool:
        """The program can run: it was read whole and every point passed the check."""
        return self.error_message is None

    def as_json(self) -> dict[str, Any]:
        """The report as the JSON object of `--dry-run --json`."""
        return {
            "lines": self.lines,
            "moves": self.moves,
            "length_m": self.length_m,
            "bbox": {"min": list(self.bbox_min), "max": list(self.bbox_max)},
            "duration_s": self.duration_s,
            "ignored": [{"word": w.word, "reason": w.reason, "first_line": w.first_line, "count": w.count}
                        for w in self.ignored],
            "error": None if self.error_message is None else {"line": self.error_line,
                                                               "message": self.error_message},
        }


def no_motion_problem(program: ParsedProgram) -> str | None:
    """Why a program that was read whole cannot run for want of motion (no move or CSV row at
    all: an empty file, only comments, only dwells), or None. An input error, as a bad line."""
    if program.error is None and not any(step.kind in _MOTION for step in program.steps):
        return (f"{program.source}: the program has no motion (no move in its {program.lines} "
                "lines): nothing to run")
    return None


def dry_run(program: ParsedProgram, geometry: Geometry, watchdog: WatchdogConfig,
            limiter: LimiterConfig, start_pose: Vec3) -> DryRunReport:
    """Count, measure, estimate and check a parsed program that starts at start_pose (m, m,
    rad). The duration is estimated per move at its programmed feed clamped to
    limiter.max_feed (0 = limiter.default_feed; rapids at max_feed), from rest to rest with a
    trapezoidal speed profile of limiter.max_accel along the limiter's scaled path (beta counted
    as the limiter counts it), plus the dwells; pauses (M0/M1) count 0. An error of the program
    (program.error) is reported unless a point before it is refused."""
    steps = program.steps
    motion = [s for s in steps if s.kind in _MOTION]
    n = len(motion)
    x = np.empty(n + 1)
    y = np.empty(n + 1)
    b = np.empty(n + 1)
    x[0], y[0], b[0] = start_pose
    x[1:] = [s.x for s in motion]
    y[1:] = [s.y for s in motion]
    b[1:] = [s.beta for s in motion]
    dwells = [s.dwell_s for s in steps if s.kind == "dwell"]
    pauses = sum(1 for s in steps if s.kind == "pause")
    length = 0.0
    duration = float(sum(dwells))
    moves = 0
    if n:
        dx, dy, db = np.diff(x), np.diff(y), np.diff(b)
        xy = np.hypot(dx, dy)
        length = float(xy.sum())
        requested = np.array([limiter.max_feed if s.kind == "rapid" else s.feed for s in motion])
        feed = np.where(requested > 0.0, np.clip(requested, MIN_FEED, limiter.max_feed),
                        limiter.default_feed)
        k = np.maximum(feed / limiter.max_beta_rate, limiter.max_accel / limiter.max_beta_accel)
        scaled = np.sqrt(xy * xy + (k * db) ** 2)
        # A move is the points of one line (one motion per line; an arc's segments share it).
        line = np.array([s.line for s in motion])
        starts = np.flatnonzero(np.concatenate(([True], line[1:] != line[:-1])))
        moves = int(starts.size)
        distance = np.add.reduceat(scaled, starts)
        v = feed[starts]
        a = limiter.max_accel
        times = np.where(distance <= v * v / a, 2.0 * np.sqrt(distance / a), distance / v + v / a)
        duration += float(times.sum())
    assumptions = (f"feeds as programmed within max_feed {limiter.max_feed:g} m/s (F 0: "
                   f"{limiter.default_feed:g} m/s), rapids at max_feed, a trapezoid of "
                   f"{limiter.max_accel:g} m/s^2 from rest to rest per move, plus the dwells; pauses "
                   "not counted; no blending, no watchdog slow-down")
    error_line: int | None = None
    error_message: str | None = None
    refusal = check_path(steps, geometry, watchdog)
    if refusal is not None:
        error_line = refusal.step.line
        error_message = f"refused before motion: {refusal.message}"
    elif program.error is not None:
        error_line, error_message = program.error.line, program.error.problem
    else:
        error_message = no_motion_problem(program)
    return DryRunReport(
        source=program.source, lines=program.lines, moves=moves, points=n, dwells=len(dwells),
        dwell_s=float(sum(dwells)), pauses=pauses, length_m=length,
        bbox_min=(float(x.min()), float(y.min()), float(b.min())),
        bbox_max=(float(x.max()), float(y.max()), float(b.max())),
        duration_s=duration, assumptions=assumptions, ignored=program.ignored, notes=program.notes,
        error_line=error_line, error_message=error_message)


def format_report(report: DryRunReport) -> str:
    """The dry-run report as printed by `./pkm run FILE --dry-run`."""
    lo, hi = report.bbox_min, report.bbox_max
    lines = [
        f"dry run of {report.source}",
        f"lines: {report.lines}; moves: {report.moves} ({report.points} path points); dwells: "
        f"{report.dwells} ({report.dwell_s:g} s); pauses (M0/M1): {report.pauses}",
        f"path length: {report.length_m:.4f} m (tool centre point in x, y)",
        f"bounding box (x m, y m, beta rad): min ({lo[0]:.4f}, {lo[1]:.4f}, {lo[2]:.4f}), "
        f"max ({hi[0]:.4f}, {hi[1]:.4f}, {hi[2]:.4f})",
        f"estimated duration: {report.duration_s:.1f} s ({report.assumptions})",
    ]
    if report.ignored:
        lines.append("accepted without effect on this machine:")
        for word in report.ignored:
            times = "once" if word.count == 1 else f"{word.count} times"
            lines.append(f"  {word.word}: {word.reason} ({times}, first on line {word.first_line})")
    else:
        lines.append("accepted without effect on this machine: none")
    for note in report.notes:
        lines.append(f"note: {note}")
    if report.ok:
        lines.append("check: ok (every point inside the useful workspace and the beta range, "
                     "reachable, within joint travel, above the margin halt threshold): the program "
                     "can run")
    else:
        where = f"line {report.error_line}: " if report.error_line is not None else ""
        lines.append(f"error: {where}{report.error_message}")
    return "\n".join(lines)
