"""Benchmark of the kinematics core: scalar IK + every margin, and the vectorised path.

    source scripts/env.sh && python bench/bench_kinematics.py [--json] [--n 1000000]

Scalar: microseconds per `inverse_kinematics` call (IK plus all seven margins and the status),
next to the floor: one bare Python function call making the same number of `math` calls
(11: 3 isfinite, 4 sqrt, 2 cos, 2 sin). Vectorised: poses per second of `inverse_kinematics_vec`
(IK, margins, statuses, joint-limit check), next to the floor: numpy's own `np.sqrt` over the
same number of elements. Timings are CPU time of this process (`time.process_time`: the
machine's 2 cores are shared with other work, so wall time mostly measures the queue) as the best
of several repeats, with the median and the best wall-clock time alongside. Goals: scalar <= 15 us per call,
vectorised >= 5 million poses per second.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import time
import timeit

import numpy as np

from pkm_controller.kinematics import Geometry, inverse_kinematics, inverse_kinematics_vec

SCALAR_GOAL_US = 15.0
VECTOR_GOAL_PER_S = 5e6


def _floor_call(x: float, y: float, beta: float) -> float:
    # Same count of math calls as the scalar IK + margins: 3 isfinite, 4 sqrt, 2 cos, 2 sin.
    math.isfinite(x)
    math.isfinite(y)
    math.isfinite(beta)
    return (math.sqrt(1.0 - y * y) + math.sqrt(1.0 - x * x) + math.cos(0.7) + math.sin(0.7)
            + math.cos(beta) + math.sin(beta) + math.sqrt(2.0) + math.sqrt(3.0))


def _per_call_us(func, args_list, repeat: int, number: int,
                 timer=time.process_time) -> tuple[float, float]:
    def run() -> None:
        for args in args_list:
            func(*args)

    times = timeit.repeat(run, repeat=repeat, number=number, timer=timer)
    per = [t / (number * len(args_list)) * 1e6 for t in times]
    return min(per), statistics.median(per)


def _best_seconds(func, repeat: int, timer=time.process_time) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        start = timer()
        func()
        times.append(timer() - start)
    return min(times), statistics.median(times)


def run(n: int, repeat: int) -> dict[str, float | int | str]:
    g = Geometry.paper_default()
    rng = np.random.default_rng(1)
    # Poses inside the provisional square region and beta range: the realistic case (status ok).
    poses = [(float(x), float(y), float(b)) for x, y, b in
             zip(rng.uniform(-0.15, 0.15, 64), rng.uniform(-0.15, 0.15, 64),
                 rng.uniform(-0.8, 0.8, 64), strict=True)]
    assert all(inverse_kinematics(g, *p).ok for p in poses)
    ik_best, ik_median = _per_call_us(lambda x, y, b: inverse_kinematics(g, x, y, b), poses, repeat, 300)
    floor_best, _floor_median = _per_call_us(_floor_call, poses, repeat, 300)
    ik_wall, _ = _per_call_us(lambda x, y, b: inverse_kinematics(g, x, y, b), poses, repeat, 300,
                              time.perf_counter)

    xs = rng.uniform(0.0, 0.3, n)  # non-negative, so that np.sqrt(xs) is a real floor
    ys = rng.uniform(-0.3, 0.3, n)
    bs = rng.uniform(-0.8, 0.8, n)
    inverse_kinematics_vec(g, xs[:1000], ys[:1000], bs[:1000])  # warm up
    vec_best, vec_median = _best_seconds(lambda: inverse_kinematics_vec(g, xs, ys, bs), repeat)
    sqrt_best, sqrt_median = _best_seconds(lambda: np.sqrt(xs), repeat)
    vec_wall, _ = _best_seconds(lambda: inverse_kinematics_vec(g, xs, ys, bs), repeat, time.perf_counter)
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scalar_ik_us": ik_best,
        "scalar_ik_us_median": ik_median,
        "scalar_ik_us_wall": ik_wall,
        "scalar_floor_us": floor_best,
        "scalar_ratio": ik_best / floor_best,
        "scalar_goal_us": SCALAR_GOAL_US,
        "vector_n": n,
        "vector_poses_per_s": n / vec_best,
        "vector_poses_per_s_median": n / vec_median,
        "vector_poses_per_s_wall": n / vec_wall,
        "numpy_sqrt_per_s": n / sqrt_best,
        "vector_ratio": vec_best / sqrt_best,
        "vector_goal_per_s": VECTOR_GOAL_PER_S,
        "sqrt_median_s": sqrt_median,
    }


def markdown(r: dict[str, float | int | str]) -> str:
    def ok(flag: bool) -> str:
        return "met" if flag else "NOT met"

    lines = [
        f"Python {r['python']}, numpy {r['numpy']}; CPU time, best of repeats (median in brackets; "
        f"best wall clock: scalar {r['scalar_ik_us_wall']:.2f} us, "
        f"vectorised {float(r['vector_poses_per_s_wall']) / 1e6:.1f} M/s).",
        "",
        "| path | measured | floor | ratio to floor | goal |",
        "|---|---|---|---|---|",
        f"| scalar IK + 7 margins, per call | {r['scalar_ik_us']:.2f} us "
        f"({r['scalar_ik_us_median']:.2f}) | {r['scalar_floor_us']:.2f} us (bare call, 11 math calls) "
        f"| {r['scalar_ratio']:.1f} x | <= {r['scalar_goal_us']:g} us: "
        f"{ok(float(r['scalar_ik_us']) <= float(r['scalar_goal_us']))} |",
        f"| vectorised IK + margins, {int(r['vector_n']):,} poses | "
        f"{float(r['vector_poses_per_s']) / 1e6:.1f} M/s "
        f"({float(r['vector_poses_per_s_median']) / 1e6:.1f}) | {float(r['numpy_sqrt_per_s']) / 1e6:.0f} M/s "
        f"(np.sqrt) | {r['vector_ratio']:.1f} x | >= {float(r['vector_goal_per_s']) / 1e6:g} M/s: "
        f"{ok(float(r['vector_poses_per_s']) >= float(r['vector_goal_per_s']))} |",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--n", type=int, default=1_000_000, help="poses of the vectorised run")
    parser.add_argument("--repeat", type=int, default=7, help="repeats of each timing")
    args = parser.parse_args()
    results = run(args.n, args.repeat)
    print(json.dumps(results, indent=2) if args.json else markdown(results))


if __name__ == "__main__":
    main()
