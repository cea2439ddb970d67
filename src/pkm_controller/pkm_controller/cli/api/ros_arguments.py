"""Command-line values turned into `--ros-args -p` parameter values (record, replay)."""

from __future__ import annotations

from pkm_controller import errors


def ros_string_list(values: list[str]) -> str:
    """A ROS parameter string array literal (YAML flow, single-quoted): ['a','b:=c']. InputError
    for a value with a quote in it (a topic name never has one)."""
    for value in values:
        if "'" in value:
            raise errors.InputError(f"{value!r}: a topic name cannot contain a quote")
    return "[" + ",".join(f"'{v}'" for v in values) + "]"
