"""`./pkm record [TOPICS...]` and `./pkm replay BAG`: record and replay a running system.

Both run their node in this process (the recorder and player nodes of `nodes/`), so Ctrl-C
finalises the bag or stops the playback.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pkm_controller import errors
from pkm_controller.cli.verb import Verb


def _ros_list(values: list[str]) -> str:
    """A ROS parameter string array literal (YAML flow, single-quoted): ['a','b:=c']."""
    for value in values:
        if "'" in value:
            raise errors.InputError(f"{value!r}: a topic name cannot contain a quote")
    return "[" + ",".join(f"'{v}'" for v in values) + "]"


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
            params += ["-p", f"topics:={_ros_list(args.topics)}"]
        return recorder_node.main(["pkm_record", "--ros-args", *params], duration_s=args.duration,
                                 raise_errors=True)


class ReplayVerb(Verb):
    name = "replay"
    help = "republish a bag with its recorded timing and QoS (rate, offset, loop, topics, remaps)"
    description = ("Like `ros2 bag play`. The header.stamp of pkm setpoints and trajectories is "
                   "rewritten to the time of publication by default (--restamp auto), so that a live "
                   "controller does not refuse them as stale; --restamp none republishes the bytes as "
                   "recorded.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="an .mcap file")
        parser.add_argument("-r", "--rate", type=float, default=1.0, help="rate factor (2 = twice as fast)")
        parser.add_argument("--start-offset", type=float, default=0.0, help="skip the first S seconds")
        parser.add_argument("-l", "--loop", action="store_true", help="play again and again until Ctrl-C")
        parser.add_argument("--topics", nargs="+", default=[], help="play only these topics")
        parser.add_argument("--remap", nargs="+", default=[], metavar="OLD:=NEW", help="rename topics")
        parser.add_argument("--restamp", choices=("auto", "all", "none"), default="auto",
                            help="rewrite header.stamp to now: auto = pkm setpoints/trajectories")
        parser.add_argument("--delay", type=float, default=0.5,
                            help="wait S seconds after the subscribers matched, before the first message")
        parser.add_argument("--wait-subscribers", type=float, default=5.0,
                            help="wait up to S seconds until every topic has a subscriber (0: no wait)")
        parser.add_argument("--min-subscribers", type=int, default=1, metavar="N",
                            help="subscribers each topic needs before playing (2: a node and a recorder)")

    def main(self, args: argparse.Namespace) -> int:
        bag = Path(args.bag)
        if not bag.is_file():
            raise errors.InputError(f"no such bag file: {args.bag}")
        if args.rate <= 0:
            raise errors.InputError(f"--rate must be > 0, got {args.rate}")
        if args.min_subscribers < 1:
            raise errors.InputError(f"--min-subscribers must be >= 1, got {args.min_subscribers}")
        if args.start_offset < 0 or args.delay < 0 or args.wait_subscribers < 0:
            raise errors.InputError("--start-offset, --delay and --wait-subscribers must be >= 0 s")
        from pkm_controller.nodes import player_node

        player_node.parse_remaps(args.remap)  # fail early on a malformed remap
        params = ["-p", f"bag:={bag.resolve()}", "-p", f"rate:={float(args.rate)}",
                  "-p", f"start_offset_s:={float(args.start_offset)}",
                  "-p", f"loop:={'true' if args.loop else 'false'}", "-p", f"restamp:={args.restamp}",
                  "-p", f"delay_s:={float(args.delay)}",
                  "-p", f"wait_for_subscribers_s:={float(args.wait_subscribers)}",
                  "-p", f"min_subscribers:={int(args.min_subscribers)}"]
        if args.topics:
            params += ["-p", f"topics:={_ros_list(args.topics)}"]
        if args.remap:
            params += ["-p", f"remap:={_ros_list(args.remap)}"]
        return player_node.main(["pkm_replay", "--ros-args", *params], raise_errors=True)
