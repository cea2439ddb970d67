"""program_check: every point of the expanded path checked before motion, and the dry run's
numbers (counts, length, bounding box, duration) against closed forms (issue 11)."""

from __future__ import annotations

import math
import random

import pytest

from pkm_controller.kinematics import Geometry
from pkm_controller.machine import load_machine
from pkm_controller.part_program import GcodeOptions, ProgramStep, interpret_gcode
from pkm_controller.program_check import check_path, dry_run, format_report
from pkm_controller.safety import CommandStatus, WatchdogConfig, check_pose
from pkm_controller.trajectory import LimiterConfig

GEOMETRY: Geometry = load_machine(None)
WATCHDOG = WatchdogConfig()
LIMITER = LimiterConfig()  # max_feed 0.2 m/s, default_feed 0.05 m/s, max_accel 1 m/s^2
START = (0.0, 0.0, 0.0)  # the centre of the default machine's useful workspace
JSON_KEYS = {"lines", "moves", "length_m", "bbox", "duration_s", "ignored", "error"}


def _uv_to_xy(u: float, v: float) -> tuple[float, float]:
    """A point given in the useful-workspace square's own frame (m)."""
    ws = GEOMETRY.workspace
    assert ws is not None
    c, s = math.cos(ws.angle), math.sin(ws.angle)
    return ws.center[0] + c * u - s * v, ws.center[1] + s * u + c * v


def _report(text: str, start: tuple[float, float, float] = START, **options: object):  # type: ignore[no-untyped-def]
    parsed = interpret_gcode(text, "p.ngc", start, GcodeOptions(**options))  # type: ignore[arg-type]
    return dry_run(parsed, GEOMETRY, WATCHDOG, LIMITER, start)


# ---- check_path ---------------------------------------------------------------------------------

def test_a_program_inside_the_workspace_passes() -> None:
    parsed = interpret_gcode("G21 G90 F3000\nG1 X100 Y50 B20\nG2 X100 Y-50 I0 J-50\nG0 X0 Y0 B0\n")
    assert parsed.error is None
    assert check_path(parsed.steps, GEOMETRY, WATCHDOG) is None


def test_the_first_point_outside_the_workspace_names_its_line() -> None:
    x, y = _uv_to_xy(0.9, 0.0)  # beyond the half side 0.662 m
    text = f"G21 G90 F3000\nG1 X100\nG1 X{x * 1e3:.3f} Y{y * 1e3:.3f}\nG1 X2000\n"
    refusal = check_path(interpret_gcode(text).steps, GEOMETRY, WATCHDOG)
    assert refusal is not None and refusal.step.line == 3
    assert refusal.verdict.status == CommandStatus.REFUSED_OUTSIDE_WORKSPACE
    assert "outside the useful workspace" in refusal.message


def test_beta_outside_its_range_is_refused() -> None:
    hi = math.degrees(GEOMETRY.beta_range[1])
    refusal = check_path(interpret_gcode(f"G0 B{hi - 1:.3f}\nG0 B{hi + 1:.3f}\n").steps, GEOMETRY, WATCHDOG)
    assert refusal is not None and refusal.step.line == 2
    assert "beta range" in refusal.verdict.reason


def test_every_point_of_an_arc_is_checked_not_only_its_ends() -> None:
    # A half circle whose ends are well inside the square but whose middle bulges out of it: in
    # the square's frame from (0.5, -0.3) to (0.5, 0.3) m about (0.5, 0) counter-clockwise, out to
    # u = 0.8 m (half side 0.662 m).
    (sx, sy), (ex, ey), (cx, cy) = _uv_to_xy(0.5, -0.3), _uv_to_xy(0.5, 0.3), _uv_to_xy(0.5, 0.0)
    for px, py in ((sx, sy), (ex, ey)):
        assert check_pose(GEOMETRY, px, py, 0.0, WATCHDOG).ok
    text = (f"G21 G90 F3000\nG0 X{sx * 1e3:.4f} Y{sy * 1e3:.4f}\n"
            f"G3 X{ex * 1e3:.4f} Y{ey * 1e3:.4f} I{(cx - sx) * 1e3:.4f} J{(cy - sy) * 1e3:.4f}\nG0 X0 Y0\n")
    parsed = interpret_gcode(text)
    assert parsed.error is None
    refusal = check_path(parsed.steps, GEOMETRY, WATCHDOG)
    assert refusal is not None and refusal.step.line == 3
    assert refusal.verdict.status == CommandStatus.REFUSED_OUTSIDE_WORKSPACE


