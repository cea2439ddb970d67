"""`./pkm bag repair BAG`: rewrite a bag cut off by a crash into a fully indexed one (no ROS needed)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.api.bags import BAG_GROUP_HELP, existing_bag
from pkm_controller.cli.verb import Verb


class BagRepairVerb(Verb):
    name = "bag repair"
    help = "rewrite a bag cut off by a crash into a fully indexed bag, saying how many messages it kept"
    group_help = BAG_GROUP_HELP

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="an .mcap file (complete or truncated)")
        target = parser.add_mutually_exclusive_group()
        target.add_argument("-o", "--output", default=None,
                            help="repaired bag; default: <stem>.repaired.mcap next to the input")
        target.add_argument("--in-place", action="store_true", help="replace the input file")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.repair import repair

        result = repair(existing_bag(args.bag), args.output, in_place=args.in_place)
        if result.output is not None:
            print(f"{result.output}: kept {result.kept_messages} messages")
        for topic, count in sorted(result.topics.items()):
            print(f"  {topic}: {count}")
        print(result.reason)
        return 0 if result.ok else 1
