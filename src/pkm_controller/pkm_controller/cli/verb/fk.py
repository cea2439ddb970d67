"""`./pkm fk RHO1 RHO2 RHO3`: direct kinematics of one joint vector, with every margin."""

from __future__ import annotations

import argparse

from pkm_controller.cli.api.kinematics_report import (
    add_pose_report_options,
    load_geometry,
    parse_number,
    print_kinematics_report,
)
from pkm_controller.cli.verb import Verb


class FkVerb(Verb):
    name = "fk"
    help = "direct kinematics of one joint vector (m) with every margin"
    description = ("Pose (x, y, beta) of the joints (RHO1, RHO2, RHO3) in metres, with status, "
                   "reason and every singularity margin. Exit 1 when not ok.")

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        for i in (1, 2, 3):
            parser.add_argument(f"rho{i}", metavar=f"RHO{i}", help=f"position of actuator {i}, m")
        add_pose_report_options(parser)

    def main(self, args: argparse.Namespace) -> int:
        from pkm_controller.kinematics import direct_kinematics

        joints = (parse_number(args.rho1, "RHO1"), parse_number(args.rho2, "RHO2"),
                  parse_number(args.rho3, "RHO3"))
        geometry = load_geometry(args)
        result = direct_kinematics(geometry, *joints)
        return print_kinematics_report(geometry, result.pose, joints, result.status, result.reason,
                                       result.margins, args)
