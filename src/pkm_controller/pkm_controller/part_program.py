"""Part programs: a CSV of waypoints and G-code in LinuxCNC's dialect, parsed into `ProgramStep`s.

Standard library only, and pure: text in, steps out. Parsing checks syntax, modal rules and
units; whether a pose is inside the machine's workspace is for safety.check_pose (see
program_check.py, which checks every point of the expanded path before motion starts).

CSV (metres, radians, m/s, s): a header line naming the columns, `x,y,beta` required, `feed`
and `dwell` optional, in any order; blank lines and `#` comments (whole-line or trailing) are
allowed. Each row is a feed move to (x, y, beta) (feed 0 or empty = the machine's default feed),
followed by a dwell when the dwell column is > 0.

G-code: RS274/NGC as LinuxCNC reads it (its "G-code Overview", "G-Codes" and "M-Codes"
reference pages), for this machine: X, Y are the tool centre point (mm under G21, inches under
G20), B is beta in degrees; there is no Z axis (Z words are refused naming the line, or with
GcodeOptions.ignore_z skipped). Modal state as LinuxCNC keeps it: motion mode G0/G1/G2/G3/G80,
G17 (the only plane), G20/G21, G90/G91, G90.1/G91.1 (default G91.1), G93/G94 (default G94),
G54-G59.3 (offsets from GcodeOptions.work_offsets, zero otherwise), G61/G61.1/G64 [P] (default
G61 here, an exact stop at each move), F, with the order of execution of the items of a line as
LinuxCNC's reference lists it (feed mode, F, S, T, M6, M3-M5, M7-M9, G4, plane, units, G40, G49,
coordinate system, path mode, distance modes, motion, M0/M1/M2/M30). Arcs G2/G3 in XY (I J
centre, or R radius with negative R for the long arc, full circles, P turns) are expanded into
straight segments within GcodeOptions.chord_tolerance. Words that have no effect on this machine
(S, T, M3-M9, G40, G49, G80, G64 Q) are accepted and counted (`ParsedProgram.ignored`);
every other word is refused with a PartProgramError naming the line and the word. The README's
"G-code dialect" section lists them.

Where this module differs from LinuxCNC, on purpose: a file needs neither M2/M30 nor '%' lines
(LinuxCNC refuses a file with neither; here it ends at the end of the file, with a note); the
default path mode is G61 (exact stop), as before arcs existed here.
"""

from __future__ import annotations

import gc
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, Protocol

from pkm_controller.errors import InputError, PartProgramError

if TYPE_CHECKING:
    # Types only: this module imports nothing but the standard library at run time.
    from pkm_controller.kinematics import Vec3

MM = 1e-3
"""Metres per millimetre."""
INCH = 25.4e-3
"""Metres per inch."""
MM_PER_MIN = 1e-3 / 60.0
"""(m/s) per (mm/min)."""
DEFAULT_CHORD_TOLERANCE = 1e-5
"""Largest distance (m) between an arc and the straight segments that replace it: 0.01 mm."""


class ProgramStep(NamedTuple):
    """One step of a part program (immutable; a NamedTuple rather than a frozen dataclass because
    the parser makes one per point of the expanded path, and this is four times cheaper).

    kind: "move" (feed move), "rapid" (G0), "dwell" (G4) or "pause" (M0/M1: wait for the
    user). x, y, beta: absolute target pose (m, m, rad; for a dwell or a pause, the pose held).
    feed: m/s (0 = the machine's default feed for a move, its maximum for a rapid). dwell_s: s
    (dwell only). line: 1-based source line. text: the source line as written. An arc is
    several "move" steps of the same line (its segments).
    """

    kind: str
    x: float
    y: float
    beta: float
    feed: float
    dwell_s: float
    line: int
    text: str
    blend: bool = False
    """The move's end may be blended into the next move (G64 in force, or a point inside an
    arc): no exact stop there."""
    blend_tolerance: float | None = None
    """G64 P tolerance (m) in force for a blended end; None = the controller's own. The
    ToolTrajectory message has no field for it: on the machine the controller's
    blend_tolerance parameter applies (the offline limiter honours it, see
    trajectory.waypoints_from_program)."""


_new_step = tuple.__new__
"""ProgramStep's own constructor without its Python-level __new__ (all fields given, in order):
what the parser's loops use for the points of a long program (0.3 us a point instead of 0.6)."""


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------

_CSV_REQUIRED = ("x", "y", "beta")
_CSV_OPTIONAL = ("feed", "dwell")


def _strip_hash_comment(line: str) -> str:
    return line.split("#", 1)[0].strip()


def _parse_number(text: str, source: str, line: int, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise PartProgramError(source, line, f"{what} = '{text}' is not a number") from None
    if not math.isfinite(value):
        raise PartProgramError(source, line, f"{what} = '{text}' is not a finite number")
    return value


def parse_csv(text: str, source: str = "<csv>") -> list[ProgramStep]:
    """Parse a CSV part program (see the module docstring); raises PartProgramError."""
    steps: list[ProgramStep] = []
    columns: list[str] | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        content = _strip_hash_comment(raw)
        if not content:
            continue
        cells = [cell.strip() for cell in content.split(",")]
        if columns is None:
            names = [cell.lower() for cell in cells]
            for name in names:
                if name not in _CSV_REQUIRED + _CSV_OPTIONAL:
                    raise PartProgramError(
                        source, number, f"unknown column '{name}' in the header (columns: x, y, beta, "
                        "and optionally feed, dwell)")
            for name in set(names):
                if names.count(name) > 1:
                    raise PartProgramError(source, number, f"column '{name}' appears twice in the header")
            missing = [name for name in _CSV_REQUIRED if name not in names]
            if missing:
                raise PartProgramError(
                    source, number, f"header lacks column(s) {', '.join(missing)}: the first line must "
                    "name the columns, e.g. 'x,y,beta,feed,dwell'")
            columns = names
            continue
        if len(cells) != len(columns):
            raise PartProgramError(source, number,
                                   f"{len(cells)} values for {len(columns)} columns ({', '.join(columns)})")
        values: dict[str, float] = {}
        for name, cell in zip(columns, cells, strict=True):
            if cell == "" and name in _CSV_OPTIONAL:
                values[name] = 0.0
                continue
            if cell == "":
                raise PartProgramError(source, number, f"{name} is empty")
            values[name] = _parse_number(cell, source, number, name)
        feed = values.get("feed", 0.0)
        dwell = values.get("dwell", 0.0)
        if feed < 0.0:
            raise PartProgramError(source, number, f"feed = {feed} m/s is negative")
        if dwell < 0.0:
            raise PartProgramError(source, number, f"dwell = {dwell} s is negative")
        x, y, beta = values["x"], values["y"], values["beta"]
        text_line = raw.rstrip("\n")
        steps.append(ProgramStep("move", x, y, beta, feed, 0.0, number, text_line))
        if dwell > 0.0:
            steps.append(ProgramStep("dwell", x, y, beta, 0.0, dwell, number, text_line))
    if columns is None:
        raise PartProgramError(source, 1, "empty CSV: a header line 'x,y,beta[,feed][,dwell]' is required")
    return steps


# --------------------------------------------------------------------------------------------
# G-code
# --------------------------------------------------------------------------------------------

WORK_OFFSET_CODES = ("G54", "G55", "G56", "G57", "G58", "G59", "G59.1", "G59.2", "G59.3")
"""LinuxCNC's coordinate systems 1-9, in order."""

_MAX_ARC_SEGMENTS = 1_000_000


@dataclass(frozen=True)
class GcodeOptions:
    """How G-code is read on this machine.

    ignore_z: accept Z words (2D contour programs): a move with only Z is skipped and counted,
    a Z word beside X/Y/B is dropped, an arc with Z (a helix) runs as its XY arc.
    chord_tolerance: largest distance (m) between an arc and its straight segments (> 0).
    block_delete: skip lines that start with '/' (LinuxCNC's block delete switch on).
    work_offsets: origin (x m, y m, beta rad, in pkm_base) of each coordinate system by its
    G code ("G54" ... "G59.3"); missing ones are zero.
    """

    ignore_z: bool = False
    chord_tolerance: float = DEFAULT_CHORD_TOLERANCE
    block_delete: bool = True
    work_offsets: Mapping[str, Vec3] = field(default_factory=dict)

    def __post_init__(self) -> None:
        tol = self.chord_tolerance
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0.0):
            raise InputError(f"chord tolerance must be a finite number > 0 m, got {tol!r}")
        for code, offset in self.work_offsets.items():
            if code not in WORK_OFFSET_CODES:
                raise InputError(f"work offset '{code}': not a coordinate system "
                                 f"(expected one of {', '.join(WORK_OFFSET_CODES)})")
            if len(offset) != 3 or not all(math.isfinite(v) for v in offset):
                raise InputError(f"work offset {code} = {offset!r}: expected three finite numbers "
                                 "(x m, y m, beta rad)")


