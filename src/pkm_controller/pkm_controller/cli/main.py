"""Entry point of `./pkm`.

Builds the argument parser from the verbs found in `cli/verb/` (one small class per verb, one
verb per module, as in ros2cli; their shared helpers are in `cli/api/`) and maps errors to the
exit codes of `cli/api/exit_codes.py`, in one place.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from types import FrameType

from pkm_controller import errors
from pkm_controller.cli.api.exit_codes import (
    EXIT_BAG,
    EXIT_CONFIG,
    EXIT_INPUT,
    EXIT_INTERRUPTED,
    EXIT_MACHINE_UP,
    EXIT_NOT_OK,
    EXIT_OK,
    EXIT_ROS,
    EXIT_TIMEOUT,
    EXIT_USAGE,
)
from pkm_controller.cli.verb import Verb, discover_verbs

_ERROR_EXIT_CODES: list[tuple[type[BaseException], int]] = [
    (errors.ConfigError, EXIT_CONFIG),
    (errors.InputError, EXIT_INPUT),
    (errors.BagError, EXIT_BAG),
    (errors.RosEnvironmentError, EXIT_ROS),
    (errors.CommandTimeout, EXIT_TIMEOUT),
    (errors.MachineUpError, EXIT_MACHINE_UP),
    (errors.Interrupted, EXIT_INTERRUPTED),
    (errors.PkmError, EXIT_NOT_OK),
]


def exit_code_for(error: BaseException) -> int:
    """The exit code of an error raised by a verb."""
    for error_type, code in _ERROR_EXIT_CODES:
        if isinstance(error, error_type):
            return code
    return EXIT_NOT_OK


def build_parser(verbs: Sequence[Verb]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pkm",
        description="Control stack of the pkm parallel-kinematics machine tool "
        "(metres and radians everywhere).",
    )
    top = parser.add_subparsers(dest="verb", metavar="VERB")
    groups: dict[str, argparse._SubParsersAction[argparse.ArgumentParser]] = {}
    group_parsers: dict[str, argparse.ArgumentParser] = {}
    for verb in sorted(verbs, key=lambda v: v.name):
        words = verb.name.split()
        if len(words) == 1:
            sub = top.add_parser(words[0], help=verb.help, description=verb.description or verb.help)
        else:
            group, name = words
            if group not in groups:
                group_parser = top.add_parser(group, help=verb.group_help or f"{group} commands")
                group_parsers[group] = group_parser
                groups[group] = group_parser.add_subparsers(dest="subverb", metavar="SUBVERB")
            sub = groups[group].add_parser(name, help=verb.help, description=verb.description or verb.help)
        verb.add_arguments(sub)
        sub.set_defaults(_verb=verb)
    for group_parser in group_parsers.values():
        group_parser.set_defaults(_group_parser=group_parser)
    return parser


def ignore_stop_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on. After the first one the process is already on its
    way out (closing its client, halting the machine, printing why); a second one would cut
    that short. It comes: Ctrl-C reaches every process of the group, and timeout(1) sends the
    child its own copy as well as the one it forwards (seen in CI: an exit by SIGINT, -2, or an
    abort, -6, when it landed while the client's spin thread was being joined)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def _interrupt_once(signum: int, frame: FrameType | None) -> None:
    """The SIGINT handler of the program: Python's KeyboardInterrupt, once."""
    ignore_stop_signals()
    raise KeyboardInterrupt


def program_main() -> int:
    """`./pkm` as a program (the console script and `python -m`): main() with a Ctrl-C that
    raises KeyboardInterrupt once. Not set when SIGINT was ignored at start (a background job
    of a shell script), nor when main() is called inside another program (the tests)."""
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupt_once)
    return main()


def main(argv: Sequence[str] | None = None) -> int:
    verbs = discover_verbs()
    parser = build_parser(verbs)
    args = parser.parse_args(argv)
    verb: Verb | None = getattr(args, "_verb", None)
    if verb is None:
        group_parser = getattr(args, "_group_parser", None)
        (group_parser or parser).print_help()
        return EXIT_USAGE
    try:
        return int(verb.main(args))
    except KeyboardInterrupt:
        ignore_stop_signals()  # a second one must not cut the message short
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except errors.Interrupted as error:
        print(f"pkm {verb.name}: {error}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except errors.PkmError as error:
        print(f"pkm {verb.name}: error: {error}", file=sys.stderr)
        return exit_code_for(error)
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(program_main())
