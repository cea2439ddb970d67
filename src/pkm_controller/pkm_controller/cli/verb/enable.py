"""`./pkm enable [--off]`: the controller's enable service (motion allowed, or held)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.verb import Verb


class EnableVerb(Verb):
    name = "enable"
    help = "enable (or with --off disable) motion"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--off", action="store_true", help="disable motion (hold)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.cli.api.client import connect, print_service_result

        client = connect("pkm_enable", streams=())
        try:
            return print_service_result("enable", client.enable(not args.off))
        finally:
            client.close()
