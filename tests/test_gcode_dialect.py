"""LinuxCNC's G-code dialect as part_program reads it for this machine (issue 11).

Each test states a rule of LinuxCNC's documentation (the "G-code Overview", "G-Codes" and
"M-Codes" reference pages of linuxcnc.org) and checks it: the expected values are worked out
from the rule, not taken from the implementation. Units: programs in mm (G21) or inches (G20)
and degrees; steps in metres and radians.
"""

from __future__ import annotations

import itertools
import math

import pytest

from pkm_controller import errors
from pkm_controller.part_program import (
    GcodeOptions,
    ParsedProgram,
    ProgramStep,
    interpret_gcode,
    parse_gcode,
)

MM = 1e-3
INCH = 25.4e-3


def parse(text: str, start: tuple[float, float, float] = (0.0, 0.0, 0.0),
          **options: object) -> list[ProgramStep]:
    return parse_gcode(text, "t.ngc", start, GcodeOptions(**options))  # type: ignore[arg-type]


def program(text: str, **options: object) -> ParsedProgram:
    return interpret_gcode(text, "t.ngc", (0.0, 0.0, 0.0), GcodeOptions(**options))  # type: ignore[arg-type]


def error_of(text: str, **options: object) -> errors.PartProgramError:
    with pytest.raises(errors.PartProgramError) as info:
        parse(text, **options)
    return info.value


def untexted(steps: list[ProgramStep]) -> list[ProgramStep]:
    """The steps without their source text (to compare programs written differently)."""
    return [s._replace(text="") for s in steps]


def flat(points: list[tuple[float, ...]]) -> list[float]:
    """Nested tuples as one list, for pytest.approx."""
    return [v for point in points for v in point]


def xy(step: ProgramStep) -> tuple[float, float]:
    return (step.x, step.y)


def moves(steps: list[ProgramStep]) -> list[ProgramStep]:
    return [s for s in steps if s.kind in ("move", "rapid")]


def ignored(text: str, **options: object) -> dict[str, tuple[int, int]]:
    """word -> (first line, count) of the words accepted without effect."""
    result = program(text, **options)
    assert result.error is None, result.error
    return {w.word: (w.first_line, w.count) for w in result.ignored}


# ---- format of a line -------------------------------------------------------------------------

def test_spaces_anywhere_in_a_line_do_not_change_its_meaning() -> None:
    # Overview: "The line 'G0X +0. 12 34Y 7' is equivalent to 'G0 x+0.1234 Y7'".
    a = parse("G0X +0. 12 34Y 7\n")
    b = parse("G0 x+0.1234 Y7\n")
    assert untexted(a) == untexted(b)
    assert xy(a[0]) == pytest.approx((0.1234 * MM, 7 * MM))
    assert parse("G 1 X 1 0 F 1 0 0\n")[0].x == pytest.approx(10 * MM)


def test_input_is_case_insensitive() -> None:
    # Overview: "Input is case insensitive, except in comments".
    assert untexted(parse("g1 x10 y-2 b3 f600\n")) == untexted(parse("G1 X10 Y-2 B3 F600\n"))


def test_comments_in_parentheses_and_after_a_semicolon() -> None:
    # Overview, Comments: "embedded in a line using parentheses () or for the remainder of a line
    # using a semi-colon. The semi-colon is not treated as the start of a comment when enclosed in
    # parentheses." Examples from the page: 'G0 (Rapid to start) X1 Y1', 'M2 ; End of program.'
    steps = parse("G0 (Rapid to start) X1 Y1\nG0 X2 (Rapid; but don't forget the coolant) Y3\n"
                  "G0 X4 ; Y99\n(MSG, a message)\nM2 ; End of program.\n")
    assert flat([xy(s) for s in steps]) == pytest.approx(flat([(1 * MM, 1 * MM), (2 * MM, 3 * MM),
                                                               (4 * MM, 3 * MM)]))


def test_a_comment_between_a_letter_and_its_number_is_an_error() -> None:
    # Overview: "'S100(set speed)F200(feed)' is OK while 'S(speed)100F(feed)' is not".
    assert parse("S100(set speed)F200(feed)\nG1 X1\n")[0].feed == pytest.approx(200 * MM / 60)
    assert error_of("G1 F100\nS(speed)100F(feed)\n").line == 2


@pytest.mark.parametrize("text", ["G0 X1 (open\n", "G0 X1 (a (nested) comment)\n", "G0 X1 )\n"])
def test_bad_comments_are_errors(text: str) -> None:
    assert error_of(text).line == 1


def test_blank_lines_are_ignored() -> None:
    steps = parse("\n\nG0 X1\n   \n\t\nG0 X2\n")
    assert [s.line for s in steps] == [3, 6]


def test_block_delete_skips_lines_starting_with_a_slash() -> None:
    # Overview: "When block delete is on any lines starting with the slash '/' are skipped."
    text = "G0 X1\n/G0 X50\nG0 X2\n"
    assert [s.x for s in parse(text)] == pytest.approx([1 * MM, 2 * MM])
    assert [s.x for s in parse(text, block_delete=False)] == pytest.approx([1 * MM, 50 * MM, 2 * MM])
    assert any("block delete" in note for note in program(text).notes)


