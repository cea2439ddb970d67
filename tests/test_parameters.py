"""The nodes' parameter tables (pkm_controller/parameters.py) without ROS: the YAML files are copies
of their defaults, the values the machine runs with are the code defaults, the thresholds of the
combined margin are the machine file's, and each node's one on-set-parameters callback
(nodes/_runner.declare_parameters) refuses what it must.

The callback runs here on a stand-in node that behaves as rclpy's Node does for parameters
(overrides given at start, on-set callbacks run on declarations too); over DDS, rclpy refuses a
read-only parameter before any callback is asked.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import yaml
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.parameter import Parameter

from pkm_controller import diagnostics, errors, parameters, safety
from pkm_controller.errors import ConfigError
from pkm_controller.kinematics import SafetyLimits
from pkm_controller.machine import dump_machine, load_machine
from pkm_controller.nodes._runner import declare_parameters

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "src" / "pkm_controller" / "config"
PACKAGE = REPO / "src" / "pkm_controller" / "pkm_controller"
YAML_TABLES = {"controller.yaml": parameters.CONTROLLER, "watchdog.yaml": parameters.WATCHDOG,
               "plant.yaml": parameters.PLANT, "scene.yaml": parameters.SCENE}
THRESHOLDS = ("decelerate_threshold", "halt_threshold", "leaving_multiplier")


def _flatten(mapping: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """ROS 2's reading of a parameter file: nested keys are dotted names."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def yaml_parameters(file_name: str) -> dict[str, Any]:
    table = YAML_TABLES[file_name]
    data = yaml.safe_load((CONFIG / file_name).read_text())
    assert set(data) == {table.node}, f"{file_name} is keyed by the node name {table.node}"
    return _flatten(data[table.node]["ros__parameters"])


# ---- one source per parameter ---------------------------------------------------------------

@pytest.mark.parametrize("file_name", sorted(YAML_TABLES))
def test_each_yaml_file_is_a_copy_of_its_tables_defaults(file_name):
    table = YAML_TABLES[file_name]
    in_yaml = yaml_parameters(file_name)
    defaults = table.defaults()
    assert set(in_yaml) - set(defaults) == set(), f"{file_name}: not parameters of {table.node} " \
        "(rclpy would ignore them silently)"
    assert set(defaults) - set(in_yaml) == set(), f"{file_name}: parameters missing from the copy"
    for name, default in defaults.items():
        value = in_yaml[name]
        expected = list(default) if isinstance(default, tuple) else default
        assert type(value) is type(expected) and value == expected, (
            f"{file_name}: {name} = {value!r}, but the code default (parameters.py) is {expected!r}")


def test_the_defaults_are_what_the_machine_ran_with():
    # Issue 12: plant.yaml ran 0.2 s and 30 mm while the node's code said 0.1 s and 5 mm; the
    # controller node blended within 0.5 mm while trajectory.LimiterConfig says 0 (exact stop).
    plant, controller = parameters.PLANT, parameters.CONTROLLER
    assert plant["command_timeout_s"].default == 0.2 == SafetyLimits().plant_command_timeout_s
    assert plant["following_error_limit"].default == 0.03 == SafetyLimits().plant_following_error_limit
    assert controller["blend_tolerance"].default == 5e-4
    # Each default follows its own rule (but the player's bag, which has to be given).
    for table in parameters.TABLES:
        for spec in table:
            if spec is parameters.PLAYER["bag"]:
                continue
            assert spec.problem(list(spec.default) if isinstance(spec.default, tuple) else spec.default) == ""


def test_the_thresholds_of_the_combined_margin_are_the_machine_files_only():
    for file_name in YAML_TABLES:
        assert not set(THRESHOLDS) & set(yaml_parameters(file_name)), file_name
    for table in (parameters.CONTROLLER, parameters.WATCHDOG):
        for name in THRESHOLDS:
            assert table[name].machine_field == f"thresholds.{name}" and not table[name].settable
    machine = yaml.safe_load((CONFIG / "machine.yaml").read_text())
    assert {name: machine["thresholds"][name] for name in THRESHOLDS} == {
        "decelerate_threshold": 0.15, "halt_threshold": 0.03, "leaving_multiplier": 1.5}


