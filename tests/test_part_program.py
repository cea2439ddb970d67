"""Unit tests of part programs (part_program.py) and of the demo part program."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pkm_controller import errors
from pkm_controller.kinematics import Geometry
from pkm_controller.part_program import (
    DEMO_FILE_NAME,
    ProgramStep,
    demo_program,
    load_part_program,
    parse_csv,
    parse_gcode,
)

CONFIG_DIR = Path(__file__).resolve().parents[1] / "src" / "pkm_controller" / "config"


def _bad(parse, text: str) -> errors.PartProgramError:  # type: ignore[no-untyped-def]
    with pytest.raises(errors.PartProgramError) as info:
        parse(text, "prog")
    return info.value


# ---- CSV -------------------------------------------------------------------------------------

def test_csv_good_file_with_comments_optional_columns_any_order() -> None:
    text = "# a program\n\nbeta, x, y, feed, dwell\n0.1, 0.01, 0.02, 0.05, 0\n\n0,0,0,,1.5  # back\n"
    steps = parse_csv(text, "p.csv")
    assert [s.kind for s in steps] == ["move", "move", "dwell"]
    assert (steps[0].x, steps[0].y, steps[0].beta, steps[0].feed, steps[0].line) == (0.01, 0.02, 0.1, 0.05, 4)
    assert steps[1].feed == 0.0 and steps[1].line == 6
    assert steps[2].dwell_s == 1.5 and (steps[2].x, steps[2].y, steps[2].beta) == (0.0, 0.0, 0.0)


def test_csv_minimal_header() -> None:
    steps = parse_csv("x,y,beta\n0.1,-0.1,0.2\n", "p.csv")
    assert steps == [ProgramStep("move", 0.1, -0.1, 0.2, 0.0, 0.0, 2, "0.1,-0.1,0.2")]


@pytest.mark.parametrize(("text", "line", "word"), [
    ("x,y\n0,0\n", 1, "beta"),                       # header lacks a column
    ("x,y,beta,speed\n0,0,0,1\n", 1, "speed"),       # unknown column
    ("x,y,beta,x\n", 1, "twice"),                    # duplicate column
    ("x,y,beta\n0,0,0\n0,0\n", 3, "2 values"),       # wrong count
    ("x,y,beta\n0,0,0\n# c\n0,abc,0\n", 4, "abc"),   # not a number
    ("x,y,beta\nnan,0,0\n", 2, "finite"),            # NaN
    ("x,y,beta\n0,inf,0\n", 2, "finite"),            # inf
    ("x,y,beta,feed\n0,0,0,-1\n", 2, "negative"),    # negative feed
    ("x,y,beta,dwell\n0,0,0,-1\n", 2, "negative"),   # negative dwell
    ("x,y,beta\n0,,0\n", 2, "empty"),                # empty required value
    ("# only a comment\n", 1, "header"),             # empty program
])
def test_csv_bad_lines_name_the_line(text: str, line: int, word: str) -> None:
    error = _bad(parse_csv, text)
    assert error.line == line
    assert word in error.problem
    assert str(error).startswith(f"prog:{line}:")


# ---- G-code ----------------------------------------------------------------------------------

def test_gcode_units_modes_comments_and_modal_words() -> None:
    text = "\n".join([
        "%",
        "(demo) G21 G90",
        "N10 G0 X100 Y-50 ; rapid",
        "G1 F6000 B90",          # feed move, only beta; x, y kept
        "X120",                  # modal G1 and F
        "G91 G1 X-20 Y10 B-90",  # incremental
        "G4 P0.25",
        "G90 G0 X0 Y0 B0",
        "M2",
        "G1 X999",               # after the end: ignored
    ])
    steps = parse_gcode(text, "p.ngc", start_pose=(0.01, 0.02, 0.3))
    assert [s.kind for s in steps] == ["rapid", "move", "move", "move", "dwell", "rapid"]
    assert (steps[0].x, steps[0].y, steps[0].beta) == pytest.approx((0.1, -0.05, 0.3))
    assert steps[0].line == 3
    assert (steps[1].x, steps[1].y, steps[1].beta) == pytest.approx((0.1, -0.05, math.pi / 2))
    assert steps[1].feed == pytest.approx(0.1)  # 6000 mm/min = 0.1 m/s
    assert (steps[2].x, steps[2].feed) == pytest.approx((0.12, 0.1))
    assert (steps[3].x, steps[3].y, steps[3].beta) == pytest.approx((0.1, -0.04, 0.0))
    assert steps[4].dwell_s == 0.25 and steps[4].line == 7
    assert (steps[5].x, steps[5].y, steps[5].beta) == (0.0, 0.0, 0.0)


def test_gcode_unspecified_axes_keep_the_start_pose() -> None:
    steps = parse_gcode("G1 F600 X10\n", "p", start_pose=(0.0, 0.05, -0.2))
    assert (steps[0].x, steps[0].y, steps[0].beta) == pytest.approx((0.01, 0.05, -0.2))


@pytest.mark.parametrize(("text", "line", "word"), [
    ("G21\nG18 X1\n", 2, "G18"),                 # one plane: G18 refused
    ("G0 X0\nG2 X1 Y1\n", 2, "G2"),              # unsupported G code
    ("G0 X0\n\nG1 F100 Z10\n", 3, "Z10"),        # unsupported word, named
    ("G1 X10\n", 1, "feed"),                     # G1 with no F ever
    ("G4\n", 1, "P"),                            # dwell without P
    ("X10 Y10\n", 1, "motion mode"),             # axis words before any G0/G1
    ("G0 X1 (open comment\n", 1, "not closed"),  # unclosed comment
    ("G0 X1\nG0 X1 ?\n", 2, "?"),                # garbage
    ("G0 G1 X1\n", 1, "two motion"),             # two motion words
    ("M98\n", 1, "M98"),                         # unsupported M code
    ("G0 X1 X2\n", 1, "twice"),                  # axis twice
    ("G1 F0 X1\n", 1, "F0"),                     # zero feed
    ("G0 Xnan\n", 1, "Xnan"),                    # not a number
])
def test_gcode_bad_lines_name_the_line_and_word(text: str, line: int, word: str) -> None:
    error = _bad(parse_gcode, text)
    assert error.line == line
    assert word in error.problem


# ---- files -----------------------------------------------------------------------------------

def test_load_part_program_by_suffix(tmp_path: Path) -> None:
    csv_file = tmp_path / "p.csv"
    csv_file.write_text("x,y,beta\n0,0,0\n")
    assert load_part_program(csv_file)[0].kind == "move"
    for suffix in (".ngc", ".gcode", ".nc", ".tap", ".NGC"):
        gcode = tmp_path / f"p{suffix}"
        gcode.write_text("G0 X1\n")
        assert load_part_program(gcode, (0.0, 0.0, 0.0))[0].x == pytest.approx(0.001)
    other = tmp_path / "p.txt"
    other.write_text("x,y,beta\n")
    with pytest.raises(errors.InputError):
        load_part_program(other)
    with pytest.raises(errors.InputError):
        load_part_program(tmp_path / "missing.csv")
    bad = tmp_path / "bad.ngc"
    bad.write_text("G0 X1\nG5\n")
    with pytest.raises(errors.PartProgramError, match=r"bad\.ngc:2:"):
        load_part_program(bad)


# ---- the demo part program -------------------------------------------------------------------

def _default_machine() -> Geometry:
    from pkm_controller.machine import load_machine
    return load_machine()


def test_demo_file_is_the_generator_output_for_the_default_machine() -> None:
    text = (CONFIG_DIR / DEMO_FILE_NAME).read_text()
    assert text == demo_program(_default_machine()), (
        "config/demo_part.ngc is stale: regenerate it with `python -m pkm_controller.part_program`")


def test_demo_moves_pass_check_pose_and_cover_workspace_and_beta_range() -> None:
    from pkm_controller.safety import CommandStatus, WatchdogConfig, check_pose, workspace_coordinates
    geometry = _default_machine()
    ws = geometry.workspace
    assert ws is not None
    steps = load_part_program(CONFIG_DIR / DEMO_FILE_NAME, (ws.center[0], ws.center[1], 0.0))
    watchdog = WatchdogConfig()
    for step in steps:
        verdict = check_pose(geometry, step.x, step.y, step.beta, watchdog)
        assert verdict.status == CommandStatus.OK, f"line {step.line}: {verdict.reason}"
    uv = [workspace_coordinates(geometry, s.x, s.y) for s in steps]
    half = 0.5 * ws.side
    for axis in (0, 1):
        values = [p[axis] for p in uv]
        assert max(values) >= 0.75 * half and min(values) <= -0.75 * half
        assert max(values) <= 0.95 * half and min(values) >= -0.95 * half  # kept inside the edges
    lo, hi = geometry.beta_range
    betas = [s.beta for s in steps]
    assert max(betas) - min(betas) >= 0.75 * (hi - lo)
    assert lo < min(betas) and max(betas) < hi


@pytest.mark.slow
def test_demo_runs_through_the_limiter_in_20_to_45_s_without_a_watchdog_halt() -> None:
    from pkm_controller.kinematics import margins
    from pkm_controller.safety import CommandStatus, WatchdogConfig, combined_margin
    from pkm_controller.trajectory import CartesianLimiter, LimiterConfig, waypoints_from_program
    geometry = _default_machine()
    ws = geometry.workspace
    assert ws is not None
    start = (ws.center[0], ws.center[1], 0.0)
    config = LimiterConfig()
    limiter = CartesianLimiter(config, geometry, start)
    program = load_part_program(CONFIG_DIR / DEMO_FILE_NAME, start)
    limiter.set_path(waypoints_from_program(program, config, start))
    lowest = math.inf
    for n in range(1, 60 * 500):
        step = limiter.step()
        assert step.status == CommandStatus.OK, step.reason
        if n % 50 == 0:
            m = margins(geometry, *step.pose)
            assert m is not None
            lowest = min(lowest, combined_margin(m, geometry.thresholds)[0])
        if step.arrived:
            break
    assert step.arrived
    assert 20.0 <= step.t <= 45.0
    assert lowest > WatchdogConfig().halt_threshold


def test_g64_blending_is_modal_and_g61_ends_it() -> None:
    text = "G21 G90 F600\nG64\nG1 X10\nG1 Y10\nG61\nG1 X0\nG64 G0 Y0\n"
    steps = parse_gcode(text, "blend.ngc")
    assert [(s.kind, s.blend) for s in steps] == [("move", True), ("move", True), ("move", False),
                                                 ("rapid", True)]


def test_g64_with_a_path_tolerance_is_carried_by_the_blended_moves() -> None:
    # Issue 11: G64 P is accepted (it was refused); the tolerance (mm -> m) rides on the steps.
    steps = parse_gcode("G21 G90 F600\nG64 P0.1\nG1 X1\nG61\nG1 X2\n", "tol.ngc")
    assert [(s.blend, s.blend_tolerance) for s in steps] == [(True, pytest.approx(1e-4)), (False, None)]


def test_csv_rows_are_exact_stops() -> None:
    steps = parse_csv("x,y,beta\n0.1,0,0\n0.2,0,0\n", "rows.csv")
    assert steps and not any(s.blend for s in steps)


def test_run_groups_g64_moves_into_one_trajectory_up_to_the_first_exact_stop() -> None:
    from pkm_controller.cli.api.program import blended_runs

    text = "G21 G90 F600\nG64\nG1 X10\nG1 Y10\nG61\nG1 X0\nG4 P0.5\nG64\nG1 Y0\nG1 X5\n"
    runs = blended_runs(parse_gcode(text, "runs.ngc"))
    # Lines 3-4 blend into line 6 (the first G61 move, which ends exactly); the dwell alone; then
    # the trailing G64 moves, the last of which ends the program exactly.
    assert [[s.line for s in run] for run in runs] == [[3, 4, 6], [7], [9, 10]]
