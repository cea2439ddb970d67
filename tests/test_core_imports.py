"""The pure core imports only numpy and the standard library (never rclpy, yaml, matplotlib).

Each check runs in a fresh interpreter so that modules imported by other tests do not hide an
import, and compares the modules loaded by the import against the standard library's list.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

CORE_MODULES = ["pkm_controller.kinematics", "pkm_controller.design", "pkm_controller.trajectory",
                "pkm_controller.safety", "pkm_controller.plant_model", "pkm_controller.part_program",
                "pkm_controller.program_check",
                "pkm_controller.controller_core", "pkm_controller.plant_core", "pkm_controller.watchdog_core",
                "pkm_controller.cdr",
                "pkm_controller.diagnostic_analyzers", "pkm_controller.scene", "pkm_controller.fastdds_shm"]

_PROBE = r"""
import importlib, json, sys
before = set(sys.modules)
try:
    importlib.import_module(sys.argv[1])
except ModuleNotFoundError as error:
    if error.name == sys.argv[1]:
        print(json.dumps({"missing": True})); raise SystemExit(0)
    raise
new = sorted(set(sys.modules) - before)
print(json.dumps({"missing": False, "new": new}))
"""


def imported_by(module: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _PROBE, module], check=True, capture_output=True,
                         text=True, timeout=60)
    return json.loads(out.stdout)


def foreign_top_levels(new_modules: list[str]) -> set[str]:
    allowed = set(sys.stdlib_module_names) | {"numpy", "pkm_controller"}
    tops = {name.split(".")[0] for name in new_modules}
    # Private helpers of the standard library and numpy's own compiled parts start with "_".
    return {top for top in tops if top not in allowed and not top.startswith("_")}


@pytest.mark.parametrize("module", CORE_MODULES)
def test_core_module_imports_only_numpy_and_stdlib(module):
    found = imported_by(module)
    assert not found["missing"], f"{module} does not exist"
    new = found["new"]
    assert "rclpy" not in {name.split(".")[0] for name in new}
    assert foreign_top_levels(new) == set(), f"{module} imports {foreign_top_levels(new)}"
    # Inside the package, the core depends only on the core (and the exception classes).
    own = {name for name in new if name.startswith("pkm_controller.")}
    allowed_own = {*CORE_MODULES, "pkm_controller.errors"}
    assert own <= allowed_own, f"{module} imports {own - allowed_own}"


def test_probe_detects_a_foreign_import():
    # The check itself can fail: the machine-file loader imports yaml, which is not allowed in
    # the core.
    found = imported_by("pkm_controller.machine")
    assert "yaml" in foreign_top_levels(found["new"])
