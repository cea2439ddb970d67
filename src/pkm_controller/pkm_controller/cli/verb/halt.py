"""`./pkm halt`: the controller's halt service (a controlled deceleration, then hold; latched:
commands are refused until `./pkm resume`)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.verb import Verb


class HaltVerb(Verb):
    name = "halt"
    help = "stop motion with a controlled deceleration and hold until ./pkm resume"

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.cli.api.client import connect, print_service_result

        client = connect("pkm_halt", streams=())
        try:
            return print_service_result("halt", client.halt())
        finally:
            client.close()
