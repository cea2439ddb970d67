"""`./pkm reset`: clear the latched faults of the plant, then of the controller (and a latched
halt with them)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.verb import Verb


class ResetVerb(Verb):
    name = "reset"
    help = "clear latched faults of the plant and the controller"

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.cli.api.client import connect, print_service_result

        client = connect("pkm_reset", streams=())
        try:
            plant, controller = client.reset_faults()
            code = print_service_result("plant reset", plant) if plant is not None else 0
            return max(code, print_service_result("controller reset", controller))
        finally:
            client.close()
