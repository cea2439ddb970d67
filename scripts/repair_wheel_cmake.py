"""Repair the exported CMake files of the ROS 2 Jazzy wheels.

The wheels were built under /opt/python/cp311-cp311 and their exported targets name that
interpreter's include directory and numpy's include directory there. rosidl_generate_interfaces
fails on those paths, so they are rewritten to this interpreter's and this numpy's. Files that no
longer name the builder's paths are left alone, so a second run changes nothing.
"""

from __future__ import annotations

import argparse
import sys
import sysconfig
from pathlib import Path

BUILDER_PREFIX = "/opt/python/cp311-cp311"
BUILDER_PYTHON_INCLUDE = f"{BUILDER_PREFIX}/include/python3.11"
BUILDER_NUMPY_INCLUDE = f"{BUILDER_PREFIX}/lib/python3.11/site-packages/numpy/_core/include"


def repair(prefix: Path) -> int:
    """Rewrite every *.cmake under prefix/share naming the builder's paths; return the count."""
    import numpy

    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    changed = 0
    for path in (prefix / "share").rglob("*.cmake"):
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
        if BUILDER_PREFIX not in text:
            continue
        new = text.replace(BUILDER_NUMPY_INCLUDE, numpy_include).replace(
            BUILDER_PYTHON_INCLUDE, python_include
        )
        if new != text:
            path.write_text(new, encoding="utf-8", errors="surrogateescape")
            changed += 1
    return changed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("prefix", type=Path, help="the virtual environment (a ROS prefix)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()
    changed = repair(args.prefix)
    if changed or not args.quiet:
        print(f"bootstrap: repaired builder paths in {changed} CMake file(s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
