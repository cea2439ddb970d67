"""launch/pkm.launch.py (issue 10) starts what `./pkm up` starts: the same executables (console
scripts of setup.py for the modules the launcher runs), node names, parameter files and overrides.

`launch` and `launch_ros` are not in the PyPI wheels, so the launch file cannot run here: its
generate_launch_description() runs against stand-ins that record what it asks for (the only
stand-ins; the launcher side is the real Launcher, its argv recorded at the spawn)."""

from __future__ import annotations

import ast
import importlib.util
import sys
import types
from pathlib import Path

import pytest

from conftest import REPO_ROOT

PACKAGE = REPO_ROOT / "src" / "pkm_controller"
LAUNCH_FILE = PACKAGE / "launch" / "pkm.launch.py"


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _load_launch_file(monkeypatch) -> types.ModuleType:
    launch = types.ModuleType("launch")
    launch.LaunchDescription = type("LaunchDescription", (_Recorded,), {})
    actions = types.ModuleType("launch.actions")
    actions.DeclareLaunchArgument = type("DeclareLaunchArgument", (_Recorded,), {})
    actions.OpaqueFunction = type("OpaqueFunction", (_Recorded,), {})
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = type("Node", (_Recorded,), {})
    for name, module in (("launch", launch), ("launch.actions", actions), ("launch_ros", launch_ros),
                         ("launch_ros.actions", ros_actions)):
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("pkm_launch_file", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _launched_nodes(monkeypatch, **arguments: str) -> list[_Recorded]:
    description = _load_launch_file(monkeypatch).generate_launch_description()
    entities = description.args[0]
    defaults = {e.args[0]: e.kwargs["default_value"] for e in entities
                if type(e).__name__ == "DeclareLaunchArgument"}
    context = types.SimpleNamespace(launch_configurations={**defaults, **arguments})
    (opaque,) = [e for e in entities if type(e).__name__ == "OpaqueFunction"]
    return opaque.kwargs["function"](context)


def _console_scripts() -> dict[str, str]:
    tree = ast.parse((PACKAGE / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict) and any(isinstance(k, ast.Constant) and k.value == "console_scripts"
                                              for k in node.keys):
            (entries,) = [v for k, v in zip(node.keys, node.values, strict=True)
                          if k.value == "console_scripts"]
            pairs = [ast.literal_eval(e).split("=") for e in entries.elts]
            return {name.strip(): target.strip() for name, target in pairs}
    raise AssertionError("no console_scripts in setup.py")


def _up_argv(record: bool = True) -> dict[str, list[str]]:
    from pkm_controller.launcher import Launcher, LaunchOptions

    class Recording(Launcher):
        def _spawn(self, name, argv, nodes):
            self.argv_of = {**getattr(self, "argv_of", {}), name: argv}

    launcher = Recording(LaunchOptions(record=record))
    launcher.start()
    return launcher.argv_of


def _values_after(argv: list[str], flag: str) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv) if a == flag]


@pytest.mark.parametrize("record", ["true", "false"])
def test_the_launch_file_starts_what_pkm_up_starts(monkeypatch, record):
    from pkm_controller.launcher import NODE_EXECUTABLES

    launched = {n.kwargs["name"]: n.kwargs for n in _launched_nodes(monkeypatch, record=record)}
    up = _up_argv(record == "true")
    scripts = _console_scripts()
    assert len(launched) == len(up)
    for role, argv in up.items():
        node_name = _values_after(argv, "-r")[0].removeprefix("__node:=")
        node = launched[node_name]
        assert node["package"] == "pkm_controller"
        # The executable runs the very module `./pkm up` runs with `python -m`.
        assert node["executable"] == NODE_EXECUTABLES[role]
        assert scripts[node["executable"]] == f"{_values_after(argv, '-m')[0]}:main"
        files = [p for p in node["parameters"] if isinstance(p, str)]
        assert [Path(f).name for f in files] == [Path(f).name for f in _values_after(argv, "--params-file")]
        assert all(Path(f).parent.name == "config" for f in files)
        (overrides,) = [p for p in node["parameters"] if isinstance(p, dict)]
        expected = {o.split(":=")[0]: o.split(":=")[1] for o in _values_after(argv, "-p")}
        assert {k: str(v) for k, v in overrides.items() if k != "config_file"} == expected
    assert ("pkm_recorder" in launched) == (record == "true")


def test_a_machine_file_reaches_the_machine_nodes(monkeypatch, tmp_path):
    machine = tmp_path / "m.yaml"
    launched = {n.kwargs["name"]: n.kwargs for n in _launched_nodes(monkeypatch, machine_file=str(machine))}
    for name in ("pkm_controller", "pkm_watchdog", "pkm_plant"):
        (overrides,) = [p for p in launched[name]["parameters"] if isinstance(p, dict)]
        assert overrides["machine_file"] == str(machine.resolve())


def test_setup_installs_the_launch_file():
    text = (PACKAGE / "setup.py").read_text()
    assert '(f"share/{PACKAGE}/launch", glob("launch/*.launch.py"))' in text
    assert LAUNCH_FILE.is_file()
    installed = REPO_ROOT / "ros_ws" / "install" / "share" / "pkm_controller" / "launch" / LAUNCH_FILE.name
    assert installed.read_text() == LAUNCH_FILE.read_text()  # colcon (make setup) installed it


def test_udp_only_gives_the_launched_nodes_the_transport_pkm_up_gives_them(monkeypatch):
    from pkm_controller import dds_transport

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    monkeypatch.delenv("FASTDDS_BUILTIN_TRANSPORTS", raising=False)
    assert all(node.kwargs["additional_env"] == {} for node in _launched_nodes(monkeypatch))
    launched = _launched_nodes(monkeypatch, udp_only="true")
    assert launched
    for node in launched:
        env = node.kwargs["additional_env"]
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT", node.kwargs["name"]
        assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).name == dds_transport.MACHINE_LOOPBACK_PROFILE
        assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()