def test_line_numbers() -> None:
    # Overview: "A line number is the letter N followed by an unsigned integer, optionally
    # followed by a period and another unsigned integer. For example, 'N1234' and 'N56.78' ...
    # They may be repeated or used out of order ... must be in the proper place if used."
    steps = parse("N1234 G0 X1\nN56.78 X2\nN10 X3\nN10 X4\n")
    assert [s.x for s in steps] == pytest.approx([1 * MM, 2 * MM, 3 * MM, 4 * MM])
    assert error_of("G0 X1\nG0 N10 X2\n").line == 2
    assert error_of("N-5 G0 X1\n").line == 1


def test_numbers() -> None:
    # Overview, Numbers: an optional sign, digits, at most one decimal point, at least one digit;
    # leading and trailing zeros do not matter.
    steps = parse("G0 X+1.500 Y-.5\nG0 X007. Y0.250\n")
    assert flat([xy(s) for s in steps]) == pytest.approx(flat([(1.5 * MM, -0.5 * MM), (7 * MM, 0.25 * MM)]))
    for bad in ("G0 X.\n", "G0 X1.2.3\n", "G0 X1e3\n", "G0 X--1\n"):
        assert error_of(bad).line == 1, bad


def test_g_and_m_codes_within_a_ten_thousandth_of_an_integer() -> None:
    # Overview: G codes times ten and M codes "considered close enough if within 0.0001 of an
    # integer value"; G01 is G1.
    assert parse("G01 X1 F100\nG1.0 X2\nG00 X3\nG1.000001 X4\n")[3].kind == "move"
    assert "not a G code" in error_of("G1.5 X1 F100\n").problem
    assert "not an M code" in error_of("M3.5\n").problem


# ---- percent signs and program end -----------------------------------------------------------

def test_percent_lines_demarcate_the_program() -> None:
    # Overview: "The first non-blank line of a file may contain nothing but a percent sign ...
    # The useful contents of a file demarcated by percents stop after the second percent line.
    # Anything after that is ignored."
    steps = parse("\n  %  \nG0 X1\n%\nthis is not G-code\n")
    assert [s.x for s in steps] == pytest.approx([1 * MM])


def test_an_opening_percent_without_a_closing_one_is_an_error() -> None:
    # Overview: "An error will be signaled if a file has a percent line at the beginning but not
    # at the end." (an M2/M30 before the end ends the program first)
    error = error_of("%\nG0 X1\nG0 X2\n")
    assert error.line == 3 and "%" in error.problem
    assert len(parse("%\nG0 X1\nM30\n")) == 1


@pytest.mark.parametrize("end", ["M2", "M30", "m02"])
def test_m2_and_m30_end_the_program_and_later_lines_are_not_read(end: str) -> None:
    # M-Codes: "Lines of code after M2/M30 will not be executed"; Overview: "The interpreter does
    # not even read them."
    steps = parse(f"G0 X1\n{end}\nG0 X2\n#1 = [garbage\n")
    assert [s.x for s in steps] == pytest.approx([1 * MM])


def test_a_program_without_an_end_is_accepted_with_a_note() -> None:
    # LinuxCNC refuses it ("File ended with no percent sign or program end"); this machine
    # accepts it, as it always has, and says so.
    result = program("G0 X1\n")
    assert result.error is None and any("M2/M30" in note for note in result.notes)
    assert not program("G0 X1\nM2\n").notes


# ---- repeated items and modal groups ----------------------------------------------------------

@pytest.mark.parametrize("line", ["G0 G1 X1 F100", "G90 G91", "G20 G21", "G61 G64", "G54 G55",
                                  "G93 G94", "G90.1 G91.1", "G2 G80"])
def test_two_g_codes_of_one_modal_group_on_a_line_are_an_error(line: str) -> None:
    # Overview, Repeated Items: "two G words from the same modal group may not appear on the same
    # line".
    error = error_of(f"G0 X0\n{line}\n")
    assert error.line == 2 and "modal group" in error.problem


def test_g_codes_of_different_groups_share_a_line() -> None:
    steps = parse("G17 G21 G90 G94 G54 G61 G0 X1\n")
    assert steps[0].kind == "rapid"


@pytest.mark.parametrize("line", ["M3 M5", "M0 M2", "M7 M9", "M8 M9"])
def test_two_m_codes_of_one_modal_group_on_a_line_are_an_error(line: str) -> None:
    # Overview: "Two M words from the same modal group may not appear on the same line."
    assert error_of(f"{line}\n").line == 1


def test_m7_and_m8_may_share_a_line_and_at_most_four_m_words() -> None:
    # M-code modal groups: "Coolant (Group 8): (M7 M8 can both be on), M9"; "A line may have zero
    # to four M words."
    assert ignored("M7 M8\n") == {"M7": (1, 1), "M8": (1, 1)}
    assert error_of("M3 M6 M7 M8 M0\n").line == 1


def test_other_letters_appear_at_most_once_per_line() -> None:
    # Overview: "For all other legal letters, a line may have only one word beginning with that
    # letter."
    for line in ("G0 X1 X2", "G1 X1 F100 F200", "G0 B1 b2"):
        assert "twice" in error_of(line + "\n").problem


# ---- motion modes ------------------------------------------------------------------------------

