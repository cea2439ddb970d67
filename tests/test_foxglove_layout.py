"""The Foxglove layout of the repository (src/pkm_controller/config/foxglove/pkm_layout.json) cannot
rot: it parses, its panel tree and its panel configs agree, every topic it names is a topic of
topics.py, and every message path (`/topic.field[i].field`) resolves in that topic's ROS message
definition (the generated classes' fields) to a value its panel can show (a number for a Plot)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from pkm_controller import topics
from pkm_controller.bag.schemas import message_class

LAYOUT = Path(__file__).resolve().parents[1] / "src" / "pkm_controller" / "config" / "foxglove" \
    / "pkm_layout.json"
TOPICS = {spec.name: spec for spec in topics.MACHINE_TOPICS}
NUMERIC = {"double", "float", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
           "octet", "boolean"}
PRIMITIVE = NUMERIC | {"string", "char", "wstring"}
_SEGMENT = re.compile(r"^([a-z][a-z0-9_]*)((?:\[\d+\])*)$")
_BOUNDED = re.compile(r"^(sequence<(.+?)(?:, \d+)?>|(.+)\[\d+\])$")


def load_layout() -> dict:
    return json.loads(LAYOUT.read_text())


def panel_ids(node) -> list[str]:
    """The panel ids of a layout tree (a panel id string, or a split with first/second)."""
    if isinstance(node, str):
        return [node]
    assert set(node) <= {"first", "second", "direction", "splitPercentage"}, node
    assert node["direction"] in ("row", "column")
    return panel_ids(node["first"]) + panel_ids(node["second"])


def field_type(path: str) -> str:
    """The ROS type of the value a message path names ("double", "std_msgs/Header", ...);
    AssertionError naming the path and the problem when it does not resolve."""
    topic, _, fields = path.partition(".")
    assert topic in TOPICS, f"{path}: topic {topic} is not in topics.py"
    assert fields, f"{path}: no field"
    type_name = TOPICS[topic].type
    for segment in fields.split("."):
        match = _SEGMENT.match(segment)
        assert match, f"{path}: bad segment {segment!r}"
        name, indices = match.group(1), match.group(2)
        assert "/" in type_name, f"{path}: {segment} below the primitive {type_name}"
        fields_of = message_class(type_name).get_fields_and_field_types()
        assert name in fields_of, f"{path}: {type_name} has no field {name} (fields: {sorted(fields_of)})"
        type_name = fields_of[name]
        for _ in re.findall(r"\[\d+\]", indices):
            bounded = _BOUNDED.match(type_name)
            assert bounded, f"{path}: {name} ({type_name}) is not an array"
            type_name = bounded.group(2) or bounded.group(3)
    return type_name


def test_layout_parses_and_its_tree_matches_its_panels():
    layout = load_layout()
    assert {"configById", "layout", "globalVariables", "playbackConfig"} <= set(layout)
    in_tree = panel_ids(layout["layout"])
    assert len(in_tree) == len(set(in_tree))
    assert set(in_tree) == set(layout["configById"])
    kinds = {panel.split("!")[0] for panel in in_tree}
    assert kinds == {"3D", "Plot", "StateTransitions", "DiagnosticSummary", "DiagnosticStatusPanel"}


def test_3d_panel_shows_the_scene_in_pkm_base():
    (config,) = [c for p, c in load_layout()["configById"].items() if p.startswith("3D!")]
    assert config["followTf"] == topics.BASE_FRAME
    assert config["topics"][topics.SCENE.name]["visible"] is True
    assert config["topics"][topics.SCENE_PATH.name]["visible"] is True
    assert f"frame:{topics.TOOL_FRAME}" in config["transforms"]
    for topic in config["topics"]:
        assert topic in TOPICS, topic


def test_every_plot_path_is_a_number_of_a_topic_of_the_machine():
    configs = load_layout()["configById"]
    plots = {p: c for p, c in configs.items() if p.startswith("Plot!")}
    assert plots
    for panel, config in plots.items():
        assert config["paths"], panel
        for series in config["paths"]:
            assert field_type(series["value"]) in NUMERIC, f"{panel}: {series['value']} is not a number"


def test_state_transitions_and_diagnostics_name_real_fields_and_topics():
    configs = load_layout()["configById"]
    for panel, config in configs.items():
        if panel.startswith("StateTransitions!"):
            for series in config["paths"]:
                assert field_type(series["value"]) in PRIMITIVE, series
        if panel.startswith(("DiagnosticSummary!", "DiagnosticStatusPanel!")):
            assert TOPICS[config["topicToRender"]].type == "diagnostic_msgs/msg/DiagnosticArray"


def test_layout_has_what_the_issue_asks_for():
    paths = {series["value"] for config in load_layout()["configById"].values()
             for series in config.get("paths", [])}
    for source in (topics.MARGINS_MEASURED.name, topics.MARGINS_COMMANDED.name):
        assert f"{source}.margin" in paths
    # The thresholds as series of the message's own fields (the values in force).
    assert {f"{topics.MARGINS_MEASURED.name}.decelerate_threshold",
            f"{topics.MARGINS_MEASURED.name}.halt_threshold"} <= paths
    for i in range(3):
        assert f"{topics.JOINT_COMMANDS.name}.points[0].positions[{i}]" in paths
        assert f"{topics.JOINT_STATES.name}.position[{i}]" in paths
        assert f"{topics.CONTROLLER_STATE.name}.error_positions[{i}]" in paths
    assert f"{topics.CONTROLLER_STATE.name}.mode" in paths


@pytest.mark.parametrize("bad", ["/pkm/margins/measured.margn", "/pkm/nowhere.margin",
                                 "/joint_states.position", "/joint_states.header.frame_id",
                                 "/pkm/margins/measured.margin[0]", "/joint_states.position[0].x"])
def test_the_check_catches_a_bad_path(bad):
    with pytest.raises(AssertionError):
        assert field_type(bad) in NUMERIC
