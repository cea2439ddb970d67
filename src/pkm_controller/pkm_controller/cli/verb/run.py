"""`./pkm run FILE`: stream a part program (CSV or LinuxCNC G-code) to the machine, or with
`--dry-run` parse, expand and check it without a machine and without ROS. A halt, a refusal or a
fault ends the run at once (non-zero, with the reason and the program line); Ctrl-C (or SIGTERM)
halts the motion it started."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pkm_controller import errors
from pkm_controller.cli.api.exit_codes import EXIT_INPUT, EXIT_USAGE
from pkm_controller.cli.verb import Verb

if TYPE_CHECKING:
    from pkm_controller.machine_client import MachineClient

DEFAULT_CHORD_TOLERANCE_MM = 0.01
"""Default of `run --chord-tolerance-mm` (part_program.DEFAULT_CHORD_TOLERANCE, in mm)."""

SAME_START_TOLERANCE = 1e-9
"""A machine this close (m, rad) to the pose the program was first parsed from runs that parse:
the points that depend on the start pose move with it by about as much (1e-9 m is far below
any check's tolerance)."""


class RunVerb(Verb):
    name = "run"
    help = "stream a part program (CSV of waypoints or LinuxCNC G-code) to the machine, or check it"
    description = ("Stream a part program to the machine: every point of the expanded path is checked "
                   "(useful workspace, beta range, margins) before motion starts. With --dry-run, "
                   "parse, expand and check it without a machine and report lines, moves, path "
                   "length, bounding box, estimated duration, words without effect and the first "
                   "error (exit 0: it can run, 4: it cannot).")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("file", help="part program: .csv, .ngc, .gcode, .nc, .tap")
        parser.add_argument("--timeout", type=float, default=300.0,
                            help="seconds for the whole program (pauses not counted)")
        parser.add_argument("--dry-run", action="store_true",
                            help="parse, expand and check the program without a machine (no ROS)")
        parser.add_argument("--json", action="store_true", help="with --dry-run: one JSON object")
        parser.add_argument("--ignore-z", action="store_true",
                            help="accept Z words (2D contour programs): Z-only moves are skipped")
        parser.add_argument("--chord-tolerance-mm", type=float, default=DEFAULT_CHORD_TOLERANCE_MM,
                            help="largest distance between an arc and its segments, mm")
        parser.add_argument("--machine", default="",
                            help="machine file the controller runs (default config/machine.yaml): "
                                 "workspace, beta range, thresholds, work offsets")
        parser.add_argument("--start", nargs=3, type=float, metavar=("X", "Y", "BETA"),
                            help="with --dry-run: start pose, m m rad (default: the centre of the "
                                 "useful workspace, beta 0, where the simulated machine starts)")
        parser.add_argument("--no-pause", action="store_true", help="do not wait for the user at M0/M1")
        parser.add_argument("--no-block-delete", action="store_true",
                            help="run lines that start with '/' (block delete off)")

    def main(self, args: argparse.Namespace) -> int:
        if args.json and not args.dry_run:
            print("pkm run: error: --json needs --dry-run", file=sys.stderr)
            return EXIT_USAGE
        if not Path(args.file).is_file():
            raise errors.InputError(f"{args.file}: no such file")
        # The client first, following no stream yet: DDS discovery of the machine (0.3-1 s) runs
        # in the background while this process imports, reads the machine file, and parses and
        # checks the program (a 100 000-line program: about 0.6 s of CPU), and the controller
        # state's 500 Hz callbacks, which slowed that work down by a third to a half on a loaded
        # host, start only after it. A bad line is still the error reported, also without ROS.
        client: MachineClient | None = None
        ros_error: errors.RosEnvironmentError | None = None
        if not args.dry_run:
            from pkm_controller.cli.api.client import connect

            try:
                client = connect("pkm_run", streams=())
            except errors.RosEnvironmentError as missing:
                ros_error = missing
        try:
            from pkm_controller import program_check
            from pkm_controller.cli.api.program import controller_limits
            from pkm_controller.machine import load_machine, load_work_offsets
            from pkm_controller.part_program import GcodeOptions, read_part_program

            machine_file = args.machine or None
            geometry = load_machine(machine_file)
            options = GcodeOptions(ignore_z=args.ignore_z, chord_tolerance=args.chord_tolerance_mm * 1e-3,
                                   block_delete=not args.no_block_delete,
                                   work_offsets=load_work_offsets(machine_file))
            limiter, watchdog = controller_limits(geometry.thresholds)
            ws = geometry.workspace
            centre = (ws.center[0], ws.center[1], 0.0) if ws is not None else (0.0, 0.0, 0.0)
            if args.dry_run:
                start = tuple(args.start) if args.start is not None else centre
                program = read_part_program(args.file, start, options)
                report = program_check.dry_run(program, geometry, watchdog, limiter, start)
                print(json.dumps(report.as_json()) if args.json else program_check.format_report(report))
                return 0 if report.ok else EXIT_INPUT
            # Parsed and checked from where the simulated machine starts; again below only when
            # the machine is elsewhere.
            guess = centre
            first = read_part_program(args.file, guess, options)
            if first.error is not None:
                raise first.error
            empty = program_check.no_motion_problem(first)
            if empty is not None:
                raise errors.InputError(empty)
            first_refusal = program_check.check_path(first.steps, geometry, watchdog)
        except BaseException:
            if client is not None:
                client.close()
            raise
        if client is None:
            assert ros_error is not None
            raise ros_error
        from pkm_controller.cli.api.client import halt_on_interrupt, wait_for_machine
        from pkm_controller.cli.api.program import pause_for_user, run_program, start_pose

        try:
            client.follow(("state",))  # the machine is discovered by now: its state follows in ms
            wait_for_machine(client)
            start = start_pose(client)
            if all(abs(a - b) <= SAME_START_TOLERANCE for a, b in zip(start, guess, strict=True)):
                program, refusal = first, first_refusal
            else:
                program = read_part_program(args.file, start, options)
                if program.error is not None:
                    raise program.error
                refusal = program_check.check_path(program.steps, geometry, watchdog)
            steps = list(program.steps)
            if refusal is not None:
                print(f"line {refusal.step.line} ({refusal.step.text.strip()}): refused before motion: "
                      f"{refusal.message}")
                return 1
            for word in program.ignored:
                print(f"accepted without effect: {word.word}: {word.reason} "
                      f"(first on line {word.first_line}, {word.count}x)")
            for note in program.notes:
                print(f"note: {note}")
            with halt_on_interrupt(client, "run"):
                code, verdict = run_program(client, steps, args.timeout, pause=pause_for_user(args.no_pause))
            print(verdict)
            return code
        finally:
            client.close()