def test_axis_words_alone_continue_the_motion_mode() -> None:
    # Overview: "If a G1 (straight move) command is given on one line, it will be executed again
    # on the next line if one or more axis words is available on the line".
    steps = parse("G1 X1 F100\nY2\nB3\nG0 X4\nY5\n")
    assert [s.kind for s in steps] == ["move", "move", "move", "rapid", "rapid"]
    assert (steps[2].x, steps[2].y, steps[2].beta) == pytest.approx((1 * MM, 2 * MM, math.radians(3)))


def test_a_motion_code_alone_sets_the_mode_without_moving() -> None:
    assert parse("G1 F100\nG0\nX1\n") == [ProgramStep("rapid", 1 * MM, 0.0, 0.0, 0.0, 0.0, 3, "X1")]


def test_axis_words_without_a_motion_mode_are_an_error() -> None:
    # Overview, Common Error Messages: "Cannot use axis values without a G-code that uses them".
    error = error_of("G21\nX10 Y10\n")
    assert error.line == 2 and "motion mode" in error.problem


def test_g80_cancels_the_motion_mode() -> None:
    # G80: "It is an error if: Axis words are programmed when G80 is active."
    assert error_of("G1 X1 F100\nG80\nX2\n").line == 3
    assert error_of("G1 X1 F100\nG80 X2\n").line == 2
    assert ignored("G1 X1 F100\nG80\n")["G80"] == (2, 1)


def test_unspecified_axes_keep_their_values() -> None:
    # G-Codes, Conventions: "Where axis words are optional, any omitted axes will retain their
    # original value."
    steps = parse("G0 Y2\n", start=(0.01, 0.02, 0.3))
    assert (steps[0].x, steps[0].y, steps[0].beta) == pytest.approx((0.01, 2 * MM, 0.3))


def test_g0_is_a_rapid_and_needs_no_feed() -> None:
    steps = parse("G0 X1 Y2 B3\n")
    assert steps[0].kind == "rapid" and steps[0].feed == 0.0


def test_g1_without_a_feed_rate_is_an_error() -> None:
    # G1: "It is an error if: No feed rate has been set."
    error = error_of("G0 X1\nG1 X2\n")
    assert error.line == 2 and "feed" in error.problem


# ---- feed ---------------------------------------------------------------------------------------

def test_f_in_units_per_minute_is_modal_under_g94() -> None:
    # G93/G94: "In units per minute feed mode, an F word is interpreted to mean the controlled
    # point should move at a certain number of inches per minute, millimeters per minute".
    steps = parse("G94 G1 X10 F600\nX20\nG20 X1\n")
    assert [s.feed for s in steps] == pytest.approx([0.01, 0.01, 600 * INCH / 60])


def test_a_negative_feed_rate_is_an_error() -> None:
    assert "negative" in error_of("G1 X1 F-100\n").problem


def test_g93_inverse_time_a_move_takes_one_over_f_minutes() -> None:
    # G93: "an F word means the move should be completed in [one divided by the F number]
    # minutes. For example, if the F number is 2.0, the move should be completed in half a
    # minute." A 30 mm move at F2: 30 mm in 30 s, 1 mm/s.
    steps = parse("G93 G1 X30 F2\nG1 X0 Y40 F0.5\n")
    assert steps[0].feed == pytest.approx(30 * MM / 30.0)
    assert steps[1].feed == pytest.approx(50 * MM / 120.0)  # 50 mm in 2 minutes


def test_g93_needs_f_on_every_feed_move_line_and_ignores_f_elsewhere() -> None:
    # G93: "an F word must appear on every line which has a G1, G2, or G3 motion, and an F word on
    # a line that does not have G1, G2, or G3 is ignored. Being in inverse time feed rate mode does
    # not affect G0".
    assert error_of("G93 G1 X30 F2\nX40\n").line == 2
    assert error_of("G93 F2\nG1 X30\n").line == 2
    steps = parse("G93 G0 X10\nG1 X20 F6\n")
    assert steps[0].kind == "rapid" and steps[1].feed == pytest.approx(10 * MM / 10.0)


def test_switching_from_g93_to_g94_needs_a_new_feed_rate() -> None:
    # G93/G94: "It is an error if: ... A new feed rate is not specified after switching to G94".
    assert error_of("G94 F600\nG93 G1 X1 F2\nG94\nG1 X2\n").line == 4
    assert parse("G94 F600\nG93 G1 X1 F2\nG94 F300\nG1 X2\n")[1].feed == pytest.approx(300 * MM / 60)


# ---- dwell ------------------------------------------------------------------------------------

def test_g4_dwell_p_in_seconds() -> None:
    # G4: "The P number is the time in seconds that all axes will remain unmoving ... floating
    # point"; "It is an error if: the P number is negative or not specified."
    steps = parse("G0 X1\nG4 P0.25\n")
    assert steps[1] == ProgramStep("dwell", 1 * MM, 0.0, 0.0, 0.0, 0.25, 2, "G4 P0.25")
    assert error_of("G4\n").line == 1
    assert error_of("G4 P-1\n").line == 1