def test_the_vectorised_screen_agrees_with_check_pose_point_by_point() -> None:
    ws = GEOMETRY.workspace
    assert ws is not None
    half = 0.5 * ws.side
    lo, hi = GEOMETRY.beta_range
    rng = random.Random(11)
    poses = []
    for _ in range(1500):
        u, v = rng.uniform(-1.2, 1.2) * half, rng.uniform(-1.2, 1.2) * half
        poses.append((*_uv_to_xy(u, v), rng.uniform(lo - 0.2, hi + 0.2)))
    # Right on (and a hair beyond) the bounds, where the scalar check's 1e-9 tolerance decides.
    for u in (half, half + 5e-10, half + 2e-9, -half):
        poses.append((*_uv_to_xy(u, 0.0), 0.0))
        poses.append((*_uv_to_xy(0.0, u), 0.0))
    for beta in (lo, hi, hi + 5e-10, hi + 2e-9, lo - 2e-9):
        poses.append((0.0, 0.0, beta))
    poses += [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.99, 0.99, 0.0)]
    for x, y, beta in poses:
        step = ProgramStep("move", x, y, beta, 0.01, 0.0, 1, "")
        refusal = check_path([step], GEOMETRY, WATCHDOG)
        verdict = check_pose(GEOMETRY, x, y, beta, WATCHDOG)
        assert (refusal is None) == verdict.ok, (x, y, beta, verdict.reason)
        if refusal is not None:
            assert refusal.verdict == verdict
    # Whole paths: the first refused point is the first one check_pose refuses.
    for start in range(0, 1500, 100):
        chunk = poses[start:start + 100]
        steps = [ProgramStep("rapid", x, y, b, 0.0, 0.0, i + 1, "") for i, (x, y, b) in enumerate(chunk)]
        first = next((i for i, p in enumerate(chunk) if not check_pose(GEOMETRY, *p, WATCHDOG).ok), None)
        refusal = check_path(steps, GEOMETRY, WATCHDOG)
        assert (refusal.index if refusal else None) == first


# ---- dry run ------------------------------------------------------------------------------------

def test_dry_run_counts_length_bbox_and_duration_of_lines_and_a_rapid() -> None:
    # Two 100 mm feed moves at 6000 mm/min (0.1 m/s), a 2 s dwell, a rapid back along the
    # diagonal at max_feed 0.2 m/s. Per move from rest to rest with 1 m/s^2: d / v + v / a.
    report = _report("G21 G90 F6000\nG1 X100\nG1 Y100\nG4 P2\nG0 X0 Y0\nM2\n")
    assert report.ok and (report.lines, report.moves, report.points, report.dwells) == (6, 3, 3, 1)
    diagonal = math.hypot(0.1, 0.1)
    assert report.length_m == pytest.approx(0.2 + diagonal)
    assert report.bbox_min == pytest.approx((0.0, 0.0, 0.0))
    assert report.bbox_max == pytest.approx((0.1, 0.1, 0.0))
    expected = 2 * (0.1 / 0.1 + 0.1 / 1.0) + 2.0 + (diagonal / 0.2 + 0.2 / 1.0)
    assert report.duration_s == pytest.approx(expected)


def test_dry_run_clamps_the_feed_to_max_feed_and_uses_the_default_for_csv_feed_0(tmp_path) -> None:
    fast = _report("G21 G90 G1 X100 F60000\n")  # 1 m/s asked, 0.2 m/s allowed
    assert fast.duration_s == pytest.approx(0.1 / 0.2 + 0.2 / 1.0)
    from pkm_controller.part_program import read_part_program

    csv = tmp_path / "p.csv"
    csv.write_text("x,y,beta\n0.1,0,0\n")
    parsed = read_part_program(csv, START)
    report = dry_run(parsed, GEOMETRY, WATCHDOG, LIMITER, START)
    assert report.ok and report.moves == 1
    assert report.duration_s == pytest.approx(0.1 / 0.05 + 0.05 / 1.0)  # default_feed 0.05 m/s