def test_parameters_are_declared_in_one_place():
    # Only nodes/_runner.py declares parameters (from the tables), and nothing reaches into
    # rclpy's private list of on-set-parameters callbacks any more.
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        assert "_on_set_parameters_callbacks" not in text, path
        if path.name != "_runner.py":
            assert not re.search(r"\b(self|node)\.declare_parameters?\(", text), path
        if path.parent.name == "nodes" and path.name.endswith("_node.py"):
            assert "declare_parameters(self, parameters." in text, path
            assert "add_on_set_parameters_callback" not in text, path


def test_every_node_with_diagnostics_has_the_updaters_period_in_its_table():
    for table in (parameters.CONTROLLER, parameters.WATCHDOG, parameters.PLANT, parameters.AGGREGATOR):
        assert parameters.DIAGNOSTIC_PERIOD.name in table


# ---- the one callback -----------------------------------------------------------------------

class ParameterNode:
    """The parameter side of rclpy's Node: overrides given at start (a YAML file, -p), typed
    declarations, on-set callbacks run on declarations as well as on sets."""

    def __init__(self, name: str, overrides: dict[str, Any] | None = None) -> None:
        self.name = name
        self.overrides = overrides or {}
        self.values: dict[str, Any] = {}
        self.descriptors: dict[str, Any] = {}
        self.callbacks: list[Any] = []

    def get_name(self) -> str:
        return self.name

    def has_parameter(self, name: str) -> bool:
        return name in self.values

    def declare_parameter(self, name: str, default: Any, descriptor: Any) -> None:
        value = self.overrides.get(name, default)
        if type(value) is not type(default):
            raise InvalidParameterTypeException(Parameter(name, value=value),
                                                Parameter.Type.from_parameter_value(default))
        for callback in self.callbacks:
            result = callback([Parameter(name, value=value)])
            if not result.successful:
                raise ValueError(result.reason)
        self.values[name] = value
        self.descriptors[name] = descriptor

    def get_parameter(self, name: str) -> Any:
        return SimpleNamespace(value=self.values[name])

    def add_on_set_parameters_callback(self, callback: Any) -> None:
        self.callbacks.insert(0, callback)

    def set(self, name: str, value: Any) -> Any:
        """`ros2 param set` past rclpy's own read-only check: what the node's callback says."""
        for callback in self.callbacks:
            result = callback([Parameter(name, value=value)])
            if not result.successful:
                return result
        self.values[name] = value
        return SimpleNamespace(successful=True, reason="")

    def get_logger(self) -> Any:
        return SimpleNamespace(warning=lambda text: None)


def test_the_watchdog_refuses_a_threshold_at_run_time_and_shows_the_machines():
    node = ParameterNode("pkm_watchdog")
    declared = declare_parameters(node, parameters.WATCHDOG)
    assert declared.machine == load_machine(None)
    assert node.values["halt_threshold"] == 0.03 and node.descriptors["halt_threshold"].read_only
    result = node.set("halt_threshold", 0.1)
    assert not result.successful and "machine file's thresholds.halt_threshold" in result.reason
    assert node.values["halt_threshold"] == 0.03
    # Nothing of the watchdog is settable while running, and it names no other parameter.
    assert all(node.descriptors[name].read_only for name in parameters.WATCHDOG.names)
    for name, value in (("stale_timeout_s", 1.0), ("machine_file", "x.yaml"), ("use_sim_time", True)):
        assert not node.set(name, value).successful, name


def test_a_threshold_given_as_a_parameter_must_be_the_machine_files(tmp_path):
    # An old parameter file (or -p) with another threshold is an error, not silently ignored.
    with pytest.raises(errors.ConfigError, match=r"pkm_watchdog: halt_threshold = 0.1 differs from "
                                                 r"thresholds.halt_threshold = 0.03"):
        declare_parameters(ParameterNode("pkm_watchdog", {"halt_threshold": 0.1}), parameters.WATCHDOG)
    # The value follows the machine file: another machine, other thresholds (the ROS watchdog test).
    geometry = load_machine(None)
    raised = type(geometry.thresholds)(**{**{f: getattr(geometry.thresholds, f) for f in (
        "lambda_min", "lambda_max", "leg3_min", "singular_tolerance")}, "decelerate_threshold": 0.5,
        "halt_threshold": 0.4, "leaving_multiplier": 1.0})
    path = tmp_path / "raised.yaml"
    from dataclasses import replace
    path.write_text(dump_machine(replace(geometry, thresholds=raised)))
    node = ParameterNode("pkm_watchdog", {"machine_file": str(path), "halt_threshold": 0.4})
    declare_parameters(node, parameters.WATCHDOG)
    assert (node.values["decelerate_threshold"], node.values["halt_threshold"],
            node.values["leaving_multiplier"]) == (0.5, 0.4, 1.0)


