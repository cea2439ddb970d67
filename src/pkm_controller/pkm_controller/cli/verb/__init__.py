"""The verbs of `./pkm`: one small class per verb, one module per verb (as ros2cli's ros2topic),
named after it (`up.py`, `bag_info.py` for "bag info"); what several verbs share is in `cli/api/`.

A module in this package defines a subclass of `Verb`; `discover_verbs` imports every module and
instantiates every subclass that has a `name`. A two-word name ("design workspace") makes a verb
of a group. Modules import only light things at the top; heavy imports (rclpy, numpy, matplotlib,
and the `cli/api/` modules that import them) go inside `main`, so that `./pkm --help` stays fast
and works without ROS.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil


class Verb:
    """One command of the CLI."""

    name: str = ""
    help: str = ""
    description: str = ""
    group_help: str = ""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """Add this verb's arguments to its subparser."""

    def main(self, args: argparse.Namespace) -> int:
        """Run the verb; return the exit code (0: ok, 1: the outcome is not ok)."""
        raise NotImplementedError


def _all_subclasses(cls: type[Verb]) -> list[type[Verb]]:
    found: list[type[Verb]] = []
    for sub in cls.__subclasses__():
        found.append(sub)
        found.extend(_all_subclasses(sub))
    return found


def discover_verbs() -> list[Verb]:
    """Import every module of this package and return one instance of each named verb."""
    for module in pkgutil.iter_modules(__path__):
        importlib.import_module(f"{__name__}.{module.name}")
    return [cls() for cls in _all_subclasses(Verb) if cls.name]