@dataclass(frozen=True)
class IgnoredWord:
    """A word accepted without effect on this machine: the word (or what was skipped), why it
    has no effect, the first line it appears on and how often it appears."""

    word: str
    reason: str
    first_line: int
    count: int


@dataclass(frozen=True)
class ParsedProgram:
    """A parsed part program: its steps, the number of lines of its file, the words accepted
    without effect, notes (LinuxCNC differences met), and the first error (None when the whole
    program was read; else the steps are those before the failing line)."""

    source: str
    steps: tuple[ProgramStep, ...]
    lines: int
    ignored: tuple[IgnoredWord, ...] = ()
    notes: tuple[str, ...] = ()
    error: PartProgramError | None = None


# One word: a letter and a number as LinuxCNC writes them (an optional sign, digits with at most
# one decimal point, at least one digit). The line is matched once whitespace and comments are
# gone ("Spaces and tabs are allowed anywhere on a line of code").
_WORD = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))")
_WORDS = re.compile(r"(?:[A-Z][-+]?(?:\d+\.?\d*|\.\d+))+")
_LETTER = re.compile(r"([A-Z])")
_LINE_NUMBER = re.compile(r"\d+(?:\.\d+)?")
_NUMBER = r"([-+]?+(?:\d++\.?+\d*+|\.\d++))"
_PLAIN_LINE = re.compile(  # possessive: a number or a space once read is never given back
    r"(?:N\d++(?:\.\d++)?+\s*+)?+(?:G(0?[0-3])\s*+)?+"
    + "".join(rf"(?:{letter}{_NUMBER}\s*+)?+" for letter in "XYBIJRF"))
"""The line most CAM programs are made of, as they write it: "[N..] [G0|G1|G2|G3] [X..] [Y..]
[B..] [I..] [J..] [R..] [F..]", upper case, in this order, nothing else. Such a line is read
without tokenising (execute_plain); any other line (and every error) the general way, with the
same rules. A space inside a word ("X1 2.5") does not match, so it is read the general way."""

