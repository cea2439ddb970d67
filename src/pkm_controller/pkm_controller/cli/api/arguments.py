"""argparse types shared by the verbs (standard library only: the parser is built for `--help`)."""

from __future__ import annotations

import argparse

MAX_CONTROL_RATE_HZ = 5000.0
"""Highest control rate `--rate` accepts, Hz (the lowest is 1 Hz)."""


def any_float(value: str) -> float:
    """A float, NaN and inf included: a setpoint's NaN must reach the controller, which refuses it
    with its own status (the point of the refusal tests), not be refused by the parser."""
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None


def control_rate_hz(value: str) -> float:
    """A control rate from the command line: a finite number of Hz in [1, MAX_CONTROL_RATE_HZ]."""
    rate = any_float(value)
    if not 1.0 <= rate <= MAX_CONTROL_RATE_HZ:
        raise argparse.ArgumentTypeError(
            f"{value} Hz: the control rate must be within [1, {MAX_CONTROL_RATE_HZ:g}] Hz")
    return rate