def test_the_controller_accepts_its_settable_parameters_by_their_rules():
    changes: list[dict[str, Any]] = []
    node = ParameterNode("pkm_controller", {"arrival_feedback_tolerance": 1e-4})
    declared = declare_parameters(node, parameters.CONTROLLER, on_change=changes.append)
    assert declared["arrival_feedback_tolerance"] == 1e-4 and declared["blend_tolerance"] == 5e-4
    settable = {name for name in parameters.CONTROLLER.names if not node.descriptors[name].read_only}
    assert settable == {"arrival_feedback_tolerance"}
    assert node.set("arrival_feedback_tolerance", 2e-4).successful
    assert changes == [{"arrival_feedback_tolerance": 2e-4}]
    refused = node.set("arrival_feedback_tolerance", -1.0)
    assert not refused.successful
    assert refused.reason == "arrival_feedback_tolerance = -1.0: must be a finite number > 0"
    refused = node.set("max_feed", 0.1)
    assert not refused.successful and "read-only while running" in refused.reason
    assert not node.set("halt_threshold", 0.05).successful
    assert not node.set("no_such_parameter", 1.0).successful
    assert len(changes) == 1


SAFETY_PARAMETERS = {  # node parameter -> the machine file's safety field (issue 9: one owner)
    "pkm_controller": {"command_timeout_s": "command_timeout_s", "require_watchdog": "require_watchdog",
                       "watchdog_timeout_s": "watchdog_timeout_s",
                       "following_error_limit": "following_error_limit",
                       "feedback_timeout_s": "feedback_timeout_s"},
    "pkm_watchdog": {"stale_timeout_s": "watchdog_stale_timeout_s"},
    "pkm_plant": {"command_timeout_s": "plant_command_timeout_s",
                  "following_error_limit": "plant_following_error_limit"},
}


def test_no_client_changes_a_protective_limit_on_a_running_machine():
    # Issue 9: any process on the domain could set require_watchdog:=false or
    # following_error_limit:=1000 on the running controller.
    for table in (parameters.CONTROLLER, parameters.WATCHDOG, parameters.PLANT):
        node = ParameterNode(table.node)
        declared = declare_parameters(node, table)
        for name, field in SAFETY_PARAMETERS[table.node].items():
            assert table[name].machine_field == f"safety.{field}" and not table[name].settable
            assert node.descriptors[name].read_only
            assert declared[name] == getattr(SafetyLimits(), field)
            hostile = False if isinstance(declared[name], bool) else 1000.0
            refused = node.set(name, hostile)
            assert not refused.successful, (table.node, name)
            assert f"the machine file's safety.{field}" in refused.reason
            assert node.values[name] == declared[name]  # unchanged


def test_the_protective_limits_come_from_the_machine_file(tmp_path):
    from dataclasses import replace

    strict = replace(SafetyLimits(), following_error_limit=0.002, require_watchdog=False,
                     plant_command_timeout_s=0.1, watchdog_stale_timeout_s=0.3)
    path = tmp_path / "strict.yaml"
    path.write_text(dump_machine(replace(load_machine(), safety=strict)))
    assert load_machine(path).safety == strict
    node = ParameterNode("pkm_controller", {"machine_file": str(path)})
    declared = declare_parameters(node, parameters.CONTROLLER)
    assert (declared["following_error_limit"], declared["require_watchdog"]) == (0.002, False)
    plant = ParameterNode("pkm_plant", {"machine_file": str(path)})
    assert declare_parameters(plant, parameters.PLANT)["command_timeout_s"] == 0.1
    watchdog = ParameterNode("pkm_watchdog", {"machine_file": str(path)})
    assert declare_parameters(watchdog, parameters.WATCHDOG)["stale_timeout_s"] == 0.3
    # A different value at start (a parameter file, -p) is a configuration error, not ignored.
    with pytest.raises(ConfigError, match=r"differs from safety\.following_error_limit"):
        declare_parameters(ParameterNode("pkm_controller", {"machine_file": str(path),
                                                            "following_error_limit": 1000.0}),
                           parameters.CONTROLLER)


