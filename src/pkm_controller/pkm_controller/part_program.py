"""Part programs: a CSV of waypoints and a small G-code subset, parsed into `ProgramStep`s.

Standard library only. Parsing checks syntax and units; whether a pose is inside the machine's
workspace is for safety.check_pose (the `run` verb checks every step before streaming).

CSV (metres, radians, m/s, s): a header line naming the columns, `x,y,beta` required, `feed`
and `dwell` optional, in any order; blank lines and `#` comments (whole-line or trailing) are
allowed. Each row is a feed move to (x, y, beta) (feed 0 or empty = the machine's default feed),
followed by a dwell when the dwell column is > 0.

G-code (LinuxCNC-like subset, one block per line):
  G0 rapid, G1 feed move (modal), with X Y in mm (G21; G20 inches is refused), B in degrees,
  F in mm/min (modal); G4 P<seconds> dwell; G90 absolute / G91 incremental (modal);
  G61 exact stop (the default here) / G64 blending (modal): moves under G64 carry blend=True,
  and `./pkm run` streams a run of them as one ToolTrajectory whose corners the controller
  blends within its blend_tolerance (G64 P<tol> is refused: the controller's tolerance applies);
  comments in ( ) and after ;; N line numbers ignored; M2 / M30 end the program (later lines
  are ignored, as LinuxCNC does); a line with just `%` is a tape delimiter and is ignored.
  Axis words without a G word continue the active motion mode; unspecified axes keep their
  last value (starting from the start pose). Anything else raises PartProgramError naming the
  line and the word.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from pkm_controller.errors import InputError, PartProgramError

Pose = tuple[float, float, float]

MM = 1e-3
"""Metres per millimetre."""
MM_PER_MIN = 1e-3 / 60.0
"""(m/s) per (mm/min)."""


@dataclass(frozen=True)
class ProgramStep:
    """One step of a part program.

    kind: "move" (feed move), "rapid" (G0) or "dwell". x, y, beta: absolute target pose
    (m, m, rad; for a dwell, the pose held). feed: m/s (0 = the machine's default feed for a
    move, its maximum for a rapid). dwell_s: s (dwell only). line: 1-based source line.
    text: the source line as written.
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
    """G64 was in force: the move's end may be blended into the next move (no exact stop)."""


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

_WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")


def _strip_gcode_comments(line: str, source: str, number: int) -> str:
    """The line without ( ) comments and anything after ';'."""
    out: list[str] = []
    depth = 0
    for ch in line:
        if depth == 0 and ch == ";":
            break
        if ch == "(":
            if depth:
                raise PartProgramError(source, number, "nested '(' in a comment")
            depth = 1
            continue
        if ch == ")":
            if not depth:
                raise PartProgramError(source, number, "')' without '('")
            depth = 0
            continue
        if not depth:
            out.append(ch)
    if depth:
        raise PartProgramError(source, number, "comment '(' not closed on this line")
    return "".join(out)


def _words(content: str, source: str, number: int) -> list[tuple[str, float, str]]:
    """(letter, value, word text) of every word; anything that is not a word is an error."""
    words: list[tuple[str, float, str]] = []
    position = 0
    stripped = content.strip()
    while position < len(stripped):
        if stripped[position].isspace():
            position += 1
            continue
        match = _WORD.match(stripped, position)
        if match is None:
            rest = stripped[position:].split()[0]
            raise PartProgramError(source, number, f"cannot read '{rest}': expected a word like G1 or X12.5")
        letter = match.group(1).upper()
        words.append((letter, float(match.group(2)), match.group(0).replace(" ", "")))
        position = match.end()
    return words


