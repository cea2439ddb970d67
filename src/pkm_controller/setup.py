"""ament_python build of pkm_controller (colcon builds it into ros_ws/install)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pkm_controller"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/foxglove", glob("config/foxglove/*.json")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pkm developers",
    maintainer_email="dev@pkm.example.com",
    description="Control stack of the pkm parallel-kinematics machine tool.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "pkm = pkm_controller.cli.main:program_main",
            "controller = pkm_controller.nodes.controller_node:main",
            "watchdog = pkm_controller.nodes.watchdog_node:main",
            "plant = pkm_controller.nodes.plant_node:main",
            "recorder = pkm_controller.nodes.recorder_node:main",
            "aggregator = pkm_controller.nodes.aggregator_node:main",
            "scene = pkm_controller.nodes.scene_node:main",
        ],
    },
)
