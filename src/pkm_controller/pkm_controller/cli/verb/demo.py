"""`./pkm demo`: bring the machine up, run the demo part program, stop, then print the run's
summary from the bag it recorded (bag/summary.py) and write its figures (bag/plot.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pkm_controller import errors
from pkm_controller.cli.verb import Verb


class DemoVerb(Verb):
    name = "demo"
    help = "bring the machine up, run the demo part program, shut down, print a summary and plots"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--program", default="", help="part program (default config/demo_part.ngc)")
        parser.add_argument("--timeout", type=float, default=180.0, help="seconds for the program")
        parser.add_argument("--no-plot", action="store_true", help="skip the figures")
        parser.add_argument("--verbose", action="store_true", help="show the nodes' output")

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.bag.summary import format_summary, summarise_bag
        from pkm_controller.cli.api.client import connect, wait_for_machine
        from pkm_controller.cli.api.program import run_program, start_pose
        from pkm_controller.launcher import CONFIG_DIR, Launcher, LaunchOptions
        from pkm_controller.part_program import load_part_program

        program = Path(args.program) if args.program else CONFIG_DIR / "demo_part.ngc"
        if not program.is_file():
            raise errors.InputError(f"{program}: no such part program")
        launcher = Launcher(LaunchOptions(run_name="demo", quiet=not args.verbose))
        code, verdict = 1, "not run"
        try:
            for child in launcher.start():
                print(f"started {child.name} (pid {child.pid})", flush=True)
            launcher.wait_ready(30.0)
            print(f"machine up; recording to {launcher.bag_path}", flush=True)
            client = connect("pkm_demo", streams=("state",))
            try:
                wait_for_machine(client, 15.0)
                steps = load_part_program(str(program), start_pose(client))
                print(f"running {program} ({len(steps)} steps)", flush=True)
                code, verdict = run_program(client, steps, args.timeout, verbose=False)
            finally:
                client.close()
        finally:
            codes = launcher.stop()
            print("stopped: " + ", ".join(f"{n} (exit {c})" for n, c in codes.items()), flush=True)
        print(verdict)
        bag = launcher.bag_path
        if not bag or not Path(bag).is_file():
            raise errors.BagError(f"the recorder did not leave a bag (path: {bag})")
        print(format_summary(summarise_bag(bag)))
        print(f"bag: {bag}")
        if not args.no_plot:
            try:
                from pkm_controller.bag import plot as bag_plot
            except ImportError as error:
                print(f"plots skipped: {error}")
            else:
                for figure in bag_plot.plot_bag(bag):
                    print(f"figure: {figure}")
        return code
