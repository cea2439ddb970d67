"""`./pkm design plot`: PNG figures like the paper's Figs. 5-6 and 8, and leg 3's margins.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pkm_controller import errors
from pkm_controller.cli.api.design import (
    DESIGN_GROUP_HELP,
    ProgressBar,
    add_band_options,
    add_leg_options,
    thresholds_from_args,
)
from pkm_controller.cli.verb import Verb


class DesignPlot(Verb):
    name = "design plot"
    group_help = DESIGN_GROUP_HELP
    help = "PNG figures: workspace with the lambda field and both squares, beta map, leg-3 margins"
    description = (
        "Writes workspace.png (Cartesian workspace, lambda band, singular curves, isotropic point, "
        "both optimal squares: the paper's Figs. 5-6), beta_map.png (range of beta over (L1, L2) "
        "with the best ratio per L1: Fig. 8) and leg3_margins.png (m_a, m_b over the square at "
        "beta_min, 0, beta_max) into a directory.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_band_options(parser)
        parser.add_argument("--output-dir", default="out/design", metavar="DIR",
                            help="directory of the PNG files (default out/design)")
        add_leg_options(parser)
        parser.add_argument("--map-size", type=int, default=41, metavar="N",
                            help="N x N grid of the beta map (default 41)")
        parser.add_argument("--workers", type=int, default=1, help="processes for the map (default 1)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import design, design_plots

        if args.map_size < 2:
            raise errors.InputError(f"--map-size {args.map_size}: need at least 2")
        thresholds = thresholds_from_args(args)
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
        with ProgressBar(f"beta map {n} x {n}") as progress:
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
