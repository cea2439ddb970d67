"""The diagnostic aggregator's analyzers without ROS: names and grouping as diagnostic_aggregator
makes them, STALE after the timeout, the top-level state, bad configuration reported clearly."""

from __future__ import annotations

from pathlib import Path

import pytest

from pkm_controller import diagnostic_analyzers as da
from pkm_controller.diagnostic_analyzers import ERROR, OK, STALE, WARN, Aggregator, Status

CONFIG = Path(__file__).resolve().parents[1] / "src" / "pkm_controller" / "config" / "aggregator.yaml"

MACHINE = [Status("pkm_controller: control loop", OK, "Desired frequency met", "pkm/paper-default"),
           Status("pkm_controller: command", OK, "last command accepted"),
           Status("pkm_watchdog: singularity margins", OK, "margins ok"),
           Status("pkm_watchdog: inputs", OK, "inputs fresh"),
           Status("pkm_plant: axes", OK, "axes ok"),
           Status("pkm_plant: servo loop", OK, "Desired frequency met"),
           Status("pkm_diagnostic_aggregator: aggregation", OK, "aggregating"),
           Status("pkm_plant: command source", OK, "commands only from /pkm_controller")]


def project_config() -> dict:
    import yaml

    return yaml.safe_load(CONFIG.read_text())["analyzers"]["ros__parameters"]


def by_name(statuses: list[Status]) -> dict[str, Status]:
    return {s.name: s for s in statuses}


def generic(path: str, **keys: object) -> dict:
    return {"type": "diagnostic_aggregator/GenericAnalyzer", "path": path, **keys}


def test_the_project_config_groups_every_item_of_the_machine_under_full_paths():
    agg = Aggregator(project_config(), now_s=0.0)
    assert agg.problems == []
    agg.add(MACHINE, now_s=0.5)
    report = agg.report(now_s=1.0)
    names = [s.name for s in report.statuses]
    assert set(names) == {
        "/PKM", "/PKM/Controller", "/PKM/Controller/control loop", "/PKM/Controller/command",
        "/PKM/Watchdog", "/PKM/Watchdog/singularity margins", "/PKM/Watchdog/inputs",
        "/PKM/Plant", "/PKM/Plant/axes", "/PKM/Plant/servo loop", "/PKM/Plant/command source",
        "/PKM/Diagnostics", "/PKM/Diagnostics/aggregation"}
    assert len(names) == len(set(names))
    items = by_name(report.statuses)
    # An item keeps its source's level, message, hardware_id and values.
    assert items["/PKM/Controller/control loop"].message == "Desired frequency met"
    assert items["/PKM/Controller/control loop"].hardware_id == "pkm/paper-default"
    # An analyzer's own item: the worst level, diagnostic_aggregator's message, one key-value per
    # item (its source name and message).
    controller = items["/PKM/Controller"]
    assert (controller.level, controller.message) == (OK, "OK")
    assert dict(controller.values)["pkm_controller: command"] == "last command accepted"
    assert dict(items["/PKM"].values) == {"Controller": "OK", "Watchdog": "OK", "Plant": "OK",
                                          "Diagnostics": "OK"}
    assert report.toplevel.name == "toplevel_state" and report.toplevel.level == OK
    assert report.other_names == []


def test_group_items_carry_the_worst_level_of_their_children():
    agg = Aggregator(project_config(), now_s=0.0)
    agg.add(MACHINE, 0.0)
    agg.add([Status("pkm_plant: servo loop", WARN, "Frequency too low. 400 Hz")], 0.1)
    items = by_name(agg.report(0.2).statuses)
    assert (items["/PKM/Plant"].level, items["/PKM/Plant"].message) == (WARN, "Warning")
    assert items["/PKM"].level == WARN and items["/PKM/Controller"].level == OK
    agg.add([Status("pkm_controller: control loop", ERROR, "following error on rho1")], 0.3)
    report = agg.report(0.4)
    items = by_name(report.statuses)
    assert (items["/PKM/Controller"].level, items["/PKM"].level) == (ERROR, ERROR)
    assert report.toplevel.level == ERROR
    assert "/PKM/Controller/control loop: following error on rho1" in report.toplevel.message