def test_a_dwell_comes_before_the_motion_of_its_line() -> None:
    # Overview, Order of Execution: "Dwell (G4)" comes before "Perform motion".
    steps = parse("G1 X5 F100 G4 P1\n")
    assert [s.kind for s in steps] == ["dwell", "move"] and steps[0].x == 0.0


def test_a_p_word_needs_a_code_that_uses_it() -> None:
    assert "P word" in error_of("G1 X1 F100 P2\n").problem
    assert "both" in error_of("G4 P1 G64\n").problem


# ---- plane, units, distance modes -------------------------------------------------------------

def test_g17_is_the_only_plane() -> None:
    # This machine has X, Y (and B): G18 (ZX) and G19 (YZ) are refused, naming the word.
    assert parse("G17 G0 X1\n")[0].x == pytest.approx(MM)
    for code in ("G18", "G19", "G17.1"):
        error = error_of(f"G0 X1\n{code}\n")
        assert error.line == 2 and code in error.problem


def test_g20_inches_for_lengths_and_degrees_for_b() -> None:
    # G20: "to use inches for length units"; B is a rotary axis, in degrees in either mode.
    steps = parse("G20 G0 X1 Y-2 B45\nG21 G0 X1\n")
    assert (steps[0].x, steps[0].y, steps[0].beta) == pytest.approx((INCH, -2 * INCH, math.pi / 4))
    assert steps[1].x == pytest.approx(MM)


def test_units_apply_to_the_motion_of_their_own_line() -> None:
    # Order of Execution: "Set length units (G20, G21)" before "Perform motion".
    assert parse("G21\nG0 G20 X1\n")[0].x == pytest.approx(INCH)


def test_g91_incremental_and_g90_absolute() -> None:
    # G90/G91: "In incremental distance mode, axis numbers usually represent increments from the
    # current coordinate."
    steps = parse("G0 X10 Y10 B10\nG91 G0 X5 Y-5 B-20\nX1\nG90 G0 X1\n")
    assert flat([(s.x, s.y, s.beta) for s in steps]) == pytest.approx(flat([
        (10 * MM, 10 * MM, math.radians(10)), (15 * MM, 5 * MM, math.radians(-10)),
        (16 * MM, 5 * MM, math.radians(-10)), (1 * MM, 5 * MM, math.radians(-10))]))


# ---- work offsets -----------------------------------------------------------------------------

def test_work_offsets_are_zero_unless_given() -> None:
    assert untexted(parse("G55 G0 X1 Y2\n")) == untexted(parse("G0 X1 Y2\n"))


def test_g54_to_g59_3_select_the_origins_of_the_machine_file() -> None:
    # G54-G59.3: select coordinate systems 1-9; in G90 "G0 X2.5 (rapid move to coordinate X2.5
    # including any offsets in effect)"; G91 increments are not offset.
    offsets = {"G54": (0.1, 0.0, 0.0), "G55": (0.0, -0.2, math.radians(10)), "G59.3": (0.01, 0.01, 0.0)}
    steps = parse("G0 X1 Y1 B0\nG55 X1\nB5\nG91 X1\nG90 G59.3 X0 Y0\n", work_offsets=offsets)
    expected = [(0.1 + MM, MM, 0.0), (MM, MM, 0.0), (MM, MM, math.radians(15)),
                (2 * MM, MM, math.radians(15)), (0.01, 0.01, math.radians(15))]
    assert flat([(s.x, s.y, s.beta) for s in steps]) == pytest.approx(flat(expected))


def test_a_bad_work_offset_is_an_input_error() -> None:
    with pytest.raises(errors.InputError):
        GcodeOptions(work_offsets={"G60": (0.0, 0.0, 0.0)})
    with pytest.raises(errors.InputError):
        GcodeOptions(work_offsets={"G54": (0.0, math.nan, 0.0)})


# ---- path control mode ------------------------------------------------------------------------

def test_g61_g61_1_and_g64_path_modes() -> None:
    # G61 exact path, G61.1 exact stop (both an exact stop at each move here), G64 blending with an
    # optional P tolerance in the length units; the default here is G61.
    steps = parse("G1 F100 X1\nG64 X2\nG61.1 X3\nG64 P0.02 X4\nG20 G64 P0.001 X5\nG61 X6\n")
    assert [(s.blend, s.blend_tolerance) for s in steps] == [
        (False, None), (True, None), (False, None), (True, pytest.approx(0.02 * MM)),
        (True, pytest.approx(0.001 * INCH)), (False, None)]


def test_g64_p_must_be_positive_and_q_needs_g64() -> None:
    assert error_of("G64 P0\n").line == 1
    assert error_of("G64 P-1\n").line == 1
    assert "Q word" in error_of("G1 X1 F100 Q2\n").problem
    assert set(ignored("G64 P0.01 Q0.01\n")) == {"G64 P", "G64 Q"}


# ---- pause and words without effect -----------------------------------------------------------

def test_m0_and_m1_pause_after_the_motion_of_their_line() -> None:
    # M0: "pause a running program temporarily"; M1: the same "if the optional stop switch is on"
    # (it is, here); Order of Execution: "Stop (M0, M1, M2, M30, M60)" last.
    steps = parse("G0 X1 M0\nM1\nG0 X2\n")
    assert [s.kind for s in steps] == ["rapid", "pause", "pause", "rapid"]
    assert steps[1].x == pytest.approx(MM) and steps[1].line == 1


