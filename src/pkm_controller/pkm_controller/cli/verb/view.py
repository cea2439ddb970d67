"""`./pkm view`: the live view of a machine that is already up (a Foxglove WebSocket server in
this process, as `./pkm up --foxglove` starts it beside the machine)."""

from __future__ import annotations

import argparse

from pkm_controller.cli.api.arguments import add_foxglove_arguments
from pkm_controller.cli.verb import Verb


class ViewVerb(Verb):
    name = "view"
    help = "serve the running machine to Foxglove (WebSocket, ws://127.0.0.1:8765) until Ctrl-C"
    description = ("Forwards every machine topic (raw CDR with its ROS 2 schema), the controller's "
                   "halt/reset/enable and the plant's reset as services, and the nodes' parameters "
                   "(read-only). Open Foxglove and connect to the printed address (Foxglove "
                   "WebSocket).")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_foxglove_arguments(parser)

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller import errors
        from pkm_controller.launcher import LaunchOptions, viewer_argv

        options = LaunchOptions(foxglove=True)
        if args.foxglove_host is not None:
            options.foxglove_host = args.foxglove_host
        if args.foxglove_port is not None:
            options.foxglove_port = args.foxglove_port
        try:
            from pkm_controller.nodes._runner import run_node
            from pkm_controller.nodes.foxglove_node import FoxgloveNode
        except ImportError as error:
            raise errors.RosEnvironmentError(f"ROS environment or foxglove-sdk missing: {error}") from None
        # The launcher's command line for this node, run in this process (a bad value is a
        # ConfigError, a port in use a RosEnvironmentError: cli/main maps both to exit codes).
        argv = viewer_argv(options)
        run_node(FoxgloveNode, ["pkm view", *argv[argv.index("--ros-args"):]])
        return 0
