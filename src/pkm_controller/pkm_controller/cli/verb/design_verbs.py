"""`./pkm design ...`: the paper's design method (sections 3.3 and 3.4) as commands.

- `design workspace`: the largest square useful workspaces (a) and (b) in the lambda band.
- `design leg`: the range of beta of leg 3 for L1, L2 over a square; `--map` over (L1, L2).
- `design export`: the machine file of a design (what `./pkm up --machine FILE` loads).
- `design plot`: PNG figures like the paper's Figs. 5-6 and 8, and leg 3's margins.

Lengths in m; angles in degrees on the command line and in the output (the machine file and
the core keep radians). The computations live in `pkm_controller.design` (numpy only).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from pkm_controller import errors
from pkm_controller.cli.verb import Verb

_GROUP_HELP = "the paper's design method: useful workspace, leg lengths, machine file, plots"
VERIFY_STEP = 1e-4
"""A square larger by this much (m) than the optimum must fail the independent check."""


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def _square_choice(text: str) -> str | float:
    if text in ("a", "b"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: use a, b or a side in m") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r}: a side must be a finite number > 0 (m)")
    return value


def _thresholds(args: argparse.Namespace) -> Any:
    from pkm_controller.kinematics import Thresholds

    try:
        return Thresholds(lambda_min=args.lambda_min, lambda_max=args.lambda_max,
                          leg3_min=getattr(args, "threshold", 0.2))
    except errors.ConfigError as error:
        raise errors.InputError(str(error)) from None


def _add_band(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--L", type=_positive, default=1.0, metavar="M",
                        help="length of the two parallelogram legs (m, default 1)")
    parser.add_argument("--lambda-min", type=_positive, default=1.0 / 3.0, metavar="V",
                        help="lower bound of the velocity amplification factors (default 1/3)")
    parser.add_argument("--lambda-max", type=_positive, default=3.0, metavar="V",
                        help="upper bound of the velocity amplification factors (default 3)")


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
    group_help = _GROUP_HELP
    help = "largest square useful workspaces (a) and (b) with both lambda in the band (paper 3.3)"
    description = (
        "Searches the centre and the size of the largest square, (a) with sides along e1/e2 and "
        "(b) with sides at 45 deg, in which lambda_min <= lambda_1 and lambda_2 <= lambda_max at "
        "every point, and checks the result independently: the square passes a dense check of its "
        "edges (refined) and interior, and a square 1e-4 m larger fails it.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        _add_band(parser)
        parser.add_argument("--square", choices=("a", "b", "both"), default="both",
                            help="which square (default both)")
        parser.add_argument("--json", action="store_true",
                            help="one JSON object: for a and b, side (m), area (m^2), center (m)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import design

        thresholds = _thresholds(args)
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


class _Progress:
    """A progress bar on stderr (rich when it is a terminal, else a line per 10 %)."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.bar: Any = None
        self.task: Any = None
        self.last_decile = -1

    def __enter__(self) -> _Progress:
        if sys.stderr.isatty():
            from rich.progress import BarColumn, Progress, TimeRemainingColumn

            self.bar = Progress("[progress.description]{task.description}", BarColumn(),
                                "{task.completed}/{task.total}", TimeRemainingColumn(),
                                transient=True)
            self.bar.__enter__()
        return self

    def __call__(self, done: int, total: int) -> None:
        if self.bar is not None:
            if self.task is None:
                self.task = self.bar.add_task(self.label, total=total)
            self.bar.update(self.task, completed=done)
            return
        decile = (10 * done) // total
        if decile != self.last_decile:
            self.last_decile = decile
            print(f"{self.label}: {done}/{total}", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)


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
    group_help = _GROUP_HELP
    help = "range of beta of leg 3 for L1, L2 over a square (paper 3.4); --map over (L1, L2)"
    description = (
        "The widest interval of beta containing 0 such that at every point of the square and every "
        "beta in it leg 3 assembles and m_a > T and m_b > T. Its ends are roots (not grid "
        "samples): where some margin equals T at some point, which the output names. With --map, "
        "the range over a grid of (L1, L2) (the paper's Fig. 8) and the best L2/L1 per L1; with "
        "--best-ratio, the best L2/L1 in an interval for the given L1.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        _add_band(parser)
        parser.add_argument("--l1", type=_positive, default=1.0, metavar="M",
                            help="L1 = |B3 P| (m, default 1)")
        parser.add_argument("--l2", type=_positive, default=1.8, metavar="M",
                            help="L2 = |A3 B3| (m, default 1.8)")
        parser.add_argument("--square", type=_square_choice, default="b", metavar="{a,b,SIDE}",
                            help="the square: a or b (the optimum of `design workspace`) or a side in "
                                 "m (default b)")
        parser.add_argument("--threshold", type=_positive, default=0.2, metavar="T",
                            help="lower bound of m_a and m_b (default 0.2 = sin 11.5 deg)")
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
        parser.add_argument("--ratio-range", type=_positive, nargs=2, default=[1.0, 3.0],
                            metavar=("LOW", "HIGH"), help="L2/L1 interval of --best-ratio (default 1 3)")
        parser.add_argument("--json", action="store_true", help="one JSON object (angles in degrees)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import design

        thresholds = _thresholds(args)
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
        with _Progress(f"beta range over {len(l1s)} x {len(l2s)} (L1, L2)") as progress:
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


class DesignExport(Verb):
    name = "design export"
    group_help = _GROUP_HELP
    help = "write the machine file of a design (loaded by `./pkm up --machine FILE`)"
    description = (
        "Computes the square (a or b), the range of beta for L1, L2 and the joint travel (IK over "
        "the square x the beta range, widened by 5 %% of each travel, at least 10 mm), and writes "
        "the machine file: to stdout by default, to FILE with --output, or over the package's "
        "default machine file with --default.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        _add_band(parser)
        parser.add_argument("--l1", type=_positive, default=1.0, metavar="M", help="L1 (m, default 1)")
        parser.add_argument("--l2", type=_positive, default=1.8, metavar="M", help="L2 (m, default 1.8)")
        parser.add_argument("--square", choices=("a", "b"), default="b",
                            help="the optimal square of `design workspace` (default b)")
        parser.add_argument("--threshold", type=_positive, default=0.2, metavar="T",
                            help="lower bound of m_a and m_b (default 0.2)")
        parser.add_argument("--velocity", type=_positive, default=0.5, help="joint velocity limit (m/s)")
        parser.add_argument("--acceleration", type=_positive, default=5.0,
                            help="joint acceleration limit (m/s^2)")
        parser.add_argument("--effort", type=_positive, default=2000.0, help="joint effort limit (N)")
        parser.add_argument("--name", default=None, help="machine name (default: from the design)")
        target = parser.add_mutually_exclusive_group()
        target.add_argument("--output", "-o", metavar="FILE", default=None,
                            help="write the machine file here ('-': stdout, the default)")
        target.add_argument("--default", action="store_true",
                            help="overwrite the package's default machine file (config/machine.yaml)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import design
        from pkm_controller.machine import default_machine_path, dump_machine, parse_machine

        thresholds = _thresholds(args)
        angle = design.SQUARE_ANGLES[args.square]
        square = design.largest_square(args.L, angle, thresholds, kind=args.square)
        if square.status is not design.DesignStatus.OK:
            print(f"square ({args.square}): {square.reason}", file=sys.stderr)
            return 1
        leg = design.beta_range(args.l1, args.l2, square.side, args.threshold, center=square.center,
                                psi=angle)
        if leg.status is design.DesignStatus.EMPTY:
            print(f"no beta range for L1 = {args.l1} m, L2 = {args.l2} m: {leg.reason}", file=sys.stderr)
            return 1
        name = args.name or f"design-{args.square}-L1-{args.l1:g}-L2-{args.l2:g}"
        geometry = design.design_geometry(args.L, square, args.l1, args.l2, leg, thresholds,
                                          velocity=args.velocity, acceleration=args.acceleration,
                                          effort=args.effort, name=name)
        command = _export_command(args)
        comment = (
            f"Generated by: {command}\n"
            f"Design (pkm_controller.design, docs/design.md): L = {args.L:g} m, square ({args.square}) "
            f"of side {square.side:.6f} m (area {square.area:.6f} m^2)\n"
            f"centred at ({square.center[0]:.6g}, {square.center[1]:.6g}) m, psi along its first side; "
            f"L1 = {args.l1:g} m, L2 = {args.l2:g} m, T = {args.threshold:g}.\n"
            f"Design beta range [{math.degrees(leg.beta_min):.4f}, {math.degrees(leg.beta_max):.4f}] deg; "
            f"beta_range below is inset by {math.degrees(design.BETA_INSET):g} deg at each end.\n"
            f"Joint travel: IK over the square x beta_range, widened by "
            f"{100 * design.TRAVEL_MARGIN_FRACTION:g} % of the travel (at least "
            f"{1000 * design.TRAVEL_MARGIN_MIN:g} mm) at each end.")
        text = dump_machine(geometry, comment)
        parse_machine(text, "<export>")  # the file must load back (raises MachineFileError if not)
        if args.default:
            path: Path | None = default_machine_path()
        elif args.output and args.output != "-":
            path = Path(args.output)
        else:
            path = None
        if path is None:
            sys.stdout.write(text)
            return 0
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        except OSError as error:
            raise errors.InputError(f"cannot write {path}: {error}") from None
        print(f"wrote {path} (beta in [{math.degrees(geometry.beta_range[0]):.3f}, "
              f"{math.degrees(geometry.beta_range[1]):.3f}] deg)", file=sys.stderr)
        return 0


def _export_command(args: argparse.Namespace) -> str:
    parts = ["./pkm design export", f"--square {args.square}", f"--l1 {args.l1:g}", f"--l2 {args.l2:g}"]
    if args.L != 1.0:
        parts.append(f"--L {args.L:g}")
    if args.threshold != 0.2:
        parts.append(f"--threshold {args.threshold:g}")
    if args.name:
        parts.append(f"--name {args.name}")
    if args.default:
        parts.append("--default")
    elif args.output:
        parts.append(f"--output {args.output}")
    return " ".join(parts)


class DesignPlot(Verb):
    name = "design plot"
    group_help = _GROUP_HELP
    help = "PNG figures: workspace with the lambda field and both squares, beta map, leg-3 margins"
    description = (
        "Writes workspace.png (Cartesian workspace, lambda band, singular curves, isotropic point, "
        "both optimal squares: the paper's Figs. 5-6), beta_map.png (range of beta over (L1, L2) "
        "with the best ratio per L1: Fig. 8) and leg3_margins.png (m_a, m_b over the square at "
        "beta_min, 0, beta_max) into a directory.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        _add_band(parser)
        parser.add_argument("--output-dir", default="out/design", metavar="DIR",
                            help="directory of the PNG files (default out/design)")
        parser.add_argument("--l1", type=_positive, default=1.0, metavar="M", help="L1 of the design (m)")
        parser.add_argument("--l2", type=_positive, default=1.8, metavar="M", help="L2 of the design (m)")
        parser.add_argument("--square", type=_square_choice, default="b", metavar="{a,b,SIDE}",
                            help="square of leg 3: a, b or a side in m (centred at S, at 45 deg; "
                                 "default b)")
        parser.add_argument("--threshold", type=_positive, default=0.2, metavar="T",
                            help="lower bound of m_a and m_b (default 0.2)")
        parser.add_argument("--map-size", type=int, default=41, metavar="N",
                            help="N x N grid of the beta map (default 41)")
        parser.add_argument("--workers", type=int, default=1, help="processes for the map (default 1)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import design, design_plots

        if args.map_size < 2:
            raise errors.InputError(f"--map-size {args.map_size}: need at least 2")
        thresholds = _thresholds(args)
        out = Path(args.output_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise errors.InputError(f"cannot create {out}: {error}") from None
        squares = design.useful_workspaces(args.L, thresholds)
        written = [design_plots.plot_workspace(args.L, thresholds, squares, out / "workspace.png")]
        if isinstance(args.square, str):
            square = squares[args.square]
            square_label = f"square ({args.square})"
        else:
            side = float(args.square)
            square = design.SquareResult(design.DesignStatus.OK, "explicit side", f"{side:g} m",
                                         design.ANGLE_B, side, side * side, (0.0, 0.0), (), 0)
            square_label = "square"
        n = args.map_size
        l1s = [0.2 + 1.8 * i / (n - 1) for i in range(n)]
        l2s = [0.2 + 3.8 * i / (n - 1) for i in range(n)]
        with _Progress(f"beta map {n} x {n}") as progress:
            beta_map = design.beta_range_map(l1s, l2s, square.side, args.threshold, center=square.center,
                                             psi=square.angle, progress=progress,
                                             workers=max(1, args.workers))
        written.append(design_plots.plot_beta_map(beta_map, out / "beta_map.png",
                                                  design_point=(args.l1, args.l2),
                                                  square_label=square_label))
        leg = design.beta_range(args.l1, args.l2, square.side, args.threshold, center=square.center,
                                psi=square.angle)
        written.append(design_plots.plot_leg3_margins(square, leg, out / "leg3_margins.png"))
        for path in written:
            print(path)
        return 0
