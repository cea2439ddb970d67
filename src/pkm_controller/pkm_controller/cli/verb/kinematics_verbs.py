"""`./pkm ik X Y BETA` and `./pkm fk RHO1 RHO2 RHO3`: kinematics of one pose, with every margin.

Metres and radians (`--deg`: beta in degrees on input and in the text output; the JSON always
carries radians, like every other interface of the machine).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from pkm_controller import errors
from pkm_controller.cli.verb import Verb


def _number(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise errors.InputError(f"{name} = {text!r} is not a number") from None


def _json_number(value: float | None) -> float | None:
    # JSON has no NaN or infinity: a missing or infinite value is null (lambda_2 = inf exactly at
    # a parallel singularity; the status says so).
    return value if value is not None and math.isfinite(value) else None


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--machine", metavar="FILE", default=None,
                        help="machine file (YAML); default: the package's config/machine.yaml")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (metres, radians) instead of a table")
    parser.add_argument("--deg", action="store_true",
                        help="beta in degrees (input and text output; JSON stays in radians)")


def _report(geometry: Any, pose: tuple[float, float, float] | None,
            joints: tuple[float, float, float] | None, status: Any, reason: str, margins: Any,
            args: argparse.Namespace) -> int:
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


def _geometry(args: argparse.Namespace) -> Any:
    from pkm_controller.machine import load_machine

    return load_machine(args.machine)


class IkVerb(Verb):
    name = "ik"
    help = "inverse kinematics of one pose (x, y in m, beta in rad) with every margin"
    description = ("Joints (rho1, rho2, rho3) of the pose (X, Y, BETA) in metres and radians, "
                   "with status, reason and every singularity margin. Exit 1 when not ok.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("x", metavar="X", help="x of the tool centre point, m")
        parser.add_argument("y", metavar="Y", help="y of the tool centre point, m")
        parser.add_argument("beta", metavar="BETA", help="tool rotation about j, rad (--deg: deg)")
        _add_common(parser)

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.kinematics import inverse_kinematics

        x = _number(args.x, "X")
        y = _number(args.y, "Y")
        beta = _number(args.beta, "BETA")
        if args.deg:
            beta = math.radians(beta)
        geometry = _geometry(args)
        result = inverse_kinematics(geometry, x, y, beta)
        return _report(geometry, (x, y, beta), result.joints, result.status, result.reason,
                       result.margins, args)


class FkVerb(Verb):
    name = "fk"
    help = "direct kinematics of one joint vector (m) with every margin"
    description = ("Pose (x, y, beta) of the joints (RHO1, RHO2, RHO3) in metres, with status, "
                   "reason and every singularity margin. Exit 1 when not ok.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        for i in (1, 2, 3):
            parser.add_argument(f"rho{i}", metavar=f"RHO{i}", help=f"position of actuator {i}, m")
        _add_common(parser)

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.kinematics import direct_kinematics

        joints = (_number(args.rho1, "RHO1"), _number(args.rho2, "RHO2"), _number(args.rho3, "RHO3"))
        geometry = _geometry(args)
        result = direct_kinematics(geometry, *joints)
        return _report(geometry, result.pose, joints, result.status, result.reason,
                       result.margins, args)