def test_items_go_stale_after_the_timeout_and_the_stale_rule_of_the_levels():
    agg = Aggregator(project_config(), now_s=0.0)
    agg.add(MACHINE, 0.0)
    fresh = MACHINE[:2] + MACHINE[4:]  # the watchdog falls silent at t = 0
    for t in (2.0, 4.0, 5.5):
        agg.add(fresh, t)
    assert by_name(agg.report(5.0).statuses)["/PKM/Watchdog/inputs"].level == OK  # 5 s: not yet
    report = agg.report(5.5)
    items = by_name(report.statuses)
    inputs = items["/PKM/Watchdog/inputs"]
    assert inputs.level == STALE
    assert "no update for 5.5 s" in inputs.message and "pkm_watchdog" in inputs.message
    assert "inputs fresh" in inputs.message  # the last message is kept
    # All of an analyzer's items stale: its own item is STALE; above it, stale counts as ERROR
    # while anything else is fresh, and so does the top-level state.
    assert items["/PKM/Watchdog"].level == STALE
    assert items["/PKM"].level == ERROR
    assert report.toplevel.level == ERROR
    # A source that comes back is fresh again.
    agg.add(MACHINE, 6.0)
    assert by_name(agg.report(6.5).statuses)["/PKM/Watchdog/inputs"].level == OK
    # Everything silent: STALE all the way up.
    report = agg.report(20.0)
    assert {s.level for s in report.statuses} == {STALE}
    assert report.toplevel.level == STALE


def test_one_stale_item_makes_its_analyzer_error_not_stale():
    config = {"path": "R", "a": generic("A", startswith=["a"], timeout=1.0)}
    agg = Aggregator(config, 0.0)
    agg.add([Status("a1", OK, "ok"), Status("a2", OK, "ok")], 0.0)
    agg.add([Status("a1", OK, "ok")], 1.5)
    items = by_name(agg.report(1.6).statuses)
    assert items["/R/A/a2"].level == STALE and items["/R/A/a1"].level == OK
    assert (items["/R/A"].level, items["/R/A"].message) == (ERROR, "Error")


def test_toplevel_rule():
    assert da.toplevel_level([]) == ERROR  # nothing published
    assert da.toplevel_level([OK, WARN]) == WARN
    assert da.toplevel_level([OK, STALE]) == ERROR  # stale but not all: an error
    assert da.toplevel_level([STALE, STALE]) == STALE
    assert da.toplevel_level([ERROR, STALE]) == ERROR


def test_expected_items_are_stale_and_missing_until_seen():
    agg = Aggregator(project_config(), 0.0)
    report = agg.report(0.1)
    items = by_name(report.statuses)
    missing = items["/PKM/Plant/axes"]
    assert (missing.level, missing.message) == (STALE, "Missing")
    assert items["/PKM/Plant"].level == STALE
    assert "/PKM/Diagnostics/aggregation" not in items  # not expected: absent until it reports
    assert items["/PKM/Diagnostics"].level == STALE  # an analyzer with no items yet
    assert report.toplevel.level == STALE


def test_names_and_prefixes_as_diagnostic_aggregator_makes_them():
    assert da.output_name("arm/left: motor") == "arm left: motor"
    assert da.remove_leading_prefix("/R/H/hokuyo_node: Connection", "hokuyo_node") == "/R/H/Connection"
    assert da.remove_leading_prefix("/R/H/other: x", "hokuyo_node") == "/R/H/other: x"
    config = {"path": "Robot",
              "hokuyo": generic("Hokuyo", find_and_remove_prefix="hokuyo_node"),
              "arms": generic("Arms", contains=["/arm"]),
              "exact": generic("Exact", name=["battery"]),
              "re": generic("Re", regex=["cam[0-9]+"])}
    agg = Aggregator(config, 0.0)
    agg.add([Status("hokuyo_node: Connection", OK, "ok"), Status("/arm/left", WARN, "hot"),
             Status("battery", OK, "full"), Status("battery 2", OK, "full"), Status("cam12", OK, ""),
             Status("cam12x", OK, "")], 0.0)
    report = agg.report(0.1)
    items = by_name(report.statuses)
    assert "/Robot/Hokuyo/Connection" in items
    assert "/Robot/Arms/ arm left" in items  # each '/' of a status name is a space
    assert "/Robot/Exact/battery" in items and "/Robot/Re/cam12" in items
    # Matched by no analyzer: under Other.
    assert {"/Robot/Other", "/Robot/Other/battery 2", "/Robot/Other/cam12x"} <= set(items)
    assert report.other_names == ["/Robot/Other/battery 2", "/Robot/Other/cam12x"]


