"""What `./pkm ik` and `./pkm fk` share: the options, the number check, and the report of one pose
(pose, joints, status, reason and every margin, as a table or one JSON object).

Metres and radians (`--deg`: beta in degrees on input and in the text output; the JSON always
carries radians, like every other interface of the machine).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from pkm_controller import errors


def parse_number(text: str, name: str) -> float:
    """A number given on the command line; InputError naming the argument when it is not one."""
    try:
        return float(text)
    except ValueError:
        raise errors.InputError(f"{name} = {text!r} is not a number") from None


def _json_number(value: float | None) -> float | None:
    # JSON has no NaN or infinity: a missing or infinite value is null (lambda_2 = inf exactly at
    # a parallel singularity; the status says so).
    return value if value is not None and math.isfinite(value) else None


def add_pose_report_options(parser: argparse.ArgumentParser) -> None:
    """--machine, --json and --deg, as ik and fk take them."""
    parser.add_argument("--machine", metavar="FILE", default=None,
                        help="machine file (YAML); default: the package's config/machine.yaml")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (metres, radians) instead of a table")
    parser.add_argument("--deg", action="store_true",
                        help="beta in degrees (input and text output; JSON stays in radians)")


def print_kinematics_report(geometry: Any, pose: tuple[float, float, float] | None,
                            joints: tuple[float, float, float] | None, status: Any, reason: str, margins: Any,
                            args: argparse.Namespace) -> int:
    """Print the result of ik or fk (pose m, m, rad; joints m; status, reason; every margin with
    its unit, bound and whether it is inside) as a table, or as one JSON object with --json.
    Returns 0 when the status is ok, else 1."""
    from pkm_controller.kinematics import MARGIN_INFO, MARGIN_NAMES, margin_bounds
    from pkm_controller.machine import machine_parameters

    values: dict[str, float | None] = {name: None for name in MARGIN_NAMES}
    if margins is not None:
        values.update(margins.as_dict())
    if args.json:
        keys_pose = ("x", "y", "beta")
        keys_joints = ("rho1", "rho2", "rho3")
        out: dict[str, Any] = {}
        for keys, triple in ((keys_pose, pose), (keys_joints, joints)):
            for i, key in enumerate(keys):
                out[key] = _json_number(triple[i]) if triple is not None else None
        out["status"] = status.value
        out["reason"] = reason
        out.update({name: _json_number(value) for name, value in values.items()})
        out["machine"] = machine_parameters(geometry)
        print(json.dumps(out, allow_nan=False))
        return 0 if status.value == "ok" else 1

    def fmt(value: float | None, digits: int = 9) -> str:
        return "-" if value is None else f"{value:.{digits}g}"

    g = geometry
    print(f"machine  {g.name}: L = {g.L:g} m, L1 = {g.L1:g} m, L2 = {g.L2:g} m, "
          f"psi = {g.psi:.6g} rad, C = ({g.center[0]:g}, {g.center[1]:g}) m")
    if pose is None:
        print("pose     -")
    else:
        beta_text = (f"{math.degrees(pose[2]):.9g} deg" if args.deg else f"{pose[2]:.12g} rad")
        print(f"pose     x = {pose[0]:.12g} m   y = {pose[1]:.12g} m   beta = {beta_text}")
    if joints is None:
        print("joints   -")
    else:
        print("joints   " + "   ".join(f"rho{i + 1} = {v:.12g} m" for i, v in enumerate(joints)))
    print(f"status   {status.value}")
    print(f"reason   {reason}")
    rows = [("margin", "value", "unit", "ok", "limit", "description")]
    for info in MARGIN_INFO:
        value = values[info.name]
        lower, upper = margin_bounds(info.name, g.thresholds)
        measured = abs(value) if (value is not None and info.name == "det_a") else value
        inside = "-" if measured is None else ("yes" if lower <= measured <= upper else "NO")
        if info.name in ("lambda_1", "lambda_2"):
            limit = f"in [{lower:.4g}, {upper:.4g}]"
        elif info.name == "det_a":
            limit = f"|value| > {lower:.3g}"
        else:
            limit = f"> {lower:.3g}"
        rows.append((info.name, fmt(value), info.unit, inside, limit, info.description))
    widths = [max(len(row[k]) for row in rows) for k in range(5)]
    for row in rows:
        print("  " + "  ".join(cell.ljust(widths[k]) for k, cell in enumerate(row[:5])) + "  " + row[5])
    return 0 if status.value == "ok" else 1


def load_geometry(args: argparse.Namespace) -> Any:
    """The Geometry of --machine (the package's machine file by default)."""
    from pkm_controller.machine import load_machine

    return load_machine(args.machine)
