"""`./pkm up`: bring up the simulated machine (one process per node) until Ctrl-C or SIGTERM."""

from __future__ import annotations

import argparse
import signal
import sys
import time

from pkm_controller.cli.api.arguments import add_foxglove_arguments, control_rate_hz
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

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.launcher import Launcher, LaunchOptions

        options = LaunchOptions(machine_file=args.machine, only=args.only,
                                single_process=args.single_process, record=not args.no_record,
                                run_name=args.run_name, bag_path=args.bag, rate_hz=args.rate,
                                realtime_priority=args.realtime_priority, foxglove=args.foxglove)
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
        try:
            for child in launcher.start():
                print(f"started {child.name} (pid {child.pid}): {' '.join(child.nodes)}", flush=True)
            launcher.wait_ready(args.ready_timeout)
            print("machine up" + (f"; recording to {launcher.bag_path}" if launcher.bag_path else "")
                  + (f"; Foxglove live view on {launcher.viewer_address}" if launcher.viewer_address else "")
                  + "; Ctrl-C to stop", flush=True)
            signal.signal(signal.SIGINT, lambda signum, _frame: stop_signals.append(signum))
            while not stop_signals:
                dead = [c for c in launcher.children if not c.running()]
                if dead:
                    for child in dead:
                        print(f"{child.name} (pid {child.pid}) exited with code {child.popen.returncode}",
                              file=sys.stderr)
                    break
                time.sleep(0.2)
        except KeyboardInterrupt:
            stop_signals.append(signal.SIGINT)  # Ctrl-C before the machine was up
        finally:
            codes = launcher.stop()
            print("stopped: " + ", ".join(f"{name} (exit {code})" for name, code in codes.items()),
                  flush=True)
            if launcher.bag_path:
                print(f"bag: {launcher.bag_path}")
        return 0 if stop_signals else 1
