"""`./pkm halt`: the controller's halt service (a controlled deceleration, then hold)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.verb import Verb


class HaltVerb(Verb):
    name = "halt"
    help = "stop motion with a controlled deceleration and hold"

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.cli.api.client import connect, print_service_result

        client = connect("pkm_halt", streams=())
        try:
            return print_service_result("halt", client.halt())
        finally:
            client.close()
