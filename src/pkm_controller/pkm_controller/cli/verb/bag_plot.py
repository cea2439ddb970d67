"""`./pkm bag plot BAG`: the PNG figures of a recorded run (no ROS needed)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.api.bags import BAG_GROUP_HELP, existing_bag
from pkm_controller.cli.verb import Verb


class BagPlotVerb(Verb):
    name = "bag plot"
    help = "PNG figures of a run: joints, tracking error, margins vs thresholds, tool path"
    group_help = BAG_GROUP_HELP

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="an .mcap file")
        parser.add_argument("-o", "--output-dir", default=None,
                            help="where to write the PNG files; default: <bag stem>_plots/ next to the bag")
        parser.add_argument("--machine", metavar="FILE", default=None,
                            help="machine file for the workspace square; default: config/machine.yaml")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.plot import plot_bag

        written = plot_bag(existing_bag(args.bag), args.output_dir, args.machine)
        for path in written:
            print(path)
        if not written:
            print("no machine topic in this bag: nothing to plot")
        return 0 if written else 1
