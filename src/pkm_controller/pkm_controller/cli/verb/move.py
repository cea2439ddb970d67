"""`./pkm move X Y BETA`: one tool setpoint, waited for until it arrives or is refused; Ctrl-C
(or SIGTERM) halts the motion it started."""

from __future__ import annotations

import argparse
import math

from pkm_controller.cli.api.arguments import any_float
from pkm_controller.cli.verb import Verb


class MoveVerb(Verb):
    name = "move"
    help = "send one tool setpoint X Y BETA (m, m, rad) and wait until it arrives or is refused"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("x", type=any_float, help="x, m")
        parser.add_argument("y", type=any_float, help="y, m")
        parser.add_argument("beta", type=any_float, help="beta, rad (degrees with --deg)")
        parser.add_argument("--feed", type=float, default=0.0, help="feed, m/s (0 = controller default)")
        parser.add_argument("--timeout", type=float, default=30.0,
                            help="seconds to wait for the machine, then for arrival")
        parser.add_argument("--deg", action="store_true", help="BETA in degrees")
        parser.add_argument("--frame", default="pkm_base", help=argparse.SUPPRESS)

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.cli.api.client import (
            connect,
            halt_on_interrupt,
            print_move_result,
            wait_for_machine,
        )

        beta = math.radians(args.beta) if args.deg else args.beta
        client = connect("pkm_move", streams=("state",))
        try:
            wait_for_machine(client, args.timeout)
            with halt_on_interrupt(client, "move"):
                stamp = client.send_setpoint(args.x, args.y, beta, feed=args.feed, frame_id=args.frame)
                return print_move_result(client.wait_result(stamp, args.timeout), "move")
        finally:
            client.close()
