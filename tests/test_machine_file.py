"""Machine file: the default loads to the paper's machine, dump/load round-trips, bad fields are
reported with the file, the field and the value."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from pkm_controller.errors import ConfigError, MachineFileError
from pkm_controller.kinematics import Geometry, Status, Workspace, inverse_kinematics
from pkm_controller.machine import default_machine_path, dump_machine, load_machine, parse_machine

REPO = Path(__file__).resolve().parents[1]


def test_default_file_is_the_source_tree_config_and_the_papers_machine():
    assert default_machine_path() == REPO / "src/pkm_controller/config/machine.yaml"
    g = load_machine(None)
    assert (g.L, g.L1, g.L2) == (1.0, 1.0, 1.8)
    assert g.psi == pytest.approx(math.pi / 4, abs=1e-15)
    assert g.joint_limits is not None and g.workspace is not None
    for axis in g.joint_limits.axes:
        assert axis.velocity == 0.5 and axis.acceleration == 5.0


def test_default_limits_contain_the_square_over_the_beta_range():
    g = load_machine(None)
    assert g.workspace is not None
    for cx, cy in (*g.workspace.corners(), g.workspace.center):
        for beta in (*g.beta_range, 0.0):
            result = inverse_kinematics(g, cx, cy, beta)
            assert result.status is Status.OK, (cx, cy, beta, result.reason)


@pytest.mark.parametrize("geometry", [
    Geometry.paper_default(),
    Geometry(L=1.3, L1=0.7, L2=1.5, psi=0.3, center=(0.1, -0.15), name="odd machine: #2",
             beta_range=(-0.123456789012345, 1.1)),
])
def test_dump_then_load_gives_an_equal_geometry(geometry, tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(dump_machine(geometry, comment="a comment\nover two lines"))
    assert load_machine(path) == geometry
    assert path.read_text().startswith("# pkm machine file (metres, radians)\n# a comment\n")


def valid() -> dict:
    return yaml.safe_load(dump_machine(Geometry.paper_default()))


def bad(mutate) -> MachineFileError:
    data = valid()
    mutate(data)
    with pytest.raises(MachineFileError) as info:
        parse_machine(yaml.safe_dump(data), "bad.yaml")
    assert info.value.source == "bad.yaml"
    return info.value


def test_missing_and_unknown_fields():
    error = bad(lambda d: d.pop("L2"))
    assert error.field == "L2" and "missing" in error.problem
    error = bad(lambda d: d.update(colour="red"))
    assert error.field == "colour" and "unknown" in error.problem
    error = bad(lambda d: d["joint_limits"]["rho2"].pop("effort"))
    assert error.field == "joint_limits.rho2.effort"
    error = bad(lambda d: d["thresholds"].update(lambda_mid=1.0))
    assert error.field == "thresholds.lambda_mid"


def test_wrong_types_and_values_name_the_field_and_value():
    error = bad(lambda d: d.update(L="one"))
    assert (error.field, error.value) == ("L", "one")
    error = bad(lambda d: d.update(L=0.0))
    assert (error.field, error.value, error.problem) == ("L", 0.0, "must be > 0")
    error = bad(lambda d: d.update(L1=True))
    assert error.field == "L1"
    error = bad(lambda d: d.update(psi=float("nan")))
    assert error.field == "psi" and "finite" in error.problem
    error = bad(lambda d: d.update(center=[0.0]))
    assert error.field == "center"
    error = bad(lambda d: d["joint_limits"]["rho3"].update(lower=-0.5, upper=-2.0))
    assert (error.field, error.value) == ("joint_limits.rho3.upper", -2.0)
    error = bad(lambda d: d["joint_limits"]["rho1"].update(velocity=-1.0))
    assert error.field == "joint_limits.rho1.velocity"
    error = bad(lambda d: d.update(beta_range=[0.2, 0.8]))
    assert error.field == "beta_range"
    error = bad(lambda d: d.update(name=""))
    assert error.field == "name"
    error = bad(lambda d: d["workspace"].update(side=-0.5))
    assert error.field == "workspace.side"
    assert "bad.yaml" in str(error) and "workspace.side" in str(error) and "-0.5" in str(error)


def test_thresholds_out_of_order():
    error = bad(lambda d: d["thresholds"].update(lambda_min=3.0, lambda_max=0.5))
    assert error.field == "thresholds" and "lambda_min" in error.problem


def test_the_combined_margin_thresholds_are_the_machines():
    # Issue 12: decelerate_threshold, halt_threshold and leaving_multiplier were declared by both
    # the controller and the watchdog from two YAML files; now they are the machine file's.
    from pkm_controller.kinematics import Thresholds
    from pkm_controller.machine import watchdog_config
    from pkm_controller.safety import WatchdogConfig

    t = load_machine(None).thresholds
    assert (t.decelerate_threshold, t.halt_threshold, t.leaving_multiplier) == (0.15, 0.03, 1.5)
    # The code defaults (a machine file without them, Geometry()) are safety.WatchdogConfig's.
    defaults, rules = Thresholds(), WatchdogConfig()
    assert (defaults.decelerate_threshold, defaults.halt_threshold, defaults.leaving_multiplier) == (
        rules.decelerate_threshold, rules.halt_threshold, rules.leaving_multiplier)
    config = watchdog_config(t, stale_timeout_s=0.25)
    assert (config.decelerate_threshold, config.halt_threshold, config.leaving_multiplier,
            config.stale_timeout_s) == (0.15, 0.03, 1.5, 0.25)
    # Written by dump_machine (what `./pkm design export` writes), read back equal.
    data = valid()
    assert {"decelerate_threshold", "halt_threshold", "leaving_multiplier"} <= set(data["thresholds"])
    data["thresholds"].update(decelerate_threshold=0.4, halt_threshold=0.2, leaving_multiplier=1.0)
    g = parse_machine(yaml.safe_dump(data))
    assert (g.thresholds.decelerate_threshold, g.thresholds.halt_threshold) == (0.4, 0.2)
    assert parse_machine(dump_machine(g)) == g
    # Values of full precision too (the comment after a long value stays a comment).
    data["thresholds"].update(decelerate_threshold=0.6482207992958477, halt_threshold=0.38463118112349516)
    g = parse_machine(yaml.safe_dump(data))
    assert parse_machine(dump_machine(g)) == g


def test_the_combined_margin_thresholds_follow_the_watchdogs_rules():
    error = bad(lambda d: d["thresholds"].update(halt_threshold=0.2, decelerate_threshold=0.1))
    assert error.field == "thresholds" and "halt_threshold < decelerate_threshold" in error.problem
    error = bad(lambda d: d["thresholds"].update(leaving_multiplier=0.5))
    assert error.field == "thresholds" and "leaving_multiplier" in error.problem
    error = bad(lambda d: d["thresholds"].update(halt_threshold=-0.1))
    assert error.field == "thresholds.halt_threshold"


def test_a_machine_file_without_the_combined_margin_thresholds_gets_the_defaults():
    data = valid()
    for key in ("decelerate_threshold", "halt_threshold", "leaving_multiplier"):
        del data["thresholds"][key]
    t = parse_machine(yaml.safe_dump(data)).thresholds
    assert (t.decelerate_threshold, t.halt_threshold, t.leaving_multiplier) == (0.15, 0.03, 1.5)


def test_optional_parts():
    data = valid()
    data["joint_limits"] = None
    data["workspace"] = None
    del data["thresholds"]["singular_tolerance"]
    g = parse_machine(yaml.safe_dump(data))
    assert g.joint_limits is None and g.workspace is None and g.thresholds.singular_tolerance == 1e-6


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(MachineFileError) as info:
        load_machine(tmp_path / "none.yaml")
    assert "cannot read" in info.value.problem
    path = tmp_path / "broken.yaml"
    path.write_text("L: [1.0\n")
    with pytest.raises(MachineFileError) as info:
        load_machine(path)
    assert "YAML" in info.value.problem
    path.write_text("- just a list\n")
    with pytest.raises(MachineFileError) as info:
        load_machine(path)
    assert "mapping" in info.value.problem


def test_dump_refuses_a_square_off_the_centre():
    g = Geometry(center=(0.1, 0.0), workspace=Workspace((0.0, 0.0), 0.5, 0.0))
    with pytest.raises(ConfigError):
        dump_machine(g)


# ---- G-code work offsets (optional) -------------------------------------------------------------

def test_work_offsets_are_optional_and_read_by_code(tmp_path):
    from pkm_controller.machine import load_work_offsets

    assert load_work_offsets(None) == {}
    text = default_machine_path().read_text() + ("work_offsets:\n  G54: [0.1, -0.05, 0.0]\n"
                                                  "  G59.3: [0.0, 0.0, 0.2]\n")
    path = tmp_path / "offsets.yaml"
    path.write_text(text)
    assert load_work_offsets(path) == {"G54": (0.1, -0.05, 0.0), "G59.3": (0.0, 0.0, 0.2)}
    assert load_machine(path) == load_machine(None)  # the kinematic machine is the same


@pytest.mark.parametrize(("offsets", "field"), [
    ("{G60: [0, 0, 0]}", "work_offsets.G60"),
    ("{G54: [0, 0]}", "work_offsets.G54"),
    ("{G55: [0, .nan, 0]}", "work_offsets.G55[1]"),
    ("{G56: [0, 0, x]}", "work_offsets.G56[2]"),
    ("[1, 2, 3]", "work_offsets"),
])
def test_bad_work_offsets_name_the_field(tmp_path, offsets, field):
    from pkm_controller.machine import load_work_offsets

    path = tmp_path / "bad.yaml"
    path.write_text(default_machine_path().read_text() + f"work_offsets: {offsets}\n")
    for load in (load_machine, load_work_offsets):
        with pytest.raises(MachineFileError) as info:
            load(path)
        assert info.value.field == field
