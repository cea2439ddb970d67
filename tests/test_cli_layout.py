"""The layout of the CLI (issue 12): one verb per module of cli/verb/, every verb registered, and
`./pkm --help` built without numpy, rclpy or any other heavy import (the verbs import those, and
the cli/api/ modules that need them, inside main)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import subprocess
import sys

from pkm_controller.cli import verb as verb_package
from pkm_controller.cli.verb import Verb, discover_verbs

VERBS = {"up", "move", "run", "halt", "resume", "enable", "reset", "watch", "view", "demo", "ik", "fk",
         "record", "replay", "bag info", "bag plot", "bag repair", "design workspace", "design leg",
         "design export", "design plot", "shm clean"}


def test_every_verb_is_registered_once() -> None:
    names = [verb.name for verb in discover_verbs()]
    assert sorted(names) == sorted(VERBS)


def test_each_verb_module_defines_one_verb_named_after_it() -> None:
    for module_info in pkgutil.iter_modules(verb_package.__path__):
        module = importlib.import_module(f"{verb_package.__name__}.{module_info.name}")
        defined = [cls for _, cls in inspect.getmembers(module, inspect.isclass)
                   if issubclass(cls, Verb) and cls is not Verb and cls.__module__ == module.__name__]
        assert [cls.name.replace(" ", "_") for cls in defined] == [module_info.name], module.__name__


def test_the_parser_is_built_without_heavy_imports() -> None:
    code = ("import sys\nfrom pkm_controller.cli.main import build_parser\n"
            "from pkm_controller.cli.verb import discover_verbs\n"
            "build_parser(discover_verbs())\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'numpy', 'rclpy', 'rich', 'yaml', "
            "'matplotlib', 'pkm_interfaces'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
