"""`./pkm up`: bring up the simulated machine (one process per node) until Ctrl-C or SIGTERM.

Refuses (exit EXIT_MACHINE_UP, nothing started) when a node of a role it would start is already
on the DDS domain; stops the machine (exit EXIT_NODE_SILENT) when a node stops responding."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from pkm_controller.cli.api.arguments import add_foxglove_arguments, control_rate_hz
from pkm_controller.cli.api.exit_codes import EXIT_NODE_SILENT, EXIT_NOT_OK, EXIT_OK
from pkm_controller.cli.verb import Verb

NODE_CHOICES = ("controller", "watchdog", "plant", "aggregator", "scene", "recorder")
"""The nodes `--only` can name (the launcher's node names)."""


class UpVerb(Verb):
    name = "up"
    help = ("bring up the simulated machine (controller, watchdog, plant, aggregator, 3D scene, recorder) "
            "until Ctrl-C")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--machine", default="", help="machine YAML file (default: config/machine.yaml)")
        parser.add_argument("--only", nargs="+", choices=NODE_CHOICES, default=(), metavar="NODE",
                            help="start only these nodes (e.g. plant on one host, controller watchdog "
                                 "on another of the same DDS domain)")
        parser.add_argument("--single-process", action="store_true",
                            help="controller, watchdog and plant in one process (one executor)")
        parser.add_argument("--run-name", default="run", help="name of the recorded bag")
        parser.add_argument("--bag", default="", help="bag path (default bags/<UTC time>_<run name>.mcap)")
        parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
        parser.add_argument("--ready-timeout", type=float, default=20.0, help="seconds to wait for the nodes")
        parser.add_argument("--rate", type=control_rate_hz, default=None, metavar="HZ",
                            help="control rate of the whole machine, Hz (default: the nodes' parameter "
                                 "files, 500 Hz)")
        parser.add_argument("--realtime-priority", type=int, default=None, choices=range(100), metavar="N",
                            help="SCHED_FIFO priority of the control loops, 1-99, 0 = normal scheduling "
                                 "(default: the nodes' parameter, 50; without root or CAP_SYS_NICE the "
                                 "loops say so and run unprioritised)")
        add_foxglove_arguments(parser, flag_prefix="--foxglove-")
        parser.add_argument("--foxglove", action="store_true",
                            help="also serve the live view: a Foxglove WebSocket server (its own process) "
                                 "forwarding every machine topic, halt/reset/enable and the parameters")
        parser.add_argument("--network", action="store_true",
                            help="discover nodes on the local network too (ROS_AUTOMATIC_DISCOVERY_RANGE="
                                 "SUBNET), e.g. for `--only` subsets on two hosts; default: this host only "
                                 "(unless the environment says otherwise). DDS traffic is not encrypted.")
        parser.add_argument("--udp-only", action="store_true",
                            help="the machine's processes on UDP only, without Fast DDS shared memory: "
                                 "a stopped subscriber cannot make a publish wait (up to 2 s), at more "
                                 "CPU per publish (README, Transport)")
        parser.add_argument("--silence-timeout", type=float, default=None, metavar="S",
                            help="stop the machine when a node publishes no diagnostics for S seconds "
                                 "(default: silence_timeout_s of parameters.LAUNCHER, 3 s)")
        parser.add_argument("--discovery-wait", type=float, default=None, metavar="S",
                            help="watch the ROS graph S seconds for a machine already up before starting "
                                 "(default: discovery_wait_s of parameters.LAUNCHER, 3.5 s)")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.launcher import Launcher, LaunchOptions

        if args.network:
            # Going onto the network is an explicit choice: this process (its graph probe) and
            # every node it starts discover over the subnet.
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
            os.environ.pop("ROS_LOCALHOST_ONLY", None)
        options = LaunchOptions(machine_file=args.machine, only=args.only,
                                single_process=args.single_process, record=not args.no_record,
                                run_name=args.run_name, bag_path=args.bag, rate_hz=args.rate,
                                realtime_priority=args.realtime_priority, foxglove=args.foxglove,
                                silence_timeout_s=args.silence_timeout, discovery_wait_s=args.discovery_wait,
                                udp_only=args.udp_only)
        if args.foxglove_host is not None:
            options.foxglove_host = args.foxglove_host
        if args.foxglove_port is not None:
            options.foxglove_port = args.foxglove_port
        # The handler only records the signal: anything that takes a lock (threading.Event.set)
        # can deadlock when the signal lands while the main thread holds that lock. SIGTERM is
        # turned into the same clean stop as Ctrl-C.
        stop_signals: list[int] = []
        signal.signal(signal.SIGTERM, lambda signum, _frame: stop_signals.append(signum))
        launcher = Launcher(options)
        print(f"discovery: {discovery_scope(os.environ)}; machine transport: "
              f"{launcher.transport.description}", flush=True)
        clean_shared_memory()
        try:
            launcher.refuse_if_up()  # MachineUpError: nothing started
        except BaseException:
            launcher.stop()
            raise
        silent: dict[str, float] = {}
        try:
            for child in launcher.start():
                print(f"started {child.name} (pid {child.pid}): {' '.join(child.nodes)}", flush=True)
            launcher.wait_ready(args.ready_timeout)
            print("machine up" + (f"; recording to {launcher.bag_path}" if launcher.bag_path else "")
                  + (f"; Foxglove live view on {launcher.viewer_address}" if launcher.viewer_address else "")
                  + "; Ctrl-C to stop", flush=True)
            signal.signal(signal.SIGINT, lambda signum, _frame: stop_signals.append(signum))
            probe = launcher.open_probe()
            while not stop_signals:
                dead = [c for c in launcher.children if not c.running()]
                if dead:
                    for child in dead:
                        print(f"{child.name} (pid {child.pid}) exited with code {child.popen.returncode}",
                              file=sys.stderr)
                    break
                silent = launcher.silent_nodes()
                if silent:
                    for name, age in sorted(silent.items()):
                        print(f"{name} is not responding: no diagnostics for {age:.1f} s (bound "
                              f"{probe.silence_timeout_s:g} s); stopping the machine", file=sys.stderr,
                              flush=True)
                    probe.report_silent(silent)
                    break
                probe.spin_for(0.2)
        except KeyboardInterrupt:
            stop_signals.append(signal.SIGINT)  # Ctrl-C before the machine was up
        finally:
            codes = launcher.stop(unresponsive=tuple(silent))
            print("stopped: " + ", ".join(f"{name} (exit {code})" for name, code in codes.items()),
                  flush=True)
            if launcher.bag_path:
                print(f"bag: {launcher.bag_path}")
        if silent:
            return EXIT_NODE_SILENT
        return EXIT_OK if stop_signals else EXIT_NOT_OK


def clean_shared_memory() -> None:
    """Remove what Fast DDS processes killed with SIGKILL left in /dev/shm (fastdds_shm: only
    files whose lock nobody holds), saying so when there was any: a machine host that runs for
    months does not fill its RAM with them."""
    from pkm_controller import fastdds_shm

    zombies = fastdds_shm.find_zombies()
    if zombies:
        fastdds_shm.remove_zombies(zombies)
        print(f"shared memory: removed {fastdds_shm.summary(zombies)}", flush=True)


def discovery_scope(environ: dict[str, str] | os._Environ[str]) -> str:
    """What the nodes' discovery reaches, in words, from the ROS variables of `environ`."""
    scope = environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "") or "SUBNET (rmw default)"
    peers = environ.get("ROS_STATIC_PEERS", "")
    text = {"LOCALHOST": "LOCALHOST (this host only)", "OFF": "OFF (static peers only)",
            "SUBNET": "SUBNET (the local network)"}.get(scope, scope)
    return (text + (f", static peers {peers}" if peers else "")
            + f", ROS_DOMAIN_ID {environ.get('ROS_DOMAIN_ID', '0')}")
