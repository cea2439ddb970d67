"""What the `./pkm design ...` verbs share: the group's help, the argparse types, the lambda band
options and their Thresholds, and a progress bar for the long maps.

Lengths in m; angles in degrees on the command line and in the output (the machine file and the
core keep radians). The computations live in `pkm_controller.design` (numpy only).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from pkm_controller import errors

DESIGN_GROUP_HELP = "the paper's design method: useful workspace, leg lengths, machine file, plots"
"""The help of `./pkm design` (each verb of the group carries it)."""


def positive_number(text: str) -> float:
    """argparse type: a finite number > 0 (a length in m, a bound of lambda, a threshold)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def square_choice(text: str) -> str | float:
    """argparse type of --square: "a" or "b" (the optimal squares of `design workspace`), or a side
    in m (a finite number > 0)."""
    if text in ("a", "b"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: use a, b or a side in m") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r}: a side must be a finite number > 0 (m)")
    return value


def thresholds_from_args(args: argparse.Namespace) -> Any:
    """The kinematics.Thresholds of --lambda-min, --lambda-max and --threshold (leg 3, default
    0.2); InputError when they do not make a band."""
    from pkm_controller.kinematics import Thresholds

    try:
        return Thresholds(lambda_min=args.lambda_min, lambda_max=args.lambda_max,
                          leg3_min=getattr(args, "threshold", 0.2))
    except errors.ConfigError as error:
        raise errors.InputError(str(error)) from None


def add_leg_options(parser: argparse.ArgumentParser, *, any_side: bool = True) -> None:
    """--l1, --l2 (m), --square and --threshold of leg 3, as the leg, plot and export verbs take
    them (one default each: the paper's machine, L1 = 1 m, L2 = 1.8 m, square b, T = 0.2).
    any_side: --square also takes a side in m (export takes only the optimal squares)."""
    parser.add_argument("--l1", type=positive_number, default=1.0, metavar="M",
                        help="L1 = |B3 P| (m, default 1)")
    parser.add_argument("--l2", type=positive_number, default=1.8, metavar="M",
                        help="L2 = |A3 B3| (m, default 1.8)")
    if any_side:
        parser.add_argument("--square", type=square_choice, default="b", metavar="{a,b,SIDE}",
                            help="the square: a or b (the optimum of `design workspace`) or a side in "
                                 "m (default b)")
    else:
        parser.add_argument("--square", choices=("a", "b"), default="b",
                            help="the optimal square of `design workspace` (default b)")
    parser.add_argument("--threshold", type=positive_number, default=0.2, metavar="T",
                        help="lower bound of m_a and m_b (default 0.2 = sin 11.5 deg)")


def add_band_options(parser: argparse.ArgumentParser) -> None:
    """--L (m), --lambda-min and --lambda-max, as every design verb takes them."""
    parser.add_argument("--L", type=positive_number, default=1.0, metavar="M",
                        help="length of the two parallelogram legs (m, default 1)")
    parser.add_argument("--lambda-min", type=positive_number, default=1.0 / 3.0, metavar="V",
                        help="lower bound of the velocity amplification factors (default 1/3)")
    parser.add_argument("--lambda-max", type=positive_number, default=3.0, metavar="V",
                        help="upper bound of the velocity amplification factors (default 3)")


class ProgressBar:
    """A progress bar on stderr (rich when it is a terminal, else a line per 10 %)."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.bar: Any = None
        self.task: Any = None
        self.last_decile = -1

    def __enter__(self) -> ProgressBar:
        if sys.stderr.isatty():
            from rich.progress import BarColumn, Progress, TimeRemainingColumn

            self.bar = Progress("[progress.description]{task.description}", BarColumn(),
                                "{task.completed}/{task.total}", TimeRemainingColumn(),
                                transient=True)
            self.bar.__enter__()
        return self

    def __call__(self, done: int, total: int) -> None:
        if self.bar is not None:
            if self.task is None:
                self.task = self.bar.add_task(self.label, total=total)
            self.bar.update(self.task, completed=done)
            return
        decile = (10 * done) // total
        if decile != self.last_decile:
            self.last_decile = decile
            print(f"{self.label}: {done}/{total}", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