def test_words_without_effect_are_accepted_and_counted_once() -> None:
    text = "T1 M6\nS12000 M3\nM4\nM5\nM7\nM8\nM9\nG40\nG49\nG80\nS100\nG0 X1 S200 M3\n"
    assert ignored(text) == {"T": (1, 1), "M6": (1, 1), "S": (2, 3), "M3": (2, 2), "M4": (3, 1),
                             "M5": (4, 1), "M7": (5, 1), "M8": (6, 1), "M9": (7, 1), "G40": (8, 1),
                             "G49": (9, 1), "G80": (10, 1)}


def test_negative_spindle_speed_or_tool_number_is_an_error() -> None:
    assert error_of("S-100\n").line == 1
    assert error_of("T-1\n").line == 1


@pytest.mark.parametrize(("line", "word"), [
    ("G41 D1", "G41"), ("G42", "G42"), ("G41.1 D5", "G41.1"),     # cutter compensation
    ("G81 X1 Y1 R2", "G81"), ("G83 X1 Y1 R2 Q1", "G83"), ("G89 X1 R2 P1", "G89"),  # canned cycles
    ("G73 X1 R1 Q1", "G73"), ("G76 P1", "G76"),
    ("G28", "G28"), ("G30", "G30"), ("G28.1", "G28.1"),           # no home definition
    ("G92 X0", "G92"), ("G92.1", "G92.1"), ("G10 L2 P1 X1", "G10"), ("G52 X1", "G52"),
    ("G53 G0 X0", "G53"), ("G43 H1", "G43"), ("G33 X1 K1", "G33"), ("G38.2 X1 F10", "G38.2"),
    ("G5 X1 Y1 I1 J1 P1 Q1", "G5"), ("G95", "G95"), ("G96 S100", "G96"), ("G97 S100", "G97"),
    ("G98", "G98"), ("G7", "G7"), ("G99.5", "G99.5"), ("G100", "G100"),
    ("M60", "M60"), ("M98 P1", "M98"), ("M100", "M100"), ("M62 P1", "M62"),
    ("G0 A10", "A10"), ("G0 C10", "C10"), ("G0 U1", "U1"), ("G0 V1", "V1"), ("G0 W1", "W1"),
    ("G2 X1 K1", "K1"), ("E1", "E1"),
])
def test_everything_else_is_refused_naming_the_line_and_the_word(line: str, word: str) -> None:
    error = error_of(f"G21 G90\nG0 X0 Y0\n{line}\nG0 X1\n")
    assert error.line == 3
    assert word in error.problem


@pytest.mark.parametrize(("line", "what"), [
    ("o100 sub", "O-word"), ("O100 call", "O-word"), ("o<probe> call [1]", "O-word"),
    ("N10 o100 endsub", "O-word"),
    ("#1 = 5", "parameters"), ("G0 X#1", "parameters"), ("#<depth> = -1", "parameters"),
    ("G0 X[1 + 2]", "expressions"), ("G0 X sin[30]", "expressions"),
    ("G1 @1 ^90 F100", "polar"),
])
def test_o_words_parameters_expressions_and_polar_coordinates_are_refused(line: str, what: str) -> None:
    error = error_of(f"G0 X0\n{line}\n")
    assert error.line == 2 and what in error.problem


# ---- Z ------------------------------------------------------------------------------------------

def test_z_words_are_refused_naming_the_line() -> None:
    error = error_of("G0 X0 Y0\nG1 Z-1 F100\n")
    assert error.line == 2 and "Z-1" in error.problem and "--ignore-z" in error.problem


def test_ignore_z_skips_z_only_moves_and_drops_z_beside_xy() -> None:
    text = "G0 Z5\nG0 X1 Y1\nG1 Z-1 F100\nG1 X2 Z-2\nG0 Z5\nZ6\nM2\n"
    steps = parse(text, ignore_z=True)
    assert [(s.kind, s.line) for s in steps] == [("rapid", 2), ("move", 4)]
    words = ignored(text, ignore_z=True)
    assert words["Z"] == (1, 4)  # Z-only moves on lines 1, 3, 5, 6: reported once, with a count
    assert words["Z beside X/Y/B"] == (4, 1)


def test_a_helix_is_refused_without_ignore_z_and_runs_as_its_arc_with_it() -> None:
    # G2/G3: "To program a helix, include the axis word perpendicular to the arc plane".
    text = "G0 X0 Y0\nG2 X10 Y0 I5 Z-1 F100\n"
    error = error_of(text)
    assert error.line == 2 and "helix" in error.problem
    assert untexted(parse(text, ignore_z=True)) == untexted(parse("G0 X0 Y0\nG2 X10 Y0 I5 F100\n"))


# ---- arcs -------------------------------------------------------------------------------------

def _radii(steps: list[ProgramStep], centre: tuple[float, float]) -> list[float]:
    return [math.dist(xy(s), centre) for s in steps]


def _max_sagitta(points: list[tuple[float, float]], centre: tuple[float, float], radius: float) -> float:
    """Largest distance between the circle and the chords through consecutive points."""
    worst = 0.0
    for a, b in itertools.pairwise(points):
        mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        worst = max(worst, radius - math.dist(mid, centre))
    return worst


