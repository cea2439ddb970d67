"""`./pkm bag info BAG [--json]`: what a bag holds, like `ros2 bag info` (no ROS needed)."""

from __future__ import annotations

import argparse
import json

from pkm_controller.cli.api.bags import BAG_GROUP_HELP, existing_bag
from pkm_controller.cli.verb import Verb


class BagInfoVerb(Verb):
    name = "bag info"
    help = "topics, types, counts, frequencies, duration and size of a bag (like `ros2 bag info`)"
    group_help = BAG_GROUP_HELP

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="an .mcap file")
        parser.add_argument("--json", action="store_true", help="print one JSON object (ns, s, Hz)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.info import bag_info, format_info

        info = bag_info(existing_bag(args.bag))
        print(json.dumps(info.as_dict(), indent=2) if args.json else format_info(info))
        # An unindexed bag is readable but not ok: it needs `pkm bag repair`.
        return 0 if info.complete else 1
