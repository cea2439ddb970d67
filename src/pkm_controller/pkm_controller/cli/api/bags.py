"""What the `./pkm bag ...` verbs share: their group's help and the check of the bag argument."""

from __future__ import annotations

from pathlib import Path

from pkm_controller import errors

BAG_GROUP_HELP = "inspect, plot and repair recorded MCAP bags"
"""The help of `./pkm bag` (each verb of the group carries it; the first one seen is used)."""


def existing_bag(text: str) -> Path:
    """The path of a bag given on the command line; InputError when no such file exists."""
    path = Path(text)
    if not path.is_file():
        raise errors.InputError(f"no such bag file: {text}")
    return path
