"""ROS 2 launch file of the pkm machine, for a full ROS 2 Jazzy install (`ros2 launch
pkm_controller pkm.launch.py`): the nodes `./pkm up` starts, with the same executables, node names,
parameter files and overrides, taken from the launcher's own table (pkm_controller.launcher.
launch_plan), so that the two cannot drift apart.

Arguments: machine_file (default: the package's config/machine.yaml), record (true: also start the
recorder), run_name (name of the bag). The nodes get the DDS transport `./pkm up` gives them (UDP
only: pkm_controller.dds_transport) from the variables the launch was started with. What only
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
    # The machine's processes on UDP only, as `./pkm up` runs them (pkm_controller.dds_transport).
    transport = dds_transport.machine_transport(os.environ, Path(config_dir))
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
        OpaqueFunction(function=_nodes),
    ])