def test_a_short_move_has_a_triangular_profile() -> None:
    # 2 mm at 0.1 m/s: v^2 / a = 10 mm > 2 mm, so it never cruises: 2 sqrt(d / a).
    assert _report("G21 G1 X2 F6000\n").duration_s == pytest.approx(2 * math.sqrt(0.002))


def test_an_arc_is_one_move_of_its_length() -> None:
    # A full circle of radius 10 mm at 600 mm/min (0.01 m/s): 2 pi 10 mm, one ramp.
    report = _report("G21 G90 G0 X0 Y0\nG2 I10 F600\n")
    assert report.moves == 2 and report.points == 1 + 71  # 2 pi / (2 acos(1 - 0.01 / 10)) = 70.3
    circumference = 2 * math.pi * 0.01
    # The chords are shorter than the arc by a relative theta^2 / 24 = 3.3e-4 (theta = 0.089 rad).
    assert report.length_m == pytest.approx(circumference, rel=5e-4)
    assert report.length_m < circumference
    assert report.duration_s == pytest.approx(circumference / 0.01 + 0.01, rel=5e-4)
    assert report.bbox_max[0] == pytest.approx(0.02, abs=1e-5)


def test_beta_counts_as_the_limiter_counts_it() -> None:
    # B10 alone at 0.1 m/s: the limiter's scaled distance k * beta, k = max(feed / max_beta_rate,
    # max_accel / max_beta_accel) = 0.2 m/rad.
    d = 0.2 * math.radians(10)
    assert _report("G21 G1 B10 F6000\n").duration_s == pytest.approx(d / 0.1 + 0.1 / 1.0)


def test_pauses_are_counted_but_not_timed() -> None:
    report = _report("G21 G0 X10\nM0\nM1\nG0 X0\n")
    assert report.pauses == 2 and report.moves == 2


def test_json_has_the_keys_of_the_issue() -> None:
    report = _report("G21 G90 F600 S100 M3\nG1 X10 Y5 B3\nM2\n")
    out = report.as_json()
    assert set(out) == JSON_KEYS
    assert out["lines"] == 3 and out["moves"] == 1 and out["error"] is None
    assert out["bbox"]["min"] == pytest.approx([0.0, 0.0, 0.0])
    assert out["bbox"]["max"] == pytest.approx([0.01, 0.005, math.radians(3)])
    assert {w["word"] for w in out["ignored"]} == {"S", "M3"}
    assert set(out["ignored"][0]) == {"word", "reason", "first_line", "count"}


def test_a_bad_line_is_the_error_and_the_numbers_cover_the_lines_before_it() -> None:
    report = _report("G21 F600\nG1 X10\nG1 X20\nG41 G1 X30\nG1 X40\n")
    assert not report.ok and report.error_line == 4 and "G41" in (report.error_message or "")
    assert report.moves == 2 and report.length_m == pytest.approx(0.02)
    assert report.as_json()["error"] == {"line": 4, "message": report.error_message}
    assert "error: line 4:" in format_report(report)


def test_a_refused_point_before_a_bad_line_is_the_first_error() -> None:
    x, y = _uv_to_xy(0.9, 0.0)
    report = _report(f"G21 F600\nG1 X10\nG0 X{x * 1e3:.1f} Y{y * 1e3:.1f}\nG41\n")
    assert report.error_line == 3 and "REFUSED_OUTSIDE_WORKSPACE" in (report.error_message or "")


def test_the_text_report_names_the_words_without_effect_and_the_verdict() -> None:
    text = format_report(_report("G21 G90 F600\nT1 M6\nS100 M3\nG1 X10\nS200\nM2\n"))
    assert "lines: 6; moves: 1" in text
    assert "S: spindle speed" in text and "2 times, first on line 3" in text
    assert "check: ok" in text
