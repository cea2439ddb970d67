"""ROS 2 launch file of the pkm machine, for a full ROS 2 Jazzy install (`ros2 launch
pkm_controller pkm.launch.py`): the nodes `./pkm up` starts, with the same executables, node names,
parameter files and overrides, taken from the launcher's own table (pkm_controller.launcher.
launch_plan), so that the two cannot drift apart.

Arguments: machine_file (default: the package's config/machine.yaml), record (true: also start the
recorder), run_name (name of the bag), udp_only (true: the nodes on UDP only, as `./pkm up
--udp-only`: pkm_controller.dds_transport). What only
`./pkm up` does: the refusal of a second machine on the domain and the supervision of silent
nodes (README "Safety and security").
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

from launch import LaunchDescription
from pkm_controller import dds_transport
from pkm_controller.launcher import LaunchOptions, launch_plan


def _nodes(context, *_args, **_kwargs):
    config_dir = os.path.join(get_package_share_directory("pkm_controller"), "config")
    # udp_only:=true: the machine's processes on UDP only, as `./pkm up --udp-only` runs them.
    transport = dds_transport.machine_transport(os.environ, Path(config_dir),
                                                context.launch_configurations["udp_only"].lower() == "true")
    options = LaunchOptions(machine_file=context.launch_configurations["machine_file"],
                            record=context.launch_configurations["record"].lower() == "true",
                            run_name=context.launch_configurations["run_name"])
    actions = []
    for entry in launch_plan(options):
        overrides = {}
        for override in entry.overrides:
            name, _, value = override.partition(":=")
            overrides[name] = yaml.safe_load(value) if value else ""
        if entry.role == "aggregator":  # it reads its analyzers itself; name the installed file
            overrides.setdefault("config_file", os.path.join(config_dir, "aggregator.yaml"))
        actions.append(Node(
            package="pkm_controller", executable=entry.executable, name=entry.node_name,
            parameters=[*(os.path.join(config_dir, f) for f in entry.params_files), overrides],
            output="screen", emulate_tty=True, additional_env=transport.environment))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("machine_file", default_value="", description="machine YAML file"),
        DeclareLaunchArgument("record", default_value="true", description="start the recorder"),
        DeclareLaunchArgument("run_name", default_value="run", description="name of the recorded bag"),
        DeclareLaunchArgument("udp_only", default_value="false",
                              description="the nodes on UDP only, without Fast DDS shared memory"),
        OpaqueFunction(function=_nodes),
    ])
