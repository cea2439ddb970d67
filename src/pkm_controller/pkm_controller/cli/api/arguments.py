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


def tcp_port(value: str) -> int:
    """A TCP port from the command line: an integer in [0, 65535] (0 = any free port)."""
    try:
        port = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {value!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port}: a TCP port is within [0, 65535]")
    return port


def add_foxglove_arguments(parser: argparse.ArgumentParser, flag_prefix: str = "--") -> None:
    """--host/--port of the live view (`./pkm view`), or --foxglove-host/--foxglove-port (`./pkm up`);
    None when not given: the viewer's parameters (parameters.VIEWER) then apply."""
    parser.add_argument(f"{flag_prefix}host", dest="foxglove_host", default=None, metavar="ADDRESS",
                        help="address the Foxglove WebSocket server binds to (default 127.0.0.1, this "
                             "host only: anyone who connects can halt, reset and enable the machine)")
    parser.add_argument(f"{flag_prefix}port", dest="foxglove_port", type=tcp_port, default=None,
                        metavar="PORT",
                        help="its TCP port (default 8765, Foxglove's; 0 = any free port)")
