"""Benchmark of part programs: a 100 000-line G-code program read, parsed and checked.

The program is CAM-like and deterministic (a preamble with words that have no effect, line
numbers, comments, G1 contours with B, G2/G3 arcs in I J and R form, feed changes), inside the
default machine's useful workspace. Timed, best of --repeat, wall and CPU:

- read: the floor, reading the file and splitting it into lines;
- parse: part_program.read_part_program (read + parse + arc expansion);
- check: program_check.check_path over every point of the expanded path;
- parse + check: the two together (goal: < 2 s on this project's 2-core machine);
- dry run: parse + program_check.dry_run (counts, length, bounding box, duration, check).

    python bench/bench_part_program.py            # markdown table
    python bench/bench_part_program.py --json     # one JSON object
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pkm_controller.machine import load_machine
from pkm_controller.part_program import read_part_program
from pkm_controller.program_check import check_path, dry_run
from pkm_controller.safety import WatchdogConfig
from pkm_controller.trajectory import LimiterConfig

GOAL_S = 2.0


def cam_program(lines: int, seed: int = 7) -> str:
    """A G-code program of exactly `lines` lines, inside +-200 mm (the default machine's useful
    workspace is a square of side 1.32 m at 45 degrees about the origin)."""
    rng = random.Random(seed)
    out = ["%", "(bench_part_program: a CAM-like contour program)", "G90 G94 G17 G91.1 G21 G54",
           "G64 P0.01 F3000", "T1 M6", "S12000 M3 M8", "G0 X0 Y0 B0"]
    x = y = 0.0
    b = 0.0
    n = 10
    while len(out) < lines - 3:
        r = rng.random()
        if r < 0.80:
            x = min(200.0, max(-200.0, x + rng.uniform(-3.0, 3.0)))
            y = min(200.0, max(-200.0, y + rng.uniform(-3.0, 3.0)))
            b = min(20.0, max(-20.0, b + rng.uniform(-0.5, 0.5)))
            feed = f" F{rng.choice((1200, 2400, 3000))}" if rng.random() < 0.05 else ""
            out.append(f"N{n} G1 X{x:.3f} Y{y:.3f} B{b:.3f}{feed}")
        elif r < 0.90:
            # A quarter circle of radius 2-6 mm, centre format (I J from the start).
            radius = rng.uniform(2.0, 6.0)
            angle = rng.uniform(0.0, 2.0 * math.pi)
            cx, cy = x - radius * math.cos(angle), y - radius * math.sin(angle)
            end = angle + (math.pi / 2 if r < 0.85 else -math.pi / 2)
            x, y = cx + radius * math.cos(end), cy + radius * math.sin(end)
            code = "G3" if r < 0.85 else "G2"
            out.append(f"N{n} {code} X{x:.4f} Y{y:.4f} I{-radius * math.cos(angle):.4f} "
                       f"J{-radius * math.sin(angle):.4f}")
        elif r < 0.95:
            # A short arc in R form (chord 3 mm, radius 5 mm) continuing the modal G2/G3.
            heading = rng.uniform(0.0, 2.0 * math.pi)
            x, y = x + 3.0 * math.cos(heading), y + 3.0 * math.sin(heading)
            out.append(f"N{n} G2 X{x:.4f} Y{y:.4f} R5")
        else:
            out.append(f"(pass {n})" if rng.random() < 0.5 else f"N{n} G1 X{x:.3f} ; back on the contour")
        n += 10
    out += ["M5 M9", "M30", "%"]
    return "\n".join(out) + "\n"


def _best_of(repeat: int, function: Callable[[], Any]) -> tuple[float, float]:
    """(best wall time, best CPU time) of function over repeat runs, s."""
    wall = cpu = math.inf
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        function()
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def run(lines: int, repeat: int) -> dict[str, Any]:
    geometry = load_machine(None)
    watchdog, limiter = WatchdogConfig(), LimiterConfig()
    start = (0.0, 0.0, 0.0)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.ngc"
        path.write_text(cam_program(lines), encoding="utf-8")
        program = read_part_program(path, start)
        assert program.error is None, program.error
        assert program.lines == lines, program.lines
        assert check_path(program.steps, geometry, watchdog) is None

        def parse_and_check() -> None:
            parsed = read_part_program(path, start)
            check_path(parsed.steps, geometry, watchdog)

        def dry() -> None:
            dry_run(read_part_program(path, start), geometry, watchdog, limiter, start)

        timings = {
            "read": _best_of(repeat, lambda: path.read_text(encoding="utf-8").splitlines()),
            "parse": _best_of(repeat, lambda: read_part_program(path, start)),
            "check": _best_of(repeat, lambda: check_path(program.steps, geometry, watchdog)),
            "parse + check": _best_of(repeat, parse_and_check),
            "dry run": _best_of(repeat, dry),
        }
        size = path.stat().st_size
    return {
        "lines": lines, "bytes": size, "points": len(program.steps),
        "repeat": repeat, "goal_s": GOAL_S,
        "timings": {name: {"wall_s": w, "cpu_s": c} for name, (w, c) in timings.items()},
        "goal_met": timings["parse + check"][0] < GOAL_S,
        "load_average": os.getloadavg(),
        "python": sys.version.split()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = run(args.lines, args.repeat)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['lines']} lines ({result['bytes'] / 1e6:.1f} MB), {result['points']} path points, "
          f"best of {result['repeat']}, Python {result['python']}, load average "
          + " ".join(f"{v:.1f}" for v in result["load_average"]))
    print()
    print("| step | wall (s) | CPU (s) |")
    print("|---|---:|---:|")
    for name, t in result["timings"].items():
        print(f"| {name} | {t['wall_s']:.3f} | {t['cpu_s']:.3f} |")
    print()
    verdict = "met" if result["goal_met"] else "NOT met"
    print(f"goal: parse + check < {GOAL_S:g} s: {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