def test_other_items_are_dropped_once_stale_and_other_as_errors():
    agg = Aggregator({"path": "R", "other_as_errors": True, "a": generic("A", startswith="a")}, 0.0)
    agg.add([Status("a1", OK, ""), Status("zzz", OK, "")], 0.0)
    items = by_name(agg.report(1.0).statuses)
    other = items["/R/Other"]
    assert (other.level, other.message) == (ERROR, 'Unanalyzed items found in "Other"')
    names = [s.name for s in agg.report(6.0).statuses]
    assert "/R/Other/zzz" not in names and "/R/Other" not in names


def test_a_status_matched_by_two_analyzers_appears_in_both_and_groups_nest():
    config = {"path": "R",
              "motors": generic("Motors", contains=["motor"]),
              "side": {"type": "diagnostic_aggregator/AnalyzerGroup", "path": "Topology",
                       "analyzers": {"left": generic("Left", contains=["left"])}}}
    agg = Aggregator(config, 0.0)
    agg.add([Status("left motor", ERROR, "hot")], 0.0)
    items = by_name(agg.report(0.5).statuses)
    assert items["/R/Motors/left motor"].level == ERROR
    assert items["/R/Topology/Left/left motor"].level == ERROR
    assert items["/R/Topology/Left"].level == ERROR and items["/R/Topology"].level == ERROR
    assert dict(items["/R"].values) == {"Motors": "Error", "Topology": "Error"}


def test_discard_and_ignore_analyzers():
    config = {"path": "R",
              "drop": {"type": "diagnostic_aggregator/DiscardAnalyzer", "path": "Drop",
                       "startswith": "noise"},
              "skip": {"type": "IgnoreAnalyzer"}}
    agg = Aggregator(config, 0.0)
    agg.add([Status("noise 1", ERROR, ""), Status("kept", OK, "")], 0.0)
    names = [s.name for s in agg.report(0.5).statuses]
    assert not any("noise" in n for n in names)  # discarded: nowhere, not even under Other
    assert "/R/Other/kept" in names


def test_num_items():
    agg = Aggregator({"path": "R", "a": generic("A", startswith="a", num_items=2)}, 0.0)
    agg.add([Status("a1", OK, "")], 0.0)
    head = by_name(agg.report(0.5).statuses)["/R/A"]
    assert (head.level, head.message) == (ERROR, "Expected 2, found 1")


def test_no_base_path_means_no_root_item():
    agg = Aggregator({"a": generic("A", startswith="a")}, 0.0)
    agg.add([Status("a1", WARN, "w")], 0.0)
    assert [s.name for s in agg.report(0.5).statuses] == ["/A", "/A/a1"]


def test_critical_publishes_a_new_error_at_once():
    agg = Aggregator({"path": "R", "critical": True, "a": generic("A", startswith="a")}, 0.0)
    assert agg.add([Status("a1", OK, "")], 0.0) is None
    critical = agg.add([Status("a1", ERROR, "broke")], 0.1)
    assert critical is not None and critical.name == "toplevel_state_critical" and critical.level == ERROR
    assert agg.add([Status("a1", ERROR, "still")], 0.2) is None  # not again while in ERROR


def test_received_levels_outside_0_to_3_count_as_error():
    agg = Aggregator({"path": "R", "a": generic("A", startswith="a")}, 0.0)
    agg.add([Status("a1", 7, "odd")], 0.0)
    assert by_name(agg.report(0.1).statuses)["/R/A/a1"].level == ERROR


