"""`./pkm watch`: live tables of the margins, joint states, controller and diagnostics, beside the
aggregated diagnostics tree (below it on a terminal narrower than 160 columns)."""

from __future__ import annotations

import argparse
import time

from pkm_controller.cli.verb import Verb

WIDE_TERMINAL_COLUMNS = 160
"""From this width on, the tree is drawn beside the tables; below them on a narrower terminal."""


class WatchVerb(Verb):
    name = "watch"
    help = "live terminal table of margins, joint states and diagnostics, beside the aggregated tree"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--once", action="store_true", help="print one snapshot and exit")
        parser.add_argument("--rate", type=float, default=5.0, help="refresh rate, Hz")
        parser.add_argument("--wait", type=float, default=5.0,
                            help="--once: most seconds to wait for every node's diagnostics")

    def main(self, args: argparse.Namespace) -> int:
        from rich.console import Console
        from rich.live import Live

        from pkm_controller import topics
        from pkm_controller.cli.api.client import connect

        client = connect("pkm_watch", aggregated=True)
        try:
            # After connect, which names a missing ROS environment: the tables import rclpy.
            from pkm_controller.cli.api.watch_tables import render_tables

            console = Console()
            wide = console.width >= WIDE_TERMINAL_COLUMNS
            if args.once:
                # Diagnostics come at ~1 Hz per node: wait (up to --wait) until each machine node
                # has reported, and the aggregator has sent its tree if it runs; not for a count
                # of statuses (one node alone publishes several).
                snapshot_nodes = (topics.CONTROLLER_NODE, topics.WATCHDOG_NODE, topics.PLANT_NODE)

                def complete() -> bool:
                    reporting = {name.split(":", 1)[0] for name in list(client.diagnostics)}
                    tree_due = topics.AGGREGATOR_NODE in client.node.get_node_names()
                    return (client.get("joints") is not None
                            and all(node in reporting for node in snapshot_nodes)
                            and (bool(client.aggregated) or not tree_due))

                client.wait_for(complete, args.wait)
                console.print(render_tables(client, side_by_side=wide))
                return 0 if client.get("joints") is not None else 1
            with Live(render_tables(client, wide), console=console, refresh_per_second=args.rate) as live:
                while True:
                    time.sleep(1.0 / args.rate)
                    live.update(render_tables(client, console.width >= WIDE_TERMINAL_COLUMNS))
        finally:
            client.close()
