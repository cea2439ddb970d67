"""Helpers of the `./pkm` verbs, as ros2cli keeps them in each package's `api/`: what more than
one verb uses, or what a test or a benchmark calls without a parser. No verb is defined here.

- arguments.py:  argparse types (standard library only: imported when the parser is built).
- exit_codes.py: the exit codes of `./pkm` (cli/main.py maps errors to them).
- client.py:     connect to the running machine, wait for it, report a move or a service call.
- program.py:    stream a part program (G61 setpoints, G64 runs as trajectories, dwells, pauses)
                 and the controller limits a dry run estimates with.
- watch_tables.py: the live tables and the aggregated diagnostics tree of `./pkm watch`.
- kinematics_report.py: the options and the report of one pose (ik, fk).
- design.py:     the design group's help, argparse types, lambda band options, progress bar.
- bags.py:       the bag group's help and the bag argument check (bag info, plot, repair).
- ros_arguments.py: command-line lists as ROS parameter values (record, replay).

Modules other than arguments.py and exit_codes.py may import numpy, rich or rclpy at their top: a
verb imports them inside `main`, so that `./pkm --help` stays fast and works without ROS.
"""
