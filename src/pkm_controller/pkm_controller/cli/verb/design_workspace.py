"""`./pkm design workspace`: the largest square useful workspaces (a) and (b) in the lambda band
(the paper's section 3.3), each checked independently.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from pkm_controller.cli.api.design import DESIGN_GROUP_HELP, add_band_options, thresholds_from_args
from pkm_controller.cli.verb import Verb

VERIFY_STEP = 1e-4
"""A square larger by this much (m) than the optimum must fail the independent check."""


def _square_json(result: Any, check: Any = None, larger: Any = None) -> dict[str, Any]:
    out: dict[str, Any] = {
        "status": result.status.value,
        "side": result.side,
        "area": result.area,
        "center": [result.center[0], result.center[1]],
        "angle_deg": math.degrees(result.angle),
        "binding": [{"x": p.x, "y": p.y, "bound": p.bound, "lambda_1": p.lambda_1,
                     "lambda_2": p.lambda_2} for p in result.binding],
    }
    if check is not None:
        out["verified_inside"] = check.min_margin >= -1e-12
        out["min_log_margin"] = check.min_margin
    if larger is not None:
        out["larger_side_fails"] = larger.min_margin < 0.0
        out["larger_side"] = result.side + VERIFY_STEP
    return out


class DesignWorkspace(Verb):
    name = "design workspace"
    group_help = DESIGN_GROUP_HELP
    help = "largest square useful workspaces (a) and (b) with both lambda in the band (paper 3.3)"
    description = (
        "Searches the centre and the size of the largest square, (a) with sides along e1/e2 and "
        "(b) with sides at 45 deg, in which lambda_min <= lambda_1 and lambda_2 <= lambda_max at "
        "every point, and checks the result independently: the square passes a dense check of its "
        "edges (refined) and interior, and a square 1e-4 m larger fails it.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_band_options(parser)
        parser.add_argument("--square", choices=("a", "b", "both"), default="both",
                            help="which square (default both)")
        parser.add_argument("--json", action="store_true",
                            help="one JSON object: for a and b, side (m), area (m^2), center (m)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import design

        thresholds = thresholds_from_args(args)
        kinds = ("a", "b") if args.square == "both" else (args.square,)
        results: dict[str, Any] = {}
        ok = True
        for kind in kinds:
            angle = design.SQUARE_ANGLES[kind]
            result = design.largest_square(args.L, angle, thresholds, kind=kind)
            check = larger = None
            if result.status is design.DesignStatus.OK:
                check = design.check_square(args.L, result.center, result.side, angle, thresholds)
                larger = design.check_square(args.L, result.center, result.side + VERIFY_STEP, angle,
                                             thresholds)
                ok = ok and check.min_margin >= -1e-12 and larger.min_margin < 0.0
            else:
                ok = False
            results[kind] = (result, check, larger)
        if args.json:
            out: dict[str, Any] = {"L": args.L, "lambda_min": thresholds.lambda_min,
                                   "lambda_max": thresholds.lambda_max}
            for kind, (result, check, larger) in results.items():
                out[kind] = _square_json(result, check, larger)
            print(json.dumps(out))
            return 0 if ok else 1
        labels = {"a": "(a) sides along e1/e2", "b": "(b) sides at 45 deg"}
        print(f"L = {args.L:g} m, band {thresholds.lambda_min:.6g} <= lambda_1, "
              f"lambda_2 <= {thresholds.lambda_max:.6g}")
        for kind, (result, check, larger) in results.items():
            print(f"\n{labels[kind]}: {result.status.value}")
            if result.status is not design.DesignStatus.OK:
                print(f"  {result.reason}")
                continue
            print(f"  side   {result.side:.6f} m")
            print(f"  area   {result.area:.6f} m^2")
            print(f"  centre ({result.center[0]:+.6f}, {result.center[1]:+.6f}) m")
            for p in result.binding:
                print(f"  binds at ({p.x:+.6f}, {p.y:+.6f}) m: {p.bound} "
                      f"(lambda_1 = {p.lambda_1:.6f}, lambda_2 = {p.lambda_2:.6f})")
            inside = "inside the band" if check.min_margin >= -1e-12 else "NOT inside the band"
            fails = "fails" if larger.min_margin < 0.0 else "does NOT fail"
            print(f"  check: the square is {inside} (min log-margin {check.min_margin:.2e}); "
                  f"side + {VERIFY_STEP:g} m {fails} (at ({larger.x:+.4f}, {larger.y:+.4f}), "
                  f"{larger.bound})")
        return 0 if ok else 1