def test_g2_centre_format_example_of_the_reference() -> None:
    # G2 example: "G0 X0 Y0 / G2 X1 Y1 I1 F10": start X0 Y0, end X1 Y1, centre X1 Y0 (I offset
    # from the start): a clockwise quarter circle of radius 1 through the upper left quadrant of
    # the centre, ending exactly at (1, 1).
    steps = parse("G0 X0 Y0\nG2 X1 Y1 I1 F10\n")[1:]
    centre = (1 * MM, 0.0)
    assert _radii(steps, centre) == pytest.approx([1 * MM] * len(steps), abs=1e-15)
    assert xy(steps[-1]) == (1 * MM, 1 * MM)
    angles = [math.atan2(s.y - centre[1], s.x - centre[0]) for s in steps]
    assert all(a > b for a, b in itertools.pairwise(angles))  # clockwise
    assert math.pi / 2 <= min(angles) and max(angles) < math.pi
    assert all(s.feed == pytest.approx(10 * MM / 60) for s in steps)


def test_g2_g3_example_of_the_reference_with_i_and_j() -> None:
    # "G2 X0 Y1 I1 J0.5 F25 / G3 X0 Y0 I1 J-0.5 F25": both arcs have their centre at X1 Y0.5; the
    # G2 goes from (0, 0) to (0, 1) clockwise (through the left side, x <= 0), the G3 back from
    # (0, 1) to (0, 0) counter-clockwise (the same way round: also x <= 0).
    steps = parse("G0 X0 Y0\nG2 X0 Y1 I1 J0.5 F25\nG3 X0 Y0 I1 J-0.5 F25\n")
    centre = (1 * MM, 0.5 * MM)
    radius = math.hypot(1, 0.5) * MM
    arcs = steps[1:]
    assert _radii(arcs, centre) == pytest.approx([radius] * len(arcs), rel=1e-12)
    assert all(s.x <= 1e-15 for s in arcs)
    assert xy([s for s in arcs if s.line == 2][-1]) == (0.0, 1 * MM)
    assert xy(arcs[-1]) == (0.0, 0.0)


def test_radius_format_short_and_long_arcs() -> None:
    # Radius format: "A positive radius indicates that the arc turns through less than 180
    # degrees, while a negative radius indicates a turn of more than 180 degrees." From (0, 0) to
    # (10, 0) with |R| = 5 sqrt(2) mm the centre is (5, -5) or (5, 5); clockwise, the short arc
    # (R > 0) has its centre at (5, -5) and peaks at (5, -5 + 5 sqrt(2)); the long one (R < 0) has
    # its centre at (5, 5) and goes round over the top, up to (5, 5 + 5 sqrt(2)).
    r = 5 * math.sqrt(2)
    short = parse(f"G0 X0 Y0\nG2 X10 Y0 R{r:.12f} F100\n")[1:]
    long = parse(f"G0 X0 Y0\nG2 X10 Y0 R-{r:.12f} F100\n")[1:]
    assert _radii(short, (5 * MM, -5 * MM)) == pytest.approx([r * MM] * len(short), rel=1e-9)
    assert _radii(long, (5 * MM, 5 * MM)) == pytest.approx([r * MM] * len(long), rel=1e-9)
    assert max(s.y for s in short) == pytest.approx((-5 + r) * MM, abs=0.01 * MM)
    assert max(s.y for s in long) == pytest.approx((5 + r) * MM, abs=0.01 * MM)
    assert min(s.y for s in long) == pytest.approx(0.0, abs=1e-15)
    assert len(long) > 2 * len(short)  # 270 degrees against 90
    # Counter-clockwise, the same radius puts the short arc below the chord.
    ccw = parse(f"G0 X0 Y0\nG3 X10 Y0 R{r:.12f} F100\n")[1:]
    assert min(s.y for s in ccw) == pytest.approx((5 - r) * MM, abs=0.01 * MM)


def test_a_semicircle_in_radius_format() -> None:
    # R equal to half the chord: the centre is the chord's midpoint.
    steps = parse("G0 X0 Y0\nG3 X10 Y0 R5 F100\n")[1:]
    assert _radii(steps, (5 * MM, 0.0)) == pytest.approx([5 * MM] * len(steps), rel=1e-9)
    assert min(s.y for s in steps) == pytest.approx(-5 * MM, abs=0.01 * MM)  # CCW: below


def test_radius_format_errors() -> None:
    # Radius format: "It is an error if: both of the axis words for the axes of the selected
    # plane are omitted; the end point of the arc is the same as the current point."
    assert error_of("G0 X0 Y0\nG2 R5 F100\n").line == 2
    assert error_of("G0 X0 Y0\nG2 X0 Y0 R5 F100\n").line == 2
    assert error_of("G0 X0 Y0\nG2 X10 Y0 R2 F100\n").line == 2  # R far below half the chord


