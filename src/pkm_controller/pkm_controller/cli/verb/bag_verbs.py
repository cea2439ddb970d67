"""`./pkm bag info|plot|repair BAG`: inspect, plot and repair recorded MCAP bags (no ROS needed)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pkm_controller import errors
from pkm_controller.cli.verb import Verb

GROUP_HELP = "inspect, plot and repair recorded MCAP bags"


def _existing_bag(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise errors.InputError(f"no such bag file: {text}")
    return path


class BagInfoVerb(Verb):
    name = "bag info"
    help = "topics, types, counts, frequencies, duration and size of a bag (like `ros2 bag info`)"
    group_help = GROUP_HELP

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="an .mcap file")
        parser.add_argument("--json", action="store_true", help="print one JSON object (ns, s, Hz)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.info import bag_info, format_info

        info = bag_info(_existing_bag(args.bag))
        print(json.dumps(info.as_dict(), indent=2) if args.json else format_info(info))
        # An unindexed bag is readable but not ok: it needs `pkm bag repair`.
        return 0 if info.complete else 1


class BagPlotVerb(Verb):
    name = "bag plot"
    help = "PNG figures of a run: joints, tracking error, margins vs thresholds, tool path"
    group_help = GROUP_HELP

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="an .mcap file")
        parser.add_argument("-o", "--output-dir", default=None,
                            help="where to write the PNG files; default: <bag stem>_plots/ next to the bag")
        parser.add_argument("--machine", metavar="FILE", default=None,
                            help="machine file for the workspace square; default: config/machine.yaml")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.plot import plot_bag

        written = plot_bag(_existing_bag(args.bag), args.output_dir, args.machine)
        for path in written:
            print(path)
        if not written:
            print("no machine topic in this bag: nothing to plot")
        return 0 if written else 1


class BagRepairVerb(Verb):
    name = "bag repair"
    help = "rewrite a bag cut off by a crash into a fully indexed bag, saying how many messages it kept"
    group_help = GROUP_HELP

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="an .mcap file (complete or truncated)")
        target = parser.add_mutually_exclusive_group()
        target.add_argument("-o", "--output", default=None,
                            help="repaired bag; default: <stem>.repaired.mcap next to the input")
        target.add_argument("--in-place", action="store_true", help="replace the input file")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.repair import repair

        result = repair(_existing_bag(args.bag), args.output, in_place=args.in_place)
        if result.output is not None:
            print(f"{result.output}: kept {result.kept_messages} messages")
        for topic, count in sorted(result.topics.items()):
            print(f"  {topic}: {count}")
        print(result.reason)
        return 0 if result.ok else 1
