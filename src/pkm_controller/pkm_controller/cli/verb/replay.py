"""`./pkm replay BAG`: republish a bag with its recorded timing and QoS, like `ros2 bag play`.

The player node of `nodes/player_node.py` runs in this process, so Ctrl-C stops the playback.

Onto a live machine (issue 9: a default replay of joint commands and plant streams faulted the
plant): when the graph shows a machine role (machine_probe), only the command topics
(topics.COMMAND_TOPICS, through the controller's checks) are played by default; any other topic
must be named with --topics and confirmed with --onto-live-machine, or the replay is refused
(MachineUpError, nothing played). With no machine up everything is played, as for a viewer.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pkm_controller import errors
from pkm_controller.cli.api.ros_arguments import ros_string_list
from pkm_controller.cli.verb import Verb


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
        parser.add_argument("--onto-live-machine", action="store_true",
                            help="with a machine up, also play the non-command topics named by --topics "
                                 "(by default only the command topics go onto a live machine)")
        parser.add_argument("--discovery-wait", type=float, default=None, metavar="S",
                            help="watch the ROS graph S seconds for a live machine before playing "
                                 "(default: discovery_wait_s of parameters.LAUNCHER, 3.5 s)")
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

        remaps = player_node.parse_remaps(args.remap)  # fail early on a malformed remap
        selected = live_machine_selection(bag, list(args.topics), remaps, args.onto_live_machine,
                                          args.discovery_wait)
        params = ["-p", f"bag:={bag.resolve()}", "-p", f"rate:={float(args.rate)}",
                  "-p", f"start_offset_s:={float(args.start_offset)}",
                  "-p", f"loop:={'true' if args.loop else 'false'}", "-p", f"restamp:={args.restamp}",
                  "-p", f"delay_s:={float(args.delay)}",
                  "-p", f"wait_for_subscribers_s:={float(args.wait_subscribers)}",
                  "-p", f"min_subscribers:={int(args.min_subscribers)}"]
        if selected:
            params += ["-p", f"topics:={ros_string_list(selected)}"]
        if args.remap:
            params += ["-p", f"remap:={ros_string_list(args.remap)}"]
        return player_node.main(["pkm_replay", "--ros-args", *params], raise_errors=True)


def live_machine_selection(bag: Path, named: list[str], remaps: dict[str, str], confirmed: bool,
                           discovery_wait_s: float | None = None) -> list[str]:
    """The topics to play: `named` (empty = all) when no machine is up; with one up, the command
    topics of the bag by default, and non-command topics (after remapping) only when named and
    confirmed. MachineUpError when refused, InputError when the bag has nothing to play."""
    from pkm_controller import topics
    from pkm_controller.bag.info import bag_info
    from pkm_controller.machine_probe import MachineProbe

    with MachineProbe(discovery_wait_s) as probe:
        live = probe.roles_up()
    if not live:
        return named
    commands = {spec.name for spec in topics.COMMAND_TOPICS}
    evidence = "; ".join(f"{role}: {what}" for role, what in sorted(live.items()))
    if not named:
        in_bag = {t.name for t in bag_info(bag).topics if t.count > 0}
        selected = sorted(commands & in_bag)
        if not selected:
            raise errors.InputError(
                f"a machine is up ({evidence}) and {bag} holds no command topic "
                f"({', '.join(sorted(commands))}); name topics with --topics and --onto-live-machine")
    else:
        selected = ["/" + t.lstrip("/") for t in named if t]
    others = sorted({remaps.get(t, t) for t in selected} - commands)
    if others and not confirmed:
        raise errors.MachineUpError(
            f"a machine is up ({evidence}): replaying {', '.join(others)} would feed it streams "
            "past the controller's checks. Only the command topics are played onto a live machine "
            "unless --onto-live-machine confirms the named topics. Nothing was played.")
    print(f"a machine is up: playing {', '.join(selected)}", flush=True)
    return selected
