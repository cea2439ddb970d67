"""Exceptions of pkm_controller, raised only on invalid configuration or unusable input.

Expected outcomes of normal operation (an unreachable pose, a singular configuration, a refused
setpoint) are not exceptions: they come back as a result with a status enum and a reason.
The CLI maps each class below to an exit code in one place (cli/main.py).
"""

from __future__ import annotations


class PkmError(Exception):
    """Base of all pkm errors."""


class ConfigError(PkmError):
    """Invalid configuration: a machine file, a parameter, a threshold."""


class MachineFileError(ConfigError):
    """A machine file that cannot be used; names the file, the field and the bad value."""

    def __init__(self, source: str, field: str, value: object, problem: str) -> None:
        self.source = source
        self.field = field
        self.value = value
        self.problem = problem
        super().__init__(f"{source}: field '{field}' = {value!r}: {problem}")


class InputError(PkmError):
    """Unusable user input: a part program line, a command-line value, a topic name."""


class PartProgramError(InputError):
    """A part program (CSV or G-code) with a bad line; names the file and the line number."""

    def __init__(self, source: str, line: int, problem: str) -> None:
        self.source = source
        self.line = line
        self.problem = problem
        super().__init__(f"{source}:{line}: {problem}")


class BagError(PkmError):
    """A bag that cannot be read, written or repaired."""


class RosEnvironmentError(PkmError):
    """The ROS environment is missing or broken (no rclpy, no pkm_interfaces build)."""


class MachineUpError(PkmError):
    """A machine (a node of a role about to be started) is already up on this DDS domain."""


class CommandTimeout(PkmError):
    """A command that waited for the machine longer than its timeout."""


class Interrupted(PkmError):
    """The CLI got SIGINT (Ctrl-C) or SIGTERM; the message says what it did about it."""