def parse_gcode(text: str, source: str = "<gcode>",
                start_pose: Pose = (0.0, 0.0, 0.0)) -> list[ProgramStep]:
    """Parse a G-code part program (see the module docstring) from start_pose (m, m, rad);
    raises PartProgramError naming the line and the word."""
    steps: list[ProgramStep] = []
    x, y, beta = start_pose
    motion: int | None = None  # 0 or 1 (modal)
    feed_mm_min: float | None = None
    incremental = False
    blend = False  # G61 exact stop until a G64
    for number, raw in enumerate(text.splitlines(), start=1):
        line_text = raw.rstrip("\n")
        content = _strip_gcode_comments(line_text, source, number).strip()
        if not content or content == "%":
            continue
        words = _words(content, source, number)
        g_motion: int | None = None
        dwell = False
        axes: dict[str, float] = {}
        params: dict[str, float] = {}
        end = False
        for letter, value, word in words:
            if letter == "N":
                continue
            if letter == "G":
                if value in (0.0, 1.0):
                    if g_motion is not None or dwell:
                        raise PartProgramError(source, number, f"'{word}': two motion words on one line")
                    g_motion = int(value)
                elif value == 4.0:
                    if g_motion is not None:
                        raise PartProgramError(source, number, f"'{word}': G4 with a motion word on one line")
                    dwell = True
                elif value == 90.0:
                    incremental = False
                elif value == 91.0:
                    incremental = True
                elif value == 21.0:
                    pass
                elif value == 61.0:
                    blend = False
                elif value == 64.0:
                    blend = True
                    if "P" in content.upper():
                        raise PartProgramError(source, number, f"'{word}' with P: a path tolerance is not "
                                               "supported; the controller's blend_tolerance applies")
                elif value == 20.0:
                    raise PartProgramError(source, number, f"'{word}': inches (G20) are not supported; "
                                           "use millimetres (G21)")
                else:
                    raise PartProgramError(source, number, f"unsupported G code '{word}' (supported: "
                                           "G0, G1, G4, G20/G21, G61, G64, G90, G91)")
            elif letter == "M":
                if value in (2.0, 30.0):
                    end = True
                else:
                    raise PartProgramError(source, number,
                                           f"unsupported M code '{word}' (supported: M2, M30)")
            elif letter in ("X", "Y", "B"):
                if letter in axes:
                    raise PartProgramError(source, number, f"'{word}': axis {letter} given twice")
                axes[letter] = value
            elif letter in ("F", "P"):
                if letter in params:
                    raise PartProgramError(source, number, f"'{word}': {letter} given twice")
                params[letter] = value
            else:
                raise PartProgramError(source, number, f"unsupported word '{word}' (supported letters: "
                                       "G, M, N, X, Y, B, F, P)")
        if "F" in params:
            if params["F"] <= 0.0:
                raise PartProgramError(source, number, f"feed F{params['F']:g} must be > 0 mm/min")
            feed_mm_min = params["F"]
        if dwell:
            if axes:
                raise PartProgramError(source, number, "G4 dwell with axis words")
            if "P" not in params:
                raise PartProgramError(source, number, "G4 dwell without P<seconds>")
            if params["P"] < 0.0:
                raise PartProgramError(source, number, f"dwell P{params['P']:g} s is negative")
            steps.append(ProgramStep("dwell", x, y, beta, 0.0, params["P"], number, line_text))
        elif "P" in params:
            raise PartProgramError(source, number, "P word without G4")
        if g_motion is not None:
            motion = g_motion
        if axes:
            if motion is None:
                raise PartProgramError(source, number,
                                       "axis words with no motion mode: start the move with G0 or G1")
            dx = axes.get("X", 0.0 if incremental else x / MM) * MM
            dy = axes.get("Y", 0.0 if incremental else y / MM) * MM
            db = math.radians(axes.get("B", 0.0 if incremental else math.degrees(beta)))
            if incremental:
                x, y, beta = x + dx, y + dy, beta + db
            else:
                x = dx if "X" in axes else x
                y = dy if "Y" in axes else y
                beta = db if "B" in axes else beta
            if motion == 1:
                if feed_mm_min is None:
                    raise PartProgramError(source, number, "G1 feed move with no feed rate: give F<mm/min>")
                feed = feed_mm_min * MM_PER_MIN
                steps.append(ProgramStep("move", x, y, beta, feed, 0.0, number, line_text, blend))
            else:
                steps.append(ProgramStep("rapid", x, y, beta, 0.0, 0.0, number, line_text, blend))
        if end:
            break
    return steps


# --------------------------------------------------------------------------------------------
# Files and the demo program
# --------------------------------------------------------------------------------------------

GCODE_SUFFIXES = (".ngc", ".gcode", ".nc", ".tap")


def load_part_program(path: str | Path, start_pose: Pose = (0.0, 0.0, 0.0)) -> list[ProgramStep]:
    """Read a part program by its suffix (.csv; .ngc/.gcode/.nc/.tap); start_pose (m, m, rad)
    is where unspecified G-code axes start. Raises InputError (unknown suffix, unreadable file)
    or PartProgramError (a bad line)."""
    file = Path(path)
    suffix = file.suffix.lower()
    if suffix != ".csv" and suffix not in GCODE_SUFFIXES:
        raise InputError(f"{file}: unknown part program type '{suffix}' (use .csv, or G-code: "
                         f"{', '.join(GCODE_SUFFIXES)})")
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"{file}: cannot read part program: {error}") from None
    if suffix == ".csv":
        return parse_csv(text, str(file))
    return parse_gcode(text, str(file), start_pose)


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
