"""`./pkm record [TOPICS...]`: record topics of a running system into a rosbag2-compatible MCAP bag.

The recorder node of `nodes/recorder_node.py` runs in this process, so Ctrl-C finalises the bag.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pkm_controller import errors
from pkm_controller.cli.api.ros_arguments import ros_string_list
from pkm_controller.cli.verb import Verb


class RecordVerb(Verb):
    name = "record"
    help = "record topics of a running system into bags/<UTC time>_<name>.mcap (Ctrl-C stops)"
    description = ("Record raw CDR into a rosbag2-compatible MCAP bag. Without TOPICS: the "
                   "machine's topics; with --all: every topic. Topics that appear later are picked up.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("topics", nargs="*", help="topics to record (default: the machine's topics)")
        parser.add_argument("-a", "--all", action="store_true", help="record every topic of the graph")
        parser.add_argument("-o", "--output", default="",
                            help="bag file (default: bags/<UTC time>_<name>.mcap)")
        parser.add_argument("-n", "--name", default="record", help="run name in the default file name")
        parser.add_argument("--flush-period", type=float, default=0.2,
                            help="flush + fsync period, s (bounds what a crash loses)")
        parser.add_argument("--duration", type=float, default=0.0,
                            help="stop after this many seconds (0: until Ctrl-C)")

    def main(self, args: argparse.Namespace) -> int:
        if args.all and args.topics:
            raise errors.InputError("give either TOPICS or --all, not both")
        if args.flush_period <= 0:
            raise errors.InputError(f"--flush-period must be > 0 s, got {args.flush_period}")
        try:
            import rclpy  # noqa: F401
        except ImportError as error:
            raise errors.RosEnvironmentError(f"rclpy is not importable: {error}") from error
        from pkm_controller.nodes import recorder_node

        params = ["-p", f"run_name:={args.name}", "-p", f"flush_period_s:={args.flush_period}"]
        if args.output:
            params += ["-p", f"output_path:={Path(args.output).resolve()}"]
        if args.all:
            params += ["-p", "topics:=['*']"]
        elif args.topics:
            params += ["-p", f"topics:={ros_string_list(args.topics)}"]
        return recorder_node.main(["pkm_record", "--ros-args", *params], duration_s=args.duration,
                                 raise_errors=True)
