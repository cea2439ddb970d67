"""`./pkm ik X Y BETA`: inverse kinematics of one pose, with status, reason and every margin."""

from __future__ import annotations

import argparse
import math

from pkm_controller.cli.api.kinematics_report import (
    add_pose_report_options,
    load_geometry,
    parse_number,
    print_kinematics_report,
)
from pkm_controller.cli.verb import Verb


class IkVerb(Verb):
    name = "ik"
    help = "inverse kinematics of one pose (x, y in m, beta in rad) with every margin"
    description = ("Joints (rho1, rho2, rho3) of the pose (X, Y, BETA) in metres and radians, "
                   "with status, reason and every singularity margin. Exit 1 when not ok.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("x", metavar="X", help="x of the tool centre point, m")
        parser.add_argument("y", metavar="Y", help="y of the tool centre point, m")
        parser.add_argument("beta", metavar="BETA", help="tool rotation about j, rad (--deg: deg)")
        add_pose_report_options(parser)

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.kinematics import inverse_kinematics

        x = parse_number(args.x, "X")
        y = parse_number(args.y, "Y")
        beta = parse_number(args.beta, "BETA")
        if args.deg:
            beta = math.radians(beta)
        geometry = load_geometry(args)
        result = inverse_kinematics(geometry, x, y, beta)
        return print_kinematics_report(geometry, (x, y, beta), result.joints, result.status,
                                       result.reason, result.margins, args)
