"""`./pkm resume`: clear a latched halt (the controller's resume service); refused while faulted
(`./pkm reset` clears faults)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.verb import Verb


class ResumeVerb(Verb):
    name = "resume"
    help = "clear a latched halt: commands are accepted again (the halted move is not continued)"

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.cli.api.client import connect, print_service_result

        client = connect("pkm_resume", streams=())
        try:
            return print_service_result("resume", client.resume())
        finally:
            client.close()
