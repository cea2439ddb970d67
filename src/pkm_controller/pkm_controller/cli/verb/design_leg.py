"""`./pkm design leg`: the range of beta of leg 3 for L1, L2 over a square (the paper's section 3.4);
`--map` over a grid of (L1, L2), `--best-ratio` the best L2/L1 for one L1.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from pkm_controller import errors
from pkm_controller.cli.api.design import (
    DESIGN_GROUP_HELP,
    ProgressBar,
    add_band_options,
    add_leg_options,
    positive_number,
    thresholds_from_args,
)
from pkm_controller.cli.verb import Verb


def _resolve_square(args: argparse.Namespace, thresholds: Any) -> tuple[float, tuple[float, float],
                                                                           float, str]:
    """(side m, centre m, psi rad, label) of the square named by --square."""
    from pkm_controller import design

    if isinstance(args.square, str):
        angle = design.SQUARE_ANGLES[args.square]
        result = design.largest_square(args.L, angle, thresholds, kind=args.square)
        if result.status is not design.DesignStatus.OK:
            raise errors.InputError(f"square ({args.square}): {result.reason}")
        return (result.side, result.center, angle, f"square ({args.square}), side {result.side:.6f} m")
    # An explicit side: leg 3's margins depend only on the point's coordinates in the square's
    # frame, so the centre and orientation do not change the range; use S and 45 deg.
    return (float(args.square), (0.0, 0.0), design.ANGLE_B, f"square of side {args.square:g} m")


def _grid(spec: list[float], name: str) -> list[float]:
    low, high, count = spec
    n = int(count)
    if not (0.0 < low < high and n >= 2 and n == count):
        raise errors.InputError(f"{name} = {spec}: need 0 < LOW < HIGH and an integer N >= 2")
    return [low + (high - low) * i / (n - 1) for i in range(n)]


def _leg_binding_json(b: Any) -> dict[str, Any] | None:
    if b is None:
        return None
    value = b.value if math.isfinite(b.value) else None
    return {"beta_deg": math.degrees(b.beta), "x": b.x, "y": b.y, "d_j": b.d_j, "d_n": b.d_n,
            "margin": b.margin, "value": value}


class DesignLeg(Verb):
    name = "design leg"
    group_help = DESIGN_GROUP_HELP
    help = "range of beta of leg 3 for L1, L2 over a square (paper 3.4); --map over (L1, L2)"
    description = (
        "The widest interval of beta containing 0 such that at every point of the square and every "
        "beta in it leg 3 assembles and m_a > T and m_b > T. Its ends are roots (not grid "
        "samples): where some margin equals T at some point, which the output names. With --map, "
        "the range over a grid of (L1, L2) (the paper's Fig. 8) and the best L2/L1 per L1; with "
        "--best-ratio, the best L2/L1 in an interval for the given L1.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_band_options(parser)
        add_leg_options(parser)
        parser.add_argument("--map", action="store_true", help="sweep a grid of (L1, L2)")
        parser.add_argument("--l1-grid", type=float, nargs=3, default=[0.2, 2.0, 41],
                            metavar=("LOW", "HIGH", "N"), help="L1 grid of --map (m; default 0.2 2 41)")
        parser.add_argument("--l2-grid", type=float, nargs=3, default=[0.2, 4.0, 41],
                            metavar=("LOW", "HIGH", "N"), help="L2 grid of --map (m; default 0.2 4 41)")
        parser.add_argument("--workers", type=int, default=1,
                            help="processes for --map (default 1: a 41 x 41 map takes well under "
                                 "a second, less than starting a second process pays back)")
        parser.add_argument("--best-ratio", action="store_true",
                            help="best L2/L1 for --l1 within --ratio-range")
        parser.add_argument("--ratio-range", type=positive_number, nargs=2, default=[1.0, 3.0],
                            metavar=("LOW", "HIGH"), help="L2/L1 interval of --best-ratio (default 1 3)")
        parser.add_argument("--json", action="store_true", help="one JSON object (angles in degrees)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import design

        thresholds = thresholds_from_args(args)
        side, center, psi, label = _resolve_square(args, thresholds)
        if args.map:
            return self._map(args, side, center, psi, label)
        if args.best_ratio:
            return self._best_ratio(args, side, center, psi, label)
        result = design.beta_range(args.l1, args.l2, side, args.threshold, center=center, psi=psi)
        if args.json:
            print(json.dumps({
                "status": result.status.value, "reason": result.reason, "L1": args.l1, "L2": args.l2,
                "side": side, "threshold": args.threshold,
                "range_deg": math.degrees(result.range), "beta_min": math.degrees(result.beta_min),
                "beta_max": math.degrees(result.beta_max),
                "binding_min": _leg_binding_json(result.binding_min),
                "binding_max": _leg_binding_json(result.binding_max)}))
            return 0 if result.status is design.DesignStatus.OK else 1
        print(f"L1 = {args.l1:g} m, L2 = {args.l2:g} m (L2/L1 = {args.l2 / args.l1:.4g}), {label}, "
              f"T = {args.threshold:g}")
        print(f"status: {result.status.value} ({result.reason})")
        print(f"beta in [{math.degrees(result.beta_min):+.4f}, {math.degrees(result.beta_max):+.4f}] deg: "
              f"range {math.degrees(result.range):.4f} deg")
        for end, b in (("beta_min", result.binding_min), ("beta_max", result.binding_max)):
            if b is not None:
                print(f"  {end}: {b.margin} = {b.value:.6f} at (x, y) = ({b.x:+.4f}, {b.y:+.4f}) m, "
                      f"(d_j, d_n) = ({b.d_j:+.4f}, {b.d_n:+.4f}) m")
        return 0 if result.status is design.DesignStatus.OK else 1

    def _map(self, args: argparse.Namespace, side: float, center: tuple[float, float], psi: float,
             label: str) -> int:
        from pkm_controller import design

        l1s = _grid(args.l1_grid, "--l1-grid")
        l2s = _grid(args.l2_grid, "--l2-grid")
        with ProgressBar(f"beta range over {len(l1s)} x {len(l2s)} (L1, L2)") as progress:
            result = design.beta_range_map(l1s, l2s, side, args.threshold, center=center, psi=psi,
                                           progress=progress, workers=max(1, args.workers))
        if args.json:
            print(json.dumps({
                "side": side, "threshold": args.threshold, "L1": l1s, "L2": l2s,
                "range_deg": [[math.degrees(v) for v in row] for row in result.ranges],
                "beta_min": [[math.degrees(v) for v in row] for row in result.beta_min],
                "beta_max": [[math.degrees(v) for v in row] for row in result.beta_max],
                "best": [{"L1": b.L1, "L2": b.L2, "ratio": b.ratio, "range_deg": math.degrees(b.range),
                          "at_edge": b.at_edge} for b in result.best]}))
            return 0
        print(f"range of beta over L1 in [{l1s[0]:g}, {l1s[-1]:g}] m x L2 in [{l2s[0]:g}, {l2s[-1]:g}] m "
              f"({len(l1s)} x {len(l2s)}), {label}, T = {args.threshold:g}")
        print(f"{'L1 (m)':>8} {'best L2 (m)':>12} {'L2/L1':>8} {'range (deg)':>12}")
        for b in result.best:
            note = "  at the edge of the searched range" if b.at_edge else ""
            print(f"{b.L1:8.3f} {b.L2:12.3f} {b.ratio:8.3f} {math.degrees(b.range):12.3f}{note}")
        return 0

    def _best_ratio(self, args: argparse.Namespace, side: float, center: tuple[float, float],
                    psi: float, label: str) -> int:
        from pkm_controller import design

        low, high = args.ratio_range
        result = design.best_ratio(args.l1, side, args.threshold, ratio_low=low, ratio_high=high,
                                   center=center, psi=psi)
        if args.json:
            print(json.dumps({"status": result.status.value, "reason": result.reason, "L1": args.l1,
                              "ratio": result.ratio if math.isfinite(result.ratio) else None,
                              "L2": result.L2 if math.isfinite(result.L2) else None,
                              "range_deg": math.degrees(result.range), "ratio_low": low,
                              "ratio_high": high}))
            return 0 if result.status is not design.DesignStatus.EMPTY else 1
        print(f"L1 = {args.l1:g} m, {label}, T = {args.threshold:g}, L2/L1 in [{low:g}, {high:g}]")
        print(f"status: {result.status.value} ({result.reason})")
        print(f"best L2/L1 = {result.ratio:.4f} (L2 = {result.L2:.4f} m): range "
              f"{math.degrees(result.range):.4f} deg")
        return 0 if result.status is not design.DesignStatus.EMPTY else 1