def test_full_circles_and_turns() -> None:
    # Center format: "It is OK if the end point of the arc is the same as the current location"
    # and "No axis words and one or more offsets must be programmed for full circles. The 'P' word
    # defaults to 1"; "if a 180 degree arc is programmed with a P2, the resulting motion will be
    # 1 1/2 rotations".
    one = parse("G0 X0 Y0\nG2 I5 F100\n")[1:]
    same = parse("G0 X0 Y0\nG2 X0 Y0 I5 F100\n")[1:]
    two = parse("G0 X0 Y0\nG3 I5 P2 F100\n")[1:]
    assert untexted(one) == untexted(same)
    assert _radii(one, (5 * MM, 0.0)) == pytest.approx([5 * MM] * len(one), abs=1e-15)
    assert xy(one[-1]) == (0.0, 0.0)
    assert max(s.x for s in one) == pytest.approx(10 * MM, abs=0.01 * MM)  # the far side
    assert len(two) == 2 * len(one)
    half_p2 = parse("G0 X0 Y0\nG2 X10 Y0 I5 P2 F100\n")[1:]
    half = parse("G0 X0 Y0\nG2 X10 Y0 I5 F100\n")[1:]
    assert len(half_p2) == 3 * len(half)  # 540 degrees against 180
    assert error_of("G2 I5 P1.5 F100\n").line == 1  # "The P word must be an integer."


def test_arc_segments_are_within_the_chord_tolerance() -> None:
    for tolerance_mm in (0.01, 0.001, 0.1):
        steps = parse("G0 X0 Y0\nG3 I-50 F100\n", chord_tolerance=tolerance_mm * MM)
        points = [(0.0, 0.0)] + [xy(s) for s in steps[1:]]
        sagitta = _max_sagitta(points, (-50 * MM, 0.0), 50 * MM)
        assert sagitta <= tolerance_mm * MM * (1 + 1e-9)
        assert sagitta >= 0.5 * tolerance_mm * MM  # not needlessly fine


def test_arc_inner_points_blend_and_its_end_follows_the_path_mode() -> None:
    g61 = parse("G0 X0 Y0\nG2 X10 Y0 I5 F100\n")[1:]
    g64 = parse("G64 P0.05\nG0 X0 Y0\nG2 X10 Y0 I5 F100\n")[1:]
    assert all(s.blend for s in g61[:-1]) and not g61[-1].blend
    assert all(s.blend and s.blend_tolerance == pytest.approx(0.05 * MM) for s in g64)


def test_b_turns_at_a_constant_rate_along_an_arc() -> None:
    # G2/G3: "If a line of code makes an arc and includes rotary axis motion, the rotary axes turn
    # at a constant rate so that the rotary motion starts and finishes when the XYZ motion starts
    # and finishes."
    steps = parse("G0 X0 Y0 B0\nG3 X10 Y0 I5 B90 F100\n")[1:]
    centre = (5 * MM, 0.0)
    for s in steps:
        turned = (math.atan2(s.y - centre[1], s.x - centre[0]) - math.pi) % (2 * math.pi)
        assert s.beta == pytest.approx(turned / math.pi * math.radians(90), abs=1e-12)


def test_arc_centre_incremental_by_default_and_absolute_under_g90_1() -> None:
    # G90.1/G91.1: "G91.1 - incremental distance mode for I, J & K offsets" (the default);
    # "G90.1 - absolute distance mode ... When G90.1 is in effect I and J both must be specified".
    incremental = parse("G0 X10 Y0\nG3 X0 Y10 I-10 J0 F100\n")
    absolute = parse("G0 X10 Y0\nG90.1 G3 X0 Y10 I0 J0 F100\n")
    assert flat([xy(s) for s in absolute]) == pytest.approx(flat([xy(s) for s in incremental]), abs=1e-15)
    assert _radii(absolute[1:], (0.0, 0.0)) == pytest.approx([10 * MM] * (len(absolute) - 1))
    assert error_of("G0 X10 Y0\nG90.1 G3 X0 Y10 I0 F100\n").line == 2
    # Under G90 the centre is absolute only with G90.1; G91 does not change I, J.
    assert untexted(parse("G91 G0 X10\nG3 X-10 Y10 I-10 F100\n")) == untexted(incremental)


def test_radius_to_end_differs_from_radius_to_start_linuxcnc_tolerance() -> None:
    # Center format: "It is an error if: ... the distance from the current point to the center
    # differs from the distance from the end point to the center by more than (.05 inch/.5 mm) OR
    # ((.0005 inch/.005mm) AND .1% of radius)." Start (0, 0), centre (r1, 0) with I; the end is on
    # a circle of radius r2 about the centre.
    def arc(r1: float, r2: float, unit: str = "G21") -> str:
        return (f"{unit} G0 X0 Y0\nG2 X{r1:.6f} Y{r2:.6f} I{r1:.6f} F100\n")

    assert parse(arc(10.0, 10.009))                  # 0.009 mm: more than 0.005 but below 0.1 %
    assert parse(arc(1.0, 1.004))                    # 0.004 mm: below 0.005 mm
    assert error_of(arc(10.0, 10.02)).line == 2      # 0.02 mm: above 0.005 mm and 0.1 % (0.01)
    assert error_of(arc(1000.0, 1000.6)).line == 2   # 0.6 mm: above 0.5 mm, though only 0.06 %
    assert parse(arc(1000.0, 1000.4))                # 0.4 mm: 0.04 %, below 0.5 mm
    assert parse(arc(1.0, 1.0004, "G20"))            # 0.0004 inch: below 0.0005 inch
    assert error_of(arc(1.0, 1.002, "G20")).line == 2  # 0.002 inch: above 0.0005 inch and 0.1 %
    error = error_of(arc(10.0, 10.02))
    assert "radius to end of arc differs from radius to start" in error.problem