def test_the_plant_accepts_fault_injection_by_its_rules():
    changes: list[dict[str, Any]] = []
    node = ParameterNode("pkm_plant")
    declared = declare_parameters(node, parameters.PLANT, on_change=changes.append)
    assert declared["command_timeout_s"] == 0.2 and declared["following_error_limit"] == 0.03
    assert list(declared["tool_load"]) == [0.0, 0.0, 0.0]
    assert node.set("stuck_axis", 1).successful and node.set("noise_std", 1e-4).successful
    assert node.set("lost_feedback", True).successful
    assert node.set("stuck_axis", 3).reason == "stuck_axis = 3: must be -1, 0, 1 or 2"
    assert "must be in [0, 0.01) m" in node.set("noise_std", 0.02).reason
    assert "read-only" in node.set("command_timeout_s", 0.3).reason
    assert changes == [{"stuck_axis": 1}, {"noise_std": 1e-4}, {"lost_feedback": True}]


def test_a_bad_value_at_start_is_a_configuration_error_naming_it():
    cases = [(parameters.CONTROLLER, "control_rate_hz", 0.5, r"must be within \[1, 5000\] Hz"),
             (parameters.CONTROLLER, "realtime_priority", 100, r"must be an integer in \[0, 99\]"),
             (parameters.PLANT, "plant_rate_hz", 5.0, r"must be within \[10, 10000\] Hz"),
             (parameters.RECORDER, "flush_period_s", 0.0, r"must be in \(0, 10\] s"),
             (parameters.RECORDER, "topics", ["*", "/x"], "'\\*' \\(all topics\\) alone"),
             (parameters.PLAYER, "restamp", "some", "must be one of auto, all, none")]
    for table, name, value, message in cases:
        overrides = {"bag": "x.mcap"} if table is parameters.PLAYER else {}
        with pytest.raises(errors.ConfigError, match=f"{table.node}: {name} = .*{message}"):
            declare_parameters(ParameterNode(table.node, {**overrides, name: value}), table)
    with pytest.raises(errors.ConfigError, match="control_rate_hz must have the type of its default"):
        declare_parameters(ParameterNode("pkm_controller", {"control_rate_hz": 500}), parameters.CONTROLLER)


def test_the_updater_reads_the_period_its_node_declared_with_its_table():
    # The controller's and the plant's callbacks used to refuse every name they did not own, so
    # the Updater declared its period with rclpy's private callback list set aside. Now the period
    # is in each node's table, declared before the node's one callback is installed.
    node = ParameterNode("pkm_aggregator_test", {"diagnostic_updater.period": 0.5})
    node.create_publisher = lambda *args, **kwargs: SimpleNamespace(publish=lambda msg: None)
    node.create_timer = lambda period, callback: setattr(node, "timer_period", period)
    node.get_clock = lambda: __import__("rclpy.clock", fromlist=["Clock"]).Clock()
    declare_parameters(node, parameters.AGGREGATOR)
    updater = diagnostics.Updater(node, hardware_id="x")
    assert updater.period_s == 0.5 and node.timer_period == 0.5
    assert node.descriptors["diagnostic_updater.period"].read_only


def test_tables_are_well_formed():
    for table in parameters.TABLES:
        for spec in table:
            assert spec.description and not spec.description.endswith("."), (table.node, spec.name)
    with pytest.raises(ValueError, match="twice"):
        parameters.ParameterTable("x", (parameters.MACHINE_FILE, parameters.MACHINE_FILE))
    with pytest.raises(ValueError, match="machine_file must come before"):
        parameters.ParameterTable("x", parameters.MACHINE_THRESHOLDS)
    assert math.isclose(1.0 / parameters.PLANT["plant_rate_hz"].default, 0.001)
    assert parameters.WATCHDOG["stale_timeout_s"].default == safety.WatchdogConfig().stale_timeout_s
