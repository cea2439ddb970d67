"""Benchmark of the design method: `design workspace` and a 41 x 41 `design leg --map`.

Each is set beside its floor: one vectorised margin evaluation (translational_lambdas_vec,
leg3_margins_vec) over as many points as the method evaluated in total (counted by wrapping the
kinematics functions that design.py calls). Goals: workspace < 2 s, map < 30 s (2 cores).

    python bench/bench_design.py            # markdown table
    python bench/bench_design.py --json     # one JSON object
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from pkm_controller import design

REPO = Path(__file__).resolve().parents[1]
BLOCK = 32768
"""Points per call of the blocked floor (cache-sized temporaries, like the method's own calls)."""


class _Counter:
    """Wraps a kinematics function and counts the points it evaluates (broadcast size)."""

    def __init__(self, function: Any) -> None:
        self.function = function
        self.points = 0

    def __call__(self, *args: Any) -> Any:
        result = self.function(*args)
        self.points += int(np.asarray(result[0]).size)
        return result


def _best_of(repeat: int, function: Any, clock: Any = time.perf_counter) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = clock()
        function()
        best = min(best, clock() - start)
    return best


def bench_workspace(repeat: int) -> dict[str, Any]:
    counter = _Counter(design.translational_lambdas_vec)
    original = design.translational_lambdas_vec
    design.translational_lambdas_vec = counter  # type: ignore[assignment]
    try:
        squares = design.useful_workspaces()
    finally:
        design.translational_lambdas_vec = original  # type: ignore[assignment]
    points = counter.points

    def run() -> None:
        for kind, sq in design.useful_workspaces().items():
            # What `./pkm design workspace` also does: the independent check, twice.
            design.check_square(1.0, sq.center, sq.side, sq.angle)
            design.check_square(1.0, sq.center, sq.side + 1e-4, sq.angle)
            del kind

    seconds = _best_of(repeat, run)
    cpu = _best_of(repeat, run, time.process_time)
    search_only = _best_of(repeat, design.useful_workspaces)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.9, 0.9, size=(2, points))
    floor = _best_of(repeat, lambda: design.translational_lambdas_vec(1.0, x, y))
    floor_blocked = _best_of(repeat, lambda: [
        design.translational_lambdas_vec(1.0, x[i:i + BLOCK], y[i:i + BLOCK])
        for i in range(0, points, BLOCK)])
    # The CLI in a fresh interpreter (not through ./pkm, whose bootstrap check may rebuild).
    cli = _best_of(2, lambda: subprocess.run(
        [sys.executable, "-m", "pkm_controller.cli.main", "design", "workspace", "--json"],
        check=True, capture_output=True))
    return {"seconds": seconds, "cpu_seconds": cpu, "search_seconds": search_only, "cli_seconds": cli,
            "points": points, "floor_seconds": floor, "floor_blocked_seconds": floor_blocked,
            "side_a": squares["a"].side, "side_b": squares["b"].side}


def bench_map(size: int, workers: int) -> dict[str, Any]:
    side = design.largest_square(1.0, design.ANGLE_B).side
    l1s = list(np.linspace(0.2, 2.0, size))
    l2s = list(np.linspace(0.2, 4.0, size))
    counter = _Counter(design.leg3_margins_vec)
    original = design.leg3_margins_vec
    design.leg3_margins_vec = counter  # type: ignore[assignment]
    try:
        design.beta_range_map(l1s, l2s, side, workers=1)
    finally:
        design.leg3_margins_vec = original  # type: ignore[assignment]
    points = counter.points
    seconds = {}
    for w in sorted({1, workers}):
        seconds[w] = _best_of(2, lambda w=w: design.beta_range_map(l1s, l2s, side, workers=w))
    cpu = _best_of(2, lambda: design.beta_range_map(l1s, l2s, side, workers=1), time.process_time)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.6, 0.6, size=(2, points))
    beta = rng.uniform(-1.5, 1.5, size=points)
    floor = _best_of(3, lambda: design.leg3_margins_vec(1.0, 1.8, design.ANGLE_B, (0.0, 0.0), x, y, beta))
    floor_blocked = _best_of(3, lambda: [
        design.leg3_margins_vec(1.0, 1.8, design.ANGLE_B, (0.0, 0.0), x[i:i + BLOCK], y[i:i + BLOCK],
                                beta[i:i + BLOCK]) for i in range(0, points, BLOCK)])
    return {"size": size, "seconds_by_workers": seconds, "cpu_seconds_1_worker": cpu, "points": points,
            "floor_seconds": floor, "floor_blocked_seconds": floor_blocked}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--map-size", type=int, default=41)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    workspace = bench_workspace(args.repeat)
    leg_map = bench_map(args.map_size, args.workers)
    load = os.getloadavg()[0]
    if args.json:
        print(json.dumps({"workspace": workspace, "map": leg_map, "load_average_1min": load}))
        return 0
    n = leg_map["size"]
    print(f"design benchmarks ({os.cpu_count()} cores, 1-min load average {load:.1f} at the end)\n")
    print("| what | wall (s) | CPU (s) | goal (s) | points evaluated | floor: one call (s) | "
          "floor: blocks of 32768 (s) |")
    print("|---|---|---|---|---|---|---|")
    print(f"| `design workspace` core: both squares + checks | {workspace['seconds']:.3f} | "
          f"{workspace['cpu_seconds']:.3f} | 2 | {workspace['points']:,} | "
          f"{workspace['floor_seconds']:.4f} | {workspace['floor_blocked_seconds']:.4f} |")
    print(f"| `design workspace` core: search only | {workspace['search_seconds']:.3f} | | | | | |")
    print(f"| `design workspace --json`, whole process | {workspace['cli_seconds']:.3f} | | 2 | | | |")
    for w, seconds in leg_map["seconds_by_workers"].items():
        cpu = f"{leg_map['cpu_seconds_1_worker']:.3f}" if w == 1 else ""
        print(f"| `design leg --map` {n} x {n}, {w} worker(s) | {seconds:.3f} | {cpu} | 30 | "
              f"{leg_map['points']:,} | {leg_map['floor_seconds']:.4f} | "
              f"{leg_map['floor_blocked_seconds']:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