def test_a_spiral_within_the_tolerance_ends_exactly_at_the_end_point() -> None:
    steps = parse("G0 X0 Y0\nG2 X10 Y10.009 I10 F100\n")
    assert xy(steps[-1]) == (10 * MM, 10.009 * MM)


def test_arc_errors() -> None:
    assert "no centre" in error_of("G0 X0 Y0\nG2 X10 Y0 F100\n").problem  # no I, J or R
    assert "both" in error_of("G0 X0 Y0\nG2 X10 Y0 I5 R5 F100\n").problem
    assert error_of("G0 X0 Y0\nG2 X10 Y0 I0 J0 F100\n").line == 2  # centre at the start
    assert error_of("G0 X0 Y0\nG2 X10 Y0 I5\n").line == 2  # no feed rate
    assert "I word" in error_of("G1 X1 F100 I5\n").problem  # "i,j,k word with no Gx to use it"
    assert "R word" in error_of("G1 X1 F100 R5\n").problem


def test_the_modal_arc_continues_with_r_as_cam_writes_it() -> None:
    # Issue 11: "r1.996 x1.486 y-1.332" after a G2 is a G2 arc of radius 1.996.
    steps = parse("G21 G90 G0 X0 Y0\nG2 X1 Y1 I1 F300\nr1.996 x1.486 y-1.332\n")
    last = [s for s in steps if s.line == 3]
    assert last and xy(last[-1]) == pytest.approx((1.486 * MM, -1.332 * MM))
    # Every point of the line-3 arc is 1.996 mm from one centre: fit it from three points.
    (x1, y1), (x2, y2), (x3, y3) = (1 * MM, 1 * MM), xy(last[len(last) // 2]), xy(last[-1])
    d = 2 * (x1 * (y2 - y3) + x2 * (y3 - y1) + x3 * (y1 - y2))
    ux = ((x1**2 + y1**2) * (y2 - y3) + (x2**2 + y2**2) * (y3 - y1) + (x3**2 + y3**2) * (y1 - y2)) / d
    uy = ((x1**2 + y1**2) * (x3 - x2) + (x2**2 + y2**2) * (x1 - x3) + (x3**2 + y3**2) * (x2 - x1)) / d
    assert _radii(last, (ux, uy)) == pytest.approx([1.996 * MM] * len(last), rel=1e-9)


def test_inverse_time_arc_feed_is_its_length_over_its_time() -> None:
    # A half circle of radius 5 mm (length 5 pi mm) at G93 F6: 10 s.
    steps = parse("G0 X0 Y0\nG93 G2 X10 Y0 I5 F6\n")[1:]
    assert all(s.feed == pytest.approx(5 * math.pi * MM / 10.0) for s in steps)


# ---- programs with an error on a known line ---------------------------------------------------

CAM_PROGRAM = """%
(T1 D=6 - flat end mill)
G90 G94 G17 G91.1
G21
G54
T1 M6
S10000 M3
M8
G0 X-20 Y-20 B0
G1 X-20 Y20 F1200
G2 X20 Y20 I20 J0
G1 X20 Y-20
G3 X-20 Y-20 R20
G64 P0.01
G1 X0 Y0 B15
G4 P0.5
M9
M5
M30
%
"""


def test_a_cam_program_runs_and_reports_its_words_without_effect() -> None:
    result = program(CAM_PROGRAM)
    assert result.error is None and result.lines == CAM_PROGRAM.count("\n")
    assert {w.word for w in result.ignored} == {"T", "M6", "S", "M3", "M8", "G64 P", "M9", "M5"}
    kinds = [s.kind for s in result.steps]
    assert kinds[0] == "rapid" and kinds[-1] == "dwell" and kinds.count("dwell") == 1
    assert xy(result.steps[-2]) == pytest.approx((0.0, 0.0))


@pytest.mark.parametrize(("line", "replacement"), [
    (11, "G2 X20 Y20 I20.6 J0"),          # radius mismatch
    (12, "G1 X20 Y-20 Z-1"),              # Z without --ignore-z
    (13, "G3 X-20 Y-20 R1"),              # radius too small
    (10, "G41 G1 X-20 Y20 F1200"),        # cutter compensation
    (15, "G1 X0 Y0 B15 X1"),              # X twice
    (7, "S10000 M3 M4"),                  # two spindle codes
    (5, "G54.5"),                         # not a G code
])
def test_an_error_names_its_line_and_keeps_the_steps_before_it(line: int, replacement: str) -> None:
    lines = CAM_PROGRAM.splitlines()
    lines[line - 1] = replacement
    text = "\n".join(lines) + "\n"
    result = program(text)
    assert result.error is not None and result.error.line == line
    assert str(result.error).startswith(f"t.ngc:{line}:")
    assert all(s.line < line for s in result.steps)
    assert result.steps == tuple(s for s in program(CAM_PROGRAM).steps if s.line < line)
    with pytest.raises(errors.PartProgramError, match=f"t.ngc:{line}:"):
        parse(text)