# G codes by ten times their number (G61.1 -> 611) -> LinuxCNC modal group.
_G_GROUPS: dict[int, int] = {
    0: 1, 10: 1, 20: 1, 30: 1, 800: 1,  # motion
    40: 0,  # dwell (non-modal)
    170: 2,  # plane
    200: 6, 210: 6,  # units
    400: 7,  # cutter compensation off
    490: 8,  # tool length offset off
    540: 12, 550: 12, 560: 12, 570: 12, 580: 12, 590: 12, 591: 12, 592: 12, 593: 12,
    610: 13, 611: 13, 640: 13,  # path control
    900: 3, 910: 3,  # distance mode
    901: 4, 911: 4,  # arc distance mode
    930: 5, 940: 5,  # feed rate mode
}
_G_BY_TEXT = {text: code for code in (0, 10, 20, 30) for text in (str(code // 10), f"0{code // 10}")}
"""The motion codes as CAM writes them most often ("1", "01"): read without arithmetic."""
_G_GROUP_NAMES = {0: "non-modal", 1: "motion", 2: "plane", 3: "distance mode", 4: "arc distance mode",
                  5: "feed rate mode", 6: "units", 7: "cutter compensation", 8: "tool length offset",
                  12: "coordinate system", 13: "path control"}
_WORK_OFFSET_BY_CODE = {540: "G54", 550: "G55", 560: "G56", 570: "G57", 580: "G58", 590: "G59",
                        591: "G59.1", 592: "G59.2", 593: "G59.3"}


def _g_refusal(code10: int) -> str:
    """Why a G code (ten times its number) is refused on this machine."""
    reasons: list[tuple[tuple[int, ...], str]] = [
        ((180, 190), "this machine has one plane, XY (G17); G18/G19 select planes with Z"),
        ((171, 181, 191), "the UVW planes need U, V, W axes, which this machine has not"),
        ((50, 51, 52, 53), "splines and NURBS (G5, G5.1, G5.2/G5.3) are not supported"),
        ((70, 80), "lathe diameter/radius modes (G7/G8): this machine is not a lathe"),
        ((100,), "G10 (tool table and coordinate system data) is not supported: work offsets come "
                 "from the machine file"),
        ((280, 281, 300, 301), "no home position is defined for this machine (G28/G30)"),
        ((330, 331), "spindle-synchronised motion (G33): this machine has no spindle"),
        ((382, 383, 384, 385), "probing (G38.n): this machine has no probe"),
        ((410, 420, 411, 421), "cutter radius compensation (G41/G42) is not supported"),
        ((430, 431, 432), "tool length offsets (G43) are not supported: this machine has no Z axis"),
        ((520,), "local offsets (G52) are not supported"),
        ((530,), "moves in machine coordinates (G53) are not supported"),
        ((700, 710, 711, 712, 720, 721, 722, 730, 740, 760, 810, 820, 830, 840, 850, 860, 870, 880,
          890), "canned cycles (G70-G89) are not supported"),
        ((920, 921, 922, 923), "G92 offsets are not supported: work offsets (G54-G59.3) come from "
                               "the machine file"),
        ((950,), "feed per revolution (G95): this machine has no spindle"),
        ((960, 970), "spindle speed modes (G96/G97): this machine has no spindle"),
        ((980, 990), "canned-cycle return modes (G98/G99): canned cycles are not supported"),
    ]
    for codes, reason in reasons:
        if code10 in codes:
            return reason
    return ("not a G code of this machine (supported: G0-G4, G17, G20/G21, G40, G49, G54-G59.3, "
            "G61, G61.1, G64, G80, G90/G91, G90.1/G91.1, G93/G94)")


# M codes -> LinuxCNC modal group; M7 and M8 may share a line (both coolants on).
_M_GROUPS = {0: 4, 1: 4, 2: 4, 30: 4, 3: 7, 4: 7, 5: 7, 6: 6, 7: 8, 8: 8, 9: 8}
_NO_SPINDLE = "this machine has no spindle"
_NO_COOLANT = "this machine has no coolant"
_M_NO_EFFECT = {3: f"spindle on: {_NO_SPINDLE}", 4: f"spindle on: {_NO_SPINDLE}",
                5: f"spindle off: {_NO_SPINDLE}", 6: "tool change: this machine has one tool",
                7: f"mist coolant: {_NO_COOLANT}", 8: f"flood coolant: {_NO_COOLANT}",
                9: f"coolant off: {_NO_COOLANT}"}

_VALUE_LETTERS = frozenset("XYBZFSTPQRIJ")
_PLAIN_LETTERS = frozenset("NGXYBFIJR")
"""Letters of the common line that execute reads the short way."""
_RARE_LETTERS = frozenset("ZPQRIJST")
"""Value letters that need a check against the G codes of their line (Z, P, Q, R, I, J) or are
accepted without effect (S, T)."""
"""Letters of words that carry a value (axes, feed, arguments): at most one of each per line."""
_NO_AXIS = "this machine has no {letter} axis (its axes: X, Y, B)"
_LETTER_REFUSALS = {
    "A": _NO_AXIS, "C": _NO_AXIS, "U": _NO_AXIS, "V": _NO_AXIS, "W": _NO_AXIS,
    "D": "D word: cutter radius compensation is not supported",
    "H": "H word: tool length offsets are not supported",
    "K": "K offset: arcs are in the XY plane only (centre with I, J)",
    "L": "L word: G10 and canned cycles are not supported",
    "O": "O-words (subroutines and flow control) are not supported",
}

_ARC_TOLERANCES = {MM: (0.5 * MM, 0.005 * MM), INCH: (0.05 * INCH, 0.0005 * INCH)}
"""Radius mismatch allowed between the start and the end of a centre-format arc, by length unit:
(absolute, small) in metres. LinuxCNC's G-code reference, "G2, G3 Arc Move", "Center Format
Arcs": it is an error if "the distance from the current point to the center differs from the
distance from the end point to the center by more than (.05 inch/.5 mm) OR ((.0005 inch/.005mm)
AND .1% of radius)". The same rule bounds how far an R-format radius may fall short of half the
chord (a choice of this module: LinuxCNC's page does not say)."""
_SAME_POINT = 1e-9
"""Points closer than this (m) are the same point (a full circle's end, an R arc's error)."""


def _comment_free_chunks(line: str, source: str, number: int) -> list[str]:
    """The parts of a line between its comments: '(...)' anywhere, ';' to the end of the line
    (not inside parentheses). A word may not be split by a comment ("S(speed)100" is an error), so
    the parts are read separately."""
    chunks: list[str] = []
    current: list[str] = []
    depth = 0
    for ch in line:
        if depth == 0 and ch == ";":
            break
        if ch == "(":
            if depth:
                raise PartProgramError(source, number, "nested '(' in a comment")
            depth = 1
            chunks.append("".join(current))
            current = []
            continue
        if ch == ")":
            if not depth:
                raise PartProgramError(source, number, "')' without '('")
            depth = 0
            continue
        if not depth:
            current.append(ch)
    if depth:
        raise PartProgramError(source, number, "comment '(' not closed on this line")
    chunks.append("".join(current))
    return chunks


def _unreadable(compact: str, source: str, number: int) -> PartProgramError:
    """The error for a line part that is not a sequence of words, naming what cannot be read."""
    position = 0
    upper = compact.upper()
    while position < len(upper):
        match = _WORD.match(upper, position)
        if match is None:
            break
        position = match.end()
    rest = compact[position:] or compact
    if re.match(r"(?:N\d+(?:\.\d+)?)?O", upper):
        problem = f"'{compact}': O-words (subroutines and flow control) are not supported"
    elif "#" in compact:
        problem = f"'{rest}': parameters ('#') are not supported"
    elif "[" in compact or "]" in compact:
        problem = f"'{rest}': expressions ('[...]') are not supported"
    elif rest[0] in "@^":
        problem = f"'{rest}': polar coordinates ('@', '^') are not supported"
    else:
        problem = f"cannot read '{rest}': expected a word like G1 or X12.5"
    return PartProgramError(source, number, problem)


def _tokens(content: str, source: str, number: int) -> list[str]:
    """The words of a comment-free line part (whitespace dropped, upper case) as one flat list:
    letter, number text, letter, number text, ..."""
    written = "".join(content.split())
    compact = written.upper()
    if not compact:
        return []
    if _WORDS.fullmatch(compact) is None:
        raise _unreadable(written, source, number)  # named as written, without the spaces
    # Once the line is known to be words, splitting at the letters is the cheapest way to them.
    return _LETTER.split(compact)[1:]


class _Interpreter:
    """LinuxCNC's modal state for this machine, fed one line at a time (see the module
    docstring). Positions are machine coordinates in pkm_base: m, m, rad."""

    def __init__(self, source: str, start_pose: Vec3, options: GcodeOptions) -> None:
        self.source = source
        self.options = options
        self.x, self.y, self.beta = (float(v) for v in start_pose)
        self.steps: list[ProgramStep] = []
        self.ignored: dict[str, tuple[str, int, int]] = {}  # key -> (reason, first line, count)
        self.notes: list[str] = []
        # Modal state at the start of a program (LinuxCNC's defaults; G61 here).
        self.motion: int | None = None  # 0, 10, 20, 30 (ten times the G number); None after G80
        self.unit = MM
        self.incremental = False
        self.arc_incremental = True  # G91.1
        self.inverse_time = False  # G93
        self.feed_number: float | None = None  # the F number in force (G94), in units per minute
        self.offset: Vec3 = self._work_offset("G54")
        self.blend = False  # G61 / G61.1
        self.blend_tolerance: float | None = None  # G64 P, m

    # ---- helpers -------------------------------------------------------------------------

    def _work_offset(self, code: str) -> Vec3:
        offset = self.options.work_offsets.get(code, (0.0, 0.0, 0.0))
        return (float(offset[0]), float(offset[1]), float(offset[2]))

    def fail(self, number: int, problem: str) -> PartProgramError:
        return PartProgramError(self.source, number, problem)

    def ignore(self, key: str, reason: str, number: int) -> None:
        entry = self.ignored.get(key)
        self.ignored[key] = (reason, number, 1) if entry is None else (entry[0], entry[1], entry[2] + 1)

    def _g_code(self, text: str, number: int) -> int:
        known = _G_BY_TEXT.get(text)
        if known is not None:
            return known
        value = float(text)
        code10 = round(value * 10.0)
        # "A decimal number which is intended to represent an integer is considered close enough
        # if it is within 0.0001 of an integer value" (G codes multiplied by ten).
        if value < 0.0 or abs(value * 10.0 - code10) > 1e-4:
            raise self.fail(number, f"'G{text}' is not a G code")
        if code10 not in _G_GROUPS:
            raise self.fail(number, f"'G{text}': {_g_refusal(code10)}")
        return code10

    def _m_code(self, text: str, number: int) -> int:
        value = float(text)
        code = round(value)
        if value < 0.0 or abs(value - code) > 1e-4:
            raise self.fail(number, f"'M{text}' is not an M code")
        if code == 60:
            raise self.fail(number, f"'M{text}': pallet change (M60) is not supported")
        if code not in _M_GROUPS:
            raise self.fail(number, f"'M{text}': not an M code of this machine (supported: M0, M1, "
                                    "M2, M30; without effect: M3-M9)")
        return code

    # ---- one line ------------------------------------------------------------------------

    def execute_plain(self, number: int, text: str, match: re.Match[str]) -> bool:
        """Run a line that matched _PLAIN_LINE; False (nothing done) when it needs the general
        way: a line whose words the modal state makes special (no motion mode, arc words with
        G0/G1, G93, no axis words) or that may be an error, which the general way reports."""
        g_text, x, y, b, i, j, r, f = match.groups()
        code = self.motion if g_text is None else _G_BY_TEXT[g_text]
        if code is None or self.inverse_time or (x is None and y is None and b is None):
            return False
        if code == 20 or code == 30:
            vals = {letter: value for letter, value in zip("XYBIJRF", match.groups()[1:], strict=True)
                    if value is not None}
            line_f = self._set_feed(number, vals) if f is not None else None
            if g_text is not None:
                self.motion = code
            self._arc(number, text, code, vals, line_f)
            return True
        if i is not None or j is not None or r is not None:
            return False
        feed_number = self.feed_number if f is None else float(f)
        if feed_number is None:
            if code == 10:
                return False
        elif feed_number < 0.0 or (code == 10 and feed_number == 0.0):
            return False
        # The linear move of _linear and _target, inline: this is most of a CAM program's lines.
        unit = self.unit
        if self.incremental:
            tx = self.x if x is None else self.x + float(x) * unit
            ty = self.y if y is None else self.y + float(y) * unit
            tb = self.beta if b is None else self.beta + math.radians(float(b))
        else:
            ox, oy, ob = self.offset
            tx = self.x if x is None else float(x) * unit + ox
            ty = self.y if y is None else float(y) * unit + oy
            tb = self.beta if b is None else math.radians(float(b)) + ob
        if code == 0:
            self.steps.append(_new_step(ProgramStep, ("rapid", tx, ty, tb, 0.0, 0.0, number, text,
                                                      self.blend, self.blend_tolerance)))
        else:
            assert feed_number is not None  # a G1 without a feed rate took the general way above
            self.steps.append(_new_step(ProgramStep, ("move", tx, ty, tb, feed_number * unit / 60.0, 0.0,
                                                      number, text, self.blend, self.blend_tolerance)))
        self.feed_number = feed_number
        self.motion = code
        self.x, self.y, self.beta = tx, ty, tb
        return True

    def execute(self, number: int, text: str, words: list[str]) -> bool:
        """Run the words of one line (letter, number text, letter, ...); True when the program
        ends here (M2/M30)."""
        # The lines most CAM programs are made of, "[N..] [G0|G1] X.. Y.. [B..] [F..]" and
        # "[N..] [G2|G3] X.. Y.. [B..] I.. J.. | R.. [F..]", take a short way with the same rules;
        # every other line (and every error) the general one.
        pairs = iter(words)
        vals = dict(zip(pairs, pairs, strict=False))
        if 2 * len(vals) == len(words) and vals.keys() <= _PLAIN_LETTERS:
            g_text = vals.pop("G", None)
            code = self.motion if g_text is None else _G_BY_TEXT.get(g_text)
            arc_words = "I" in vals or "J" in vals or "R" in vals
            if (code == 20 or code == 30 or ((code == 0 or code == 10) and not arc_words)) and (
                    "N" not in vals or (words[0] == "N" and vals["N"][0].isdigit()
                                        and vals["N"][-1].isdigit())):
                line_f = self._set_feed(number, vals) if "F" in vals else None
                if g_text is not None:
                    self.motion = code
                if "X" in vals or "Y" in vals or "B" in vals:
                    if code == 0 or code == 10:
                        self._linear(number, text, code, vals, line_f)
                    else:
                        self._arc(number, text, code, vals, line_f)
                elif arc_words:
                    self._arc(number, text, code, vals, line_f)  # a full circle
                return False
        return self._general(number, text, words)

    def _general(self, number: int, text: str, words: list[str]) -> bool:
        g: dict[int, tuple[int, str]] = {}  # modal group -> (code10, word)
        m: dict[int, tuple[int, str]] = {}  # modal group -> (code, word)
        coolant: list[int] = []
        vals: dict[str, str] = {}  # letter -> number text (the word is letter + text)
        first = True
        for letter, num in zip(words[::2], words[1::2], strict=True):
            if letter in _VALUE_LETTERS:
                if letter in vals:
                    raise self.fail(number, f"'{letter}{vals[letter]}' and '{letter}{num}': {letter} given "
                                            "twice")
                vals[letter] = num
            elif letter == "G":
                code10 = self._g_code(num, number)
                group = _G_GROUPS[code10]
                if group in g:
                    raise self.fail(number, f"'{g[group][1]}' and 'G{num}': two {_G_GROUP_NAMES[group]} "
                                            "codes on one line (one modal group)")
                g[group] = (code10, "G" + num)
            elif letter == "N":
                # "A line number is the letter N followed by an unsigned integer, optionally
                # followed by a period and another unsigned integer ... must be in the proper
                # place if used" (first, after the block delete '/').
                if not first:
                    raise self.fail(number, f"'N{num}': a line number must come first on the line")
                if not (num[0].isdigit() and num[-1].isdigit()):
                    raise self.fail(number, f"'N{num}': a line number is N and an unsigned number")
            elif letter == "M":
                word = "M" + num
                code = self._m_code(num, number)
                group = _M_GROUPS[code]
                if group == 8:  # coolant: M7 and M8 may both be on; M9 turns both off
                    if code in coolant or 9 in coolant or (code == 9 and coolant):
                        raise self.fail(number, f"'M{coolant[0]}' and '{word}': two M codes of one "
                                                "modal group on one line")
                    coolant.append(code)
                else:
                    if group in m:
                        raise self.fail(number, f"'{m[group][1]}' and '{word}': two M codes of one "
                                                "modal group on one line")
                    m[group] = (code, word)
                if len(m) + len(coolant) > 4:
                    raise self.fail(number, f"'{word}': more than four M words on one line")
            else:
                refusal = _LETTER_REFUSALS.get(letter)
                if refusal is not None:
                    raise self.fail(number, f"'{letter}{num}': {refusal.format(letter=letter)}")
                raise self.fail(number, f"unsupported word '{letter}{num}' (this machine reads G, M, N, "
                                        "X, Y, B, F, S, T, P, Q, R, I, J)")
            first = False
        return self._run(number, text, g, m, coolant, vals)

    def _run(self, number: int, text: str, g: dict[int, tuple[int, str]], m: dict[int, tuple[int, str]],
             coolant: list[int], vals: dict[str, str]) -> bool:
        # Which motion this line performs: a group-1 G code on the line, else the modal one if
        # the line has axis words ("executed again on the next line if one or more axis words is
        # available on the line"). G80 cancels the motion mode.
        axis_words = "X" in vals or "Y" in vals or "B" in vals or "Z" in vals
        motion_word = g.get(1) if g else None
        if motion_word is not None:
            motion: int | None = motion_word[0] if motion_word[0] != 800 else None
        else:
            motion = self.motion if axis_words else None
        arc = motion == 20 or motion == 30
        dwell = g.get(0) if g else None
        path = g.get(13) if g else None

        # Words that need a G code to use them, on this line (none on most lines).
        rare = not _RARE_LETTERS.isdisjoint(vals)
        if rare:
            if "Z" in vals and not self.options.ignore_z:
                what = "an arc with Z is a helix: " if arc else ""
                raise self.fail(number, f"'Z{vals['Z']}': {what}this machine has no Z axis (for a 2D "
                                        "contour program, --ignore-z skips Z-only moves)")
            if "P" in vals:
                users = [name for name, used in (("G4", dwell is not None), ("G64", path is not None
                                                                              and path[0] == 640),
                                                 ("G2/G3", arc)) if used]
                if not users:
                    raise self.fail(number, f"'P{vals['P']}': P word with no G4, G64, G2 or G3 to use it")
                if len(users) > 1:
                    raise self.fail(number, f"'P{vals['P']}': P word used by both {' and '.join(users)}")
            if "Q" in vals and (path is None or path[0] != 640):
                raise self.fail(number, f"'Q{vals['Q']}': Q word with no G64 to use it")
            if not arc:
                for letter in ("I", "J", "R"):
                    if letter in vals:
                        raise self.fail(number, f"'{letter}{vals[letter]}': {letter} word with no G2 or "
                                                "G3 to use it")

        # Feed rate mode, then F (LinuxCNC's order of execution).
        feed_mode = g.get(5) if g else None
        if feed_mode is not None:
            inverse = feed_mode[0] == 930
            if self.inverse_time and not inverse:
                self.feed_number = None  # "a new feed rate" must follow a switch to G94
            self.inverse_time = inverse
        line_f = self._set_feed(number, vals) if "F" in vals else None
        if rare and ("S" in vals or "T" in vals):
            for letter, reason in (("S", "spindle speed: this machine has no spindle"),
                                   ("T", "tool select: this machine has one tool")):
                if letter in vals:
                    value, word = float(vals[letter]), letter + vals[letter]
                    if value < 0.0:
                        raise self.fail(number, f"'{word}': negative {letter} number")
                    self.ignore(letter, reason, number)
        if m or coolant:
            for group in (6, 7):
                if group in m:
                    code = m[group][0]
                    self.ignore(f"M{code}", _M_NO_EFFECT[code], number)
            for code in coolant:
                self.ignore(f"M{code}", _M_NO_EFFECT[code], number)

        if g:
            # Dwell.
            if dwell is not None:
                if "P" not in vals:
                    raise self.fail(number, f"'{dwell[1]}': G4 dwell without P<seconds>")
                seconds = float(vals["P"])
                if seconds < 0.0:
                    raise self.fail(number, f"'{dwell[1]}': dwell P{seconds:g} s is negative")
                self.steps.append(ProgramStep("dwell", self.x, self.y, self.beta, 0.0, seconds, number,
                                              text))
            # Units, compensation modes, coordinate system, path mode, distance modes.
            units = g.get(6)
            if units is not None:
                self.unit = INCH if units[0] == 200 else MM
            if 7 in g:
                self.ignore("G40", "cutter compensation off: it is never on here", number)
            if 8 in g:
                self.ignore("G49", "tool length offset off: there is none here", number)
            system = g.get(12)
            if system is not None:
                self.offset = self._work_offset(_WORK_OFFSET_BY_CODE[system[0]])
            if path is not None:
                self._path_mode(number, path[0], vals)
            distance = g.get(3)
            if distance is not None:
                self.incremental = distance[0] == 910
            arc_distance = g.get(4)
            if arc_distance is not None:
                self.arc_incremental = arc_distance[0] == 911

        # Motion.
        if motion_word is not None:
            if motion_word[0] == 800:
                self.ignore("G80", "canned cycle off: there are none here (cancels the motion mode)",
                            number)
                if axis_words:
                    raise self.fail(number, f"'{motion_word[1]}' with axis words: G80 cancels the "
                                            "motion mode")
            self.motion = motion
        if motion == 0 or motion == 10:
            self._linear(number, text, motion, vals, line_f)
        elif motion == 20 or motion == 30:
            if axis_words or "I" in vals or "J" in vals or "R" in vals:
                self._arc(number, text, motion, vals, line_f)
        elif axis_words:
            raise self.fail(number, "axis words with no motion mode: start the move with G0, G1, G2 "
                                    "or G3")

        # Stop.
        stop = m.get(4) if m else None
        if stop is not None:
            if stop[0] in (0, 1):
                self.steps.append(ProgramStep("pause", self.x, self.y, self.beta, 0.0, 0.0, number, text))
            else:
                return True
        return False

    def _set_feed(self, number: int, vals: dict[str, str]) -> float | None:
        """The F word of a line: the feed number in force under G94; under G93 the F of this
        line's move only (returned)."""
        value = float(vals["F"])
        if value < 0.0:
            raise self.fail(number, f"'F{vals['F']}': negative feed rate")
        if self.inverse_time:
            return value
        self.feed_number = value
        return None

    def _path_mode(self, number: int, code10: int, vals: dict[str, str]) -> None:
        """G61 (exact path), G61.1 (exact stop): an exact stop at the end of each move here.
        G64 [P tolerance] [Q naive-CAM tolerance]: blend into the next move."""
        if code10 != 640:
            self.blend = False
            self.blend_tolerance = None
            return
        self.blend = True
        self.blend_tolerance = None
        if "P" in vals:
            tolerance, p_word = float(vals["P"]), "P" + vals["P"]
            if tolerance <= 0.0:
                raise self.fail(number, f"'{p_word}': G64 P tolerance must be > 0 (omit P for the "
                                        "controller's own tolerance)")
            self.blend_tolerance = tolerance * self.unit
            self.ignore("G64 P", "on the machine the controller blends within its own blend_tolerance "
                        "parameter: a ToolTrajectory carries no tolerance (the parsed program keeps "
                        "it)", number)
        if "Q" in vals:
            if float(vals["Q"]) < 0.0:
                raise self.fail(number, f"'Q{vals['Q']}': negative Q tolerance")
            self.ignore("G64 Q", "naive-CAM tolerance: collinear moves are not merged here", number)

    # ---- motion --------------------------------------------------------------------------

    def _target(self, vals: dict[str, str]) -> Vec3:
        unit = self.unit
        x, y, beta = self.x, self.y, self.beta
        if self.incremental:
            if "X" in vals:
                x += float(vals["X"]) * unit
            if "Y" in vals:
                y += float(vals["Y"]) * unit
            if "B" in vals:
                beta += math.radians(float(vals["B"]))
        else:
            ox, oy, ob = self.offset
            if "X" in vals:
                x = float(vals["X"]) * unit + ox
            if "Y" in vals:
                y = float(vals["Y"]) * unit + oy
            if "B" in vals:
                beta = math.radians(float(vals["B"])) + ob
        return x, y, beta

    def _feed(self, number: int, word: str, line_f: float | None, xy_length: float) -> float:
        """Feed (m/s) of a G1/G2/G3 move of xy_length (m) in the XY plane."""
        if self.inverse_time:
            # "an F word means the move should be completed in [one divided by the F number]
            # minutes ... an F word must appear on every line which has a G1, G2, or G3 motion".
            if line_f is None:
                raise self.fail(number, f"{word} under G93 (inverse time) without F on the line")
            if line_f <= 0.0:
                raise self.fail(number, f"{word} under G93 with F{line_f:g}: F must be > 0")
            if xy_length <= 0.0:
                raise self.fail(number, f"{word} under G93 with no X/Y motion: this machine's feed is "
                                        "the tool centre point's speed in XY; use G94 for a B-only move")
            return xy_length * line_f / 60.0
        if self.feed_number is None:
            raise self.fail(number, f"{word} feed move with no feed rate: give F (units per minute)")
        if self.feed_number <= 0.0:
            raise self.fail(number, f"{word} feed move at F{self.feed_number:g}: the feed rate must "
                                    "be > 0")
        return self.feed_number * self.unit / 60.0

    def _linear(self, number: int, text: str, motion: int, vals: dict[str, str],
                line_f: float | None) -> None:
        if not ("X" in vals or "Y" in vals or "B" in vals):
            if "Z" in vals:  # (ignore_z) a Z-only move: skipped
                self.ignore("Z", "Z-only moves skipped (--ignore-z): this machine has no Z axis",
                            number)
            return
        if "Z" in vals:
            self.ignore("Z beside X/Y/B", "Z words dropped from moves (--ignore-z)", number)
        x, y, beta = self._target(vals)
        if motion == 0:
            step = ProgramStep("rapid", x, y, beta, 0.0, 0.0, number, text, self.blend, self.blend_tolerance)
        else:
            feed = self._feed(number, "G1", line_f, math.hypot(x - self.x, y - self.y))
            step = ProgramStep("move", x, y, beta, feed, 0.0, number, text, self.blend, self.blend_tolerance)
        self.steps.append(step)
        self.x, self.y, self.beta = x, y, beta

    def _arc(self, number: int, text: str, motion: int, vals: dict[str, str],
             line_f: float | None) -> None:
        name = "G2" if motion == 20 else "G3"
        clockwise = motion == 20
        has_xy = "X" in vals or "Y" in vals
        if "Z" in vals:
            self.ignore("Z beside X/Y/B", "Z words dropped from moves (--ignore-z)", number)
        ex, ey, eb = self._target(vals)
        sx, sy = self.x, self.y
        unit = self.unit
        big, small = _ARC_TOLERANCES[unit]
        turns = 1
        if "P" in vals:
            p_value, p_word = float(vals["P"]), "P" + vals["P"]
            turns = round(p_value)
            if abs(p_value - turns) > 1e-4 or turns < 1:
                raise self.fail(number, f"'{p_word}': the number of turns P must be an integer >= 1")
        has_ij = "I" in vals or "J" in vals
        if has_ij and "R" in vals:
            raise self.fail(number, f"{name} with both I/J and R: give the centre or the radius")
        if "R" in vals:
            radius, r_word = float(vals["R"]), "R" + vals["R"]
            radius *= unit
            if not has_xy:
                raise self.fail(number, f"{name} {r_word}: an R-format arc needs X or Y (a full circle "
                                        "needs I/J)")
            dx, dy = ex - sx, ey - sy
            chord = math.hypot(dx, dy)
            if chord <= _SAME_POINT:
                raise self.fail(number, f"{name} {r_word}: an R-format arc may not end where it "
                                        "starts (a full circle needs I/J)")
            if radius == 0.0:
                raise self.fail(number, f"{name} {r_word}: zero radius")
            half = 0.5 * chord
            shortfall = half - abs(radius)
            if shortfall > big or (shortfall > small and shortfall > 0.001 * abs(radius)):
                raise self.fail(number, f"{name} {r_word}: radius {abs(radius) / unit:.6g} is smaller "
                                        f"than half the distance to the end point "
                                        f"({half / unit:.6g})")
            h = math.sqrt(max(0.0, radius * radius - half * half))
            # Unit normal to the chord on its left; G3 with R > 0 (the short arc) has its centre on
            # the left of the chord, G2 on the right; R < 0 (the long arc) on the other side.
            nx, ny = -dy / chord, dx / chord
            side = (1.0 if not clockwise else -1.0) * (1.0 if radius > 0.0 else -1.0)
            cx, cy = sx + 0.5 * dx + side * h * nx, sy + 0.5 * dy + side * h * ny
            full = False
        else:
            if not has_ij:
                raise self.fail(number, f"{name} with no centre (I, J) or radius (R)")
            if self.arc_incremental:
                cx = sx + float(vals.get("I", "0")) * unit
                cy = sy + float(vals.get("J", "0")) * unit
            else:
                # "When G90.1 is in effect I and J both must be specified with G2/3".
                if not ("I" in vals and "J" in vals):
                    raise self.fail(number, f"{name} under G90.1 (absolute arc centre) needs both I "
                                            "and J")
                cx = float(vals["I"]) * unit + self.offset[0]
                cy = float(vals["J"]) * unit + self.offset[1]
            full = not has_xy or math.hypot(ex - sx, ey - sy) <= _SAME_POINT
            if full:
                ex, ey = sx, sy
        r1 = math.hypot(sx - cx, sy - cy)
        r2 = math.hypot(ex - cx, ey - cy)
        if r1 <= _SAME_POINT:
            raise self.fail(number, f"{name}: the centre is at the start point (zero radius)")
        if r2 <= _SAME_POINT:
            raise self.fail(number, f"{name}: the centre is at the end point (zero radius)")
        mismatch = abs(r2 - r1)
        if mismatch > big or (mismatch > small and mismatch > 0.001 * r1):
            raise self.fail(number, f"{name}: radius to end of arc differs from radius to start: "
                                    f"r1 = {r1 / unit:.6g}, r2 = {r2 / unit:.6g} (allowed: "
                                    f"{big / unit:g}, or {small / unit:g} and 0.1 % of the radius)")
        a0 = math.atan2(sy - cy, sx - cx)
        a1 = math.atan2(ey - cy, ex - cx)
        # Angle turned in the arc's own direction, in (0, 2 pi]: the same angle (a full circle,
        # or radii within the tolerance) is one full turn; P adds P - 1 turns.
        turn = 2.0 * math.pi
        base = turn if full else ((a0 - a1) if clockwise else (a1 - a0)) % turn
        if base == 0.0:
            base = turn
        sweep = (base + turn * (turns - 1)) * (-1.0 if clockwise else 1.0)
        length = abs(sweep) * 0.5 * (r1 + r2)
        feed = self._feed(number, name, line_f, length)
        # Segments: the angle of each is at most the one whose sagitta r (1 - cos(theta / 2))
        # equals the chord tolerance (and at most 90 degrees, so that every arc keeps its shape).
        tol = self.options.chord_tolerance
        r_max = max(r1, r2)
        theta = math.pi / 2.0 if tol >= r_max else min(math.pi / 2.0, 2.0 * math.acos(1.0 - tol / r_max))
        count = max(1, math.ceil(abs(sweep) / theta - 1e-9))
        if count > _MAX_ARC_SEGMENTS:
            raise self.fail(number, f"{name}: {count} segments at a chord tolerance of {tol:g} m "
                                    f"(more than {_MAX_ARC_SEGMENTS}): raise the tolerance")
        # Point k of count is at the fraction k / count of the sweep, of the radius change (a spiral
        # when r1 != r2, ending exactly on the end point) and of the B motion.
        b0, db, dr, tolerance = self.beta, (eb - self.beta) / count, (r2 - r1) / count, self.blend_tolerance
        da = sweep / count
        cos, sin, append, new = math.cos, math.sin, self.steps.append, _new_step
        for k in range(1, count):
            r, angle = r1 + dr * k, a0 + da * k
            append(new(ProgramStep, ("move", cx + r * cos(angle), cy + r * sin(angle), b0 + db * k, feed,
                                     0.0, number, text, True, tolerance)))
        append(ProgramStep("move", ex, ey, eb, feed, 0.0, number, text, self.blend, tolerance))
        self.x, self.y, self.beta = ex, ey, eb

    def result(self, lines: int, error: PartProgramError | None) -> ParsedProgram:
        ignored = tuple(IgnoredWord(key, reason, first, count)
                        for key, (reason, first, count) in self.ignored.items())
        return ParsedProgram(self.source, tuple(self.steps), lines, ignored, tuple(self.notes), error)


def interpret_gcode(text: str, source: str = "<gcode>", start_pose: Vec3 = (0.0, 0.0, 0.0),
                    options: GcodeOptions | None = None) -> ParsedProgram:
    """Parse a G-code part program from start_pose (m, m, rad); the first bad line is returned
    as `ParsedProgram.error` (a PartProgramError naming the line and the word), with the steps
    before it. See parse_gcode for the raising form."""
    options = options or GcodeOptions()
    # The parse makes one tuple per point and no reference cycles: the cyclic garbage collector,
    # which would run every 700 new tuples and walk every one made so far, has nothing to find
    # (off, a 100 000-line program reads in 0.6 s instead of 0.95 s).
    collecting = gc.isenabled()
    gc.disable()
    try:
        return _interpret(text, source, start_pose, options)
    finally:
        if collecting:
            gc.enable()


def _interpret(text: str, source: str, start_pose: Vec3, options: GcodeOptions) -> ParsedProgram:
    interpreter = _Interpreter(source, start_pose, options)
    lines = text.splitlines()
    percent_open = False  # the file opened with a '%' line: the next one ends it
    seen_content = False
    ended = False
    skipped = 0
    number = 0
    try:
        for number, raw in enumerate(lines, start=1):
            stripped = raw.strip()
            if not stripped:
                continue
            if stripped == "%":
                if not seen_content:
                    percent_open = True
                    seen_content = True
                    continue
                if percent_open:
                    ended = True
                    break
                continue  # a '%' line in a file that did not open with one: nothing to do
            seen_content = True
            if stripped[0] == "/":
                if options.block_delete:
                    skipped += 1
                    continue
                stripped = stripped[1:]
            plain = _PLAIN_LINE.fullmatch(stripped)
            if plain is not None and interpreter.execute_plain(number, raw, plain):
                continue
            if "(" in stripped or ")" in stripped:
                words: list[str] = []
                for chunk in _comment_free_chunks(stripped, source, number):
                    words.extend(_tokens(chunk, source, number))
            else:
                words = _tokens(stripped.split(";", 1)[0] if ";" in stripped else stripped, source, number)
            if not words:
                continue
            if words[0] == "O" or (words[0] == "N" and len(words) > 2 and words[2] == "O"):
                raise interpreter.fail(number, "O-words (subroutines and flow control) are not "
                                               "supported")
            if interpreter.execute(number, raw, words):
                ended = True
                break
        if not ended:
            if percent_open:
                raise interpreter.fail(len(lines), "the file opens with a '%' line but has no closing "
                                                   "'%' line (or M2/M30)")
            interpreter.notes.append("no M2/M30 program end: the program ends at the end of the file "
                                     "(LinuxCNC would refuse it)")
    except PartProgramError as error:
        return interpreter.result(len(lines), error)
    if skipped:
        interpreter.notes.append(f"{skipped} line(s) starting with '/' skipped (block delete)")
    return interpreter.result(len(lines), None)


def parse_gcode(text: str, source: str = "<gcode>", start_pose: Vec3 = (0.0, 0.0, 0.0),
                options: GcodeOptions | None = None) -> list[ProgramStep]:
    """The steps of a G-code part program from start_pose (m, m, rad); raises
    PartProgramError naming the first bad line and the word."""
    program = interpret_gcode(text, source, start_pose, options)
    if program.error is not None:
        raise program.error
    return list(program.steps)


# --------------------------------------------------------------------------------------------
# Files and the demo program
# --------------------------------------------------------------------------------------------

GCODE_SUFFIXES = (".ngc", ".gcode", ".nc", ".tap")


def _read_text(path: str | Path) -> tuple[Path, bool, str]:
    file = Path(path)
    suffix = file.suffix.lower()
    if suffix != ".csv" and suffix not in GCODE_SUFFIXES:
        raise InputError(f"{file}: unknown part program type '{suffix}' (use .csv, or G-code: "
                         f"{', '.join(GCODE_SUFFIXES)})")
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"{file}: cannot read part program: {error}") from None
    return file, suffix == ".csv", text


def read_part_program(path: str | Path, start_pose: Vec3 = (0.0, 0.0, 0.0),
                      options: GcodeOptions | None = None) -> ParsedProgram:
    """Read a part program by its suffix (.csv; .ngc/.gcode/.nc/.tap); start_pose (m, m, rad)
    is where unspecified G-code axes start. A bad line comes back as `ParsedProgram.error`;
    raises InputError for an unknown suffix or an unreadable file."""
    file, is_csv, text = _read_text(path)
    if not is_csv:
        return interpret_gcode(text, str(file), start_pose, options)
    lines = len(text.splitlines())
    try:
        steps = parse_csv(text, str(file))
    except PartProgramError as error:
        return ParsedProgram(str(file), (), lines, error=error)
    return ParsedProgram(str(file), tuple(steps), lines)


def load_part_program(path: str | Path, start_pose: Vec3 = (0.0, 0.0, 0.0),
                      options: GcodeOptions | None = None) -> list[ProgramStep]:
    """The steps of a part program (see read_part_program). Raises InputError (unknown suffix,
    unreadable file) or PartProgramError (a bad line)."""
    program = read_part_program(path, start_pose, options)
    if program.error is not None:
        raise program.error
    return list(program.steps)


class _WorkspaceLike(Protocol):
    @property
    def center(self) -> tuple[float, float]: ...
    @property
    def side(self) -> float: ...
    @property
    def angle(self) -> float: ...


class _GeometryLike(Protocol):
    """What demo_program reads of a kinematics.Geometry (kept structural: stdlib only here)."""

    @property
    def workspace(self) -> _WorkspaceLike | None: ...
    @property
    def beta_range(self) -> tuple[float, float]: ...
    @property
    def name(self) -> str: ...


def demo_program(geometry: _GeometryLike, inset: float = 0.1, motion_time_s: float = 30.0,
                 cross_diagonal: bool = False) -> str:
    """The demo part program as G-code for this machine.

    It runs around the useful-workspace square inset by `inset` x side from each edge (its
    perimeter, beta at alternate ends of its range at the corners), then across a diagonal
    through the centre (beta 0 at the centre), and the other diagonal if cross_diagonal, with beta
    inset by `inset` x (range width) at each end, so that the watchdog slows it near the edges but
    never halts it. The feed (mm/min, rounded to 100, within 1200..12000) is chosen so that the
    (x, y) path takes about motion_time_s; stops at the corners make the real run a little longer.
    """
    ws = geometry.workspace
    if ws is None:
        raise InputError(f"machine '{geometry.name}' has no useful workspace square")
    if not 0.0 <= inset < 0.5:
        raise InputError(f"demo inset must be in [0, 0.5), got {inset}")
    cx, cy = ws.center
    c, s = math.cos(ws.angle), math.sin(ws.angle)
    half = 0.5 * ws.side * (1.0 - 2.0 * inset)
    lo, hi = geometry.beta_range
    width = hi - lo
    b_lo, b_hi = lo + inset * width, hi - inset * width

    def block(code: str, u: float, v: float, beta: float) -> str:
        px, py = cx + u * c - v * s, cy + u * s + v * c
        # + 0.0 turns a rounded -0.0 into 0.0
        mm_x, mm_y = round(px / MM, 3) + 0.0, round(py / MM, 3) + 0.0
        deg_b = round(math.degrees(beta), 3) + 0.0
        return f"{code} X{mm_x:.3f} Y{mm_y:.3f} B{deg_b:.3f}"

    side = 2.0 * half
    diagonal = math.sqrt(2.0) * side
    length = 4.0 * side + diagonal * (2.0 if cross_diagonal else 1.0) + 0.5 * diagonal
    feed_mm_min = min(12000.0, max(1200.0, round(length / motion_time_s / MM_PER_MIN / 100.0) * 100.0))
    lines = [
        f"( pkm demo part program for machine '{geometry.name}', generated by "
        "part_program.demo_program )",
        f"( useful workspace: centre {cx:.4f} {cy:.4f} m, side {ws.side:.4f} m, angle "
        f"{math.degrees(ws.angle):.2f} deg; path inset {inset * 100:.0f} % from each edge )",
        f"( beta range {math.degrees(lo):.2f} .. {math.degrees(hi):.2f} deg; swept over "
        f"{math.degrees(b_lo):.2f} .. {math.degrees(b_hi):.2f} deg )",
        "G21 G90",
        f"G1 F{feed_mm_min:.0f}",
        block("G1", 0.0, 0.0, 0.0),
        "G4 P0.5",
        "( perimeter, beta at alternate ends of its range )",
    ]
    corners = [(-half, -half, b_lo), (half, -half, b_hi), (half, half, b_lo), (-half, half, b_hi),
               (-half, -half, b_lo)]
    for u, v, beta in corners:
        lines.append(block("G1", u, v, beta))
    lines.append("G4 P0.5")
    lines.append("( diagonal through the centre, beta 0 there )")
    lines.append(block("G1", 0.0, 0.0, 0.0))
    lines.append(block("G1", half, half, b_hi))
    if cross_diagonal:
        lines.append(block("G1", half, -half, b_lo))
        lines.append(block("G1", -half, half, b_hi))
    lines.append(block("G1", 0.0, 0.0, 0.0))
    lines.append("G4 P0.5")
    lines.append("M2")
    return "\n".join(lines) + "\n"


DEMO_FILE_NAME = "demo_part.ngc"
"""The demo part program in src/pkm_controller/config/, generated by demo_program."""


def _write_demo_file() -> None:  # pragma: no cover - a developer's tool
    """Regenerate config/demo_part.ngc from config/machine.yaml:
    `python -m pkm_controller.part_program`."""
    # Imported here: machine.py needs PyYAML, and this module is stdlib-only at import time.
    from pkm_controller.machine import default_machine_path, load_machine

    path = default_machine_path().parent / DEMO_FILE_NAME
    path.write_text(demo_program(load_machine()), encoding="utf-8")
    print(f"wrote {path}")


if __name__ == "__main__":  # pragma: no cover
    _write_demo_file()