@pytest.mark.parametrize(("entry", "needle"), [
    ({"type": "diagnostic_aggregator/Nope", "path": "X"}, "unknown type"),
    ({"type": "GenericAnalyzer", "path": "X"}, "nothing to match"),
    ({"type": "GenericAnalyzer", "startswith": "x"}, "'path' is required"),
    ({"type": "GenericAnalyzer", "path": "X", "startswith": 3}, "'startswith' must be a string"),
    ({"type": "GenericAnalyzer", "path": "X", "regex": "("}, "bad regex"),
    ({"type": "GenericAnalyzer", "path": "X", "startswith": "x", "timout": 2}, "unknown key(s) timout"),
    ({"type": "GenericAnalyzer", "path": "X", "startswith": "x", "timeout": "soon"}, "'timeout' must be"),
    ("just a string", "expected a mapping"),
])
def test_a_bad_analyzer_is_reported_as_a_stale_item_and_the_rest_runs(entry, needle):
    agg = Aggregator({"path": "R", "bad": entry, "a": generic("A", startswith="a")}, 0.0)
    assert len(agg.problems) == 1 and needle in agg.problems[0] and "'bad'" in agg.problems[0]
    agg.add([Status("a1", OK, "")], 0.0)
    items = by_name(agg.report(0.1).statuses)
    assert items["/R/bad"].level == STALE and needle in items["/R/bad"].message
    assert items["/R/A/a1"].level == OK


@pytest.mark.parametrize(("settings", "needle"), [
    ({"pub_rate": 0}, "'pub_rate' must be a positive"),
    ({"pub_rate": "fast"}, "'pub_rate' must be a positive"),
    ({"path": 3}, "'path' must be a string"),
    ({"critical": "yes"}, "'critical' must be true or false"),
    ({"history_depth": 0}, "'history_depth' must be a positive integer"),
])
def test_bad_settings_raise_a_clear_error(settings, needle):
    with pytest.raises(da.AnalyzerConfigError, match=needle):
        Aggregator(settings, 0.0)


def test_no_diagnostics_at_all_is_an_error_at_the_top():
    report = Aggregator({}, 0.0).report(1.0)
    assert report.statuses == [] and report.toplevel.level == ERROR


def test_watch_renders_the_aggregated_tree_beside_the_tables():
    import threading

    from diagnostic_msgs.msg import DiagnosticStatus
    from rich.console import Console

    from pkm_controller.cli.api.watch_tables import aggregated_tree, render_tables

    agg = Aggregator(project_config(), 0.0)
    slow = Status("pkm_plant: servo loop", WARN, "Frequency too low. 401.0 Hz")
    agg.add([*MACHINE[:5], slow, *MACHINE[6:]], 0.0)
    statuses = {}
    for s in agg.report(0.5).statuses:
        statuses[s.name] = DiagnosticStatus(name=s.name, level=bytes([s.level]), message=s.message)

    class Snapshot:  # what render_tables reads of a MachineClient, with no stream data yet
        def __init__(self) -> None:
            self._lock = threading.Lock()
            self.diagnostics: dict = {}
            self.aggregated = statuses

        def get(self, key):
            return None

    console = Console(width=200, record=True, color_system=None)
    console.print(render_tables(Snapshot()))
    text = console.export_text()
    assert "/diagnostics_agg  WARN" in text  # the top-level state
    for line in ("PKM  WARN  Warning", "Plant  WARN  Warning",
                 "servo loop  WARN  Frequency too low. 401.0 Hz",
                 "control loop  OK  Desired frequency met", "Watchdog  OK  OK"):
        assert line in text, line
    assert "/joint_states" in text  # the live tables are there too
    narrow = Console(width=100, record=True, color_system=None)
    narrow.print(render_tables(Snapshot(), side_by_side=False))
    assert "servo loop  WARN" in narrow.export_text()
    empty = Console(width=120, record=True, color_system=None)
    empty.print(aggregated_tree({}))
    assert "no aggregator" in empty.export_text()
