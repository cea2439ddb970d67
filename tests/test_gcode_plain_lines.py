"""The short way of part_program's interpreter for the common CAM line gives exactly what the
general way gives: the same steps, words without effect, notes and first error (message and
line), for hand-picked edge cases and for random programs.

The general way is the interpreter with its plain-line pattern replaced by one that matches
nothing, so every line goes through tokenising and the modal-group rules (pure logic: no ROS)."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pkm_controller import part_program
from pkm_controller.part_program import GcodeOptions, ParsedProgram, interpret_gcode

NEVER = re.compile(r"(?!)")
OFFSETS = GcodeOptions(work_offsets={"G55": (0.01, -0.02, 0.05)})


def both_ways(text: str, options: GcodeOptions | None = None, start: tuple[float, float, float] = (
        0.001, -0.002, 0.003)) -> tuple[ParsedProgram, ParsedProgram]:
    short = interpret_gcode(text, "t.ngc", start, options)
    plain_line = part_program._PLAIN_LINE
    part_program._PLAIN_LINE = NEVER
    try:
        general = interpret_gcode(text, "t.ngc", start, options)
    finally:
        part_program._PLAIN_LINE = plain_line
    return short, general


def assert_same(short: ParsedProgram, general: ParsedProgram) -> None:
    assert short.steps == general.steps
    assert short.ignored == general.ignored
    assert short.notes == general.notes
    assert str(short.error) == str(general.error)
    assert (short.error is None) == (general.error is None)


EDGE_CASES = [
    "G21 G90 F600\nG1 X10 Y5 B2\nX12\nY-3 B-1\nG0 X0 Y0\n",
    "G21 G90 F600\nG01 X10\nG00 Y2\nG1X3Y4B5F700\nN10G1X1\nN20 G1 X2.\nN30 G1 X.5\nN40 G1 X+1\n",
    "G21 G91 F600\nG1 X1 Y1\nX1\nB10\nG90 G1 X0\n",  # incremental
    "G20 G90 F10\nG1 X1 Y1\nG21\nG1 X1\n",  # inches, then mm
    "G21 G90 G55 F600\nG1 X1 Y2 B3\nG54\nG1 X1\n",  # work offsets
    "G21 G90 F600 G64 P0.02\nG1 X1\nG1 X2\nG61\nG1 X3\n",  # blending
    "G21 G90 F600\nG2 X2 Y0 I1 J0\nG3 X0 Y0 R1\nG2 I1 J0\nG3 X4 Y0 I1 J0 F300\n",  # arcs
    "G21 G90\nG1 X1\n",  # no feed rate: an error
    "G21 G90 F600\nG1 X1 F-5\n",  # negative feed: an error
    "G21 G90 F600\nG0 X1 F-5\nG1 X2\n",  # negative feed on a rapid: an error there
    "G21 G90\nG0 X1 F0\nG0 X2\nG1 X3\n",  # F0 is accepted with a rapid; the feed move refuses it
    "G21 G90 F0\nG1 X1\n",  # zero feed: an error
    "G21 G90 F600\nG0 X1 I2\n",  # I with G0: an error
    "G21 G90 F600\nG1 X1 R2\n",  # R with G1: an error
    "G21 G90\nX1\n",  # no motion mode: an error
    "G21 G90 F600\nG1 X1 Y2 X3\n",  # X twice: an error
    "G21 G90 F600\ng1 x1 y2\n",  # lower case
    "G21 G90 F600\nG1 X1 2.5 Y2\n",  # a space inside a number (X12.5)
    "G21 G90 F600\nG1 X 1 Y 2\n",  # a space after the letter
    "G21 G90 F600\nG1\tX1\tY2\n",  # tabs
    "G21 G90 F600\nG1 F700\nN5\nG1\nX2\n",  # lines without axis words
    "G21 G90 G93\nG1 X1 F60\nG1 X2\n",  # inverse time, the second line lacks F: an error
    "G21 G90 F600\nN10.5 G1 X1\nN10. G1 X2\n",  # line numbers, the second refused
    "G21 G90 F600\nG1 X1 (comment) Y2\nG1 X3 ; comment\n",
    "G21 G90 F600\nG1 X1 B1 I1\n",  # I with G1: an error
    "G21 G90 F600\nG2 X1 Y1\n",  # an arc without centre or radius: an error
]


@pytest.mark.parametrize("text", EDGE_CASES)
def test_edge_cases_read_the_same_both_ways(text: str) -> None:
    assert_same(*both_ways(text, OFFSETS))


def test_the_short_way_is_taken_by_cam_lines() -> None:
    # The comparison above would hold trivially if no line matched: the common lines must.
    for line in ("N10 G1 X-2.095 Y0.906 B-0.428", "G01 X1 Y2", "X1.5", "G2 X1 Y1 I0.5 J0.5 F300",
                 "N20G0X1Y2B3"):
        assert part_program._PLAIN_LINE.fullmatch(line) is not None, line
    for line in ("g1 x1", "G1 X 1", "G1 X1 Y2 X3", "G1 Z1", "G10 X1", "G1.0 X1", "G1 X1 (c)"):
        assert part_program._PLAIN_LINE.fullmatch(line) is None, line


NUMBERS = st.sampled_from(["0", "1", "-2.5", "12.", ".5", "+3", "0.001", "-0", "250", "1.2.3", "-"])
WORDS = st.one_of(
    st.sampled_from(["G0", "G1", "G01", "G2", "G3", "G03", "G90", "G91", "G20", "G21", "G54", "G55",
                     "G61", "G64", "G93", "G94", "G17", "M3", "S1000", "N10", "N7.5", "M2"]),
    st.builds(lambda letter, number: letter + number, st.sampled_from(list("XYBIJRFP")), NUMBERS),
)
LINES = st.lists(WORDS, min_size=1, max_size=6).map(lambda words: " ".join(words))
PROGRAMS = st.lists(LINES, min_size=1, max_size=12).map(
    lambda lines: "G21 G90 F600\n" + "\n".join(lines) + "\n")


@settings(max_examples=300, deadline=None)
@given(PROGRAMS)
def test_random_programs_read_the_same_both_ways(text: str) -> None:
    assert_same(*both_ways(text, OFFSETS))
