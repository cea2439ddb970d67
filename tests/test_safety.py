"""Unit tests of safety.py: combined margin, pose/setpoint checks, hysteresis, stale inputs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pkm_controller import errors
from pkm_controller.kinematics import Geometry, Margins, Thresholds, Workspace, margins
from pkm_controller.safety import (
    CommandStatus,
    HysteresisMonitor,
    StaleInputMonitor,
    WatchdogConfig,
    WatchdogStatus,
    check_pose,
    check_setpoint,
    combined_margin,
    combined_margin_vec,
)

TH = Thresholds()
WD = WatchdogConfig()
GEOMETRY = Geometry.paper_default()


def _margins(lambda_1: float = 1.0, lambda_2: float = 1.0, m_a: float = 1.0, m_b: float = 1.0) -> Margins:
    return Margins(lambda_1, lambda_2, 1.0, 1.0, 1.0, m_a, m_b)


def _reference_margin(m: Margins, th: Thresholds) -> float:
    """The definition of the brief, written independently of safety.py."""
    return min(math.log(m.lambda_1 / th.lambda_min) / math.log(1 / th.lambda_min),
               math.log(th.lambda_max / m.lambda_2) / math.log(th.lambda_max),
               (m.m_a - th.leg3_min) / (1 - th.leg3_min),
               (m.m_b - th.leg3_min) / (1 - th.leg3_min))


# ---- combined margin -------------------------------------------------------------------------

def test_combined_margin_is_one_at_the_isotropic_point() -> None:
    m = margins(GEOMETRY, 0.0, 0.0, 0.0)
    assert m is not None
    value, _ = combined_margin(m, TH)
    assert value == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(("quantities", "binding"), [
    ({"lambda_1": 1 / 3}, "lambda_1"),
    ({"lambda_2": 3.0}, "lambda_2"),
    ({"m_a": 0.2}, "m_a"),
    ({"m_b": 0.2}, "m_b"),
])
def test_combined_margin_is_zero_on_each_edge_and_names_it(quantities: dict[str, float],
                                                            binding: str) -> None:
    value, name = combined_margin(_margins(**quantities), TH)
    assert value == pytest.approx(0.0, abs=1e-12)
    assert name == binding


def test_combined_margin_is_negative_outside_and_minus_inf_when_singular() -> None:
    assert combined_margin(_margins(lambda_1=1 / 9), TH)[0] == pytest.approx(-1.0)
    assert combined_margin(_margins(m_b=0.1), TH)[0] < 0.0
    assert combined_margin(_margins(lambda_2=math.inf), TH) == (-math.inf, "lambda_2")
    assert combined_margin(_margins(m_a=math.nan), TH) == (-math.inf, "m_a")
    assert combined_margin(_margins(lambda_1=0.0), TH) == (-math.inf, "lambda_1")


@settings(max_examples=60, deadline=None)
@given(st.floats(0.05, 1.0), st.floats(1.0, 8.0), st.floats(-0.5, 1.0), st.floats(-0.5, 1.0))
def test_combined_margin_matches_definition_and_vector_twin(l1: float, l2: float, ma: float,
                                                            mb: float) -> None:
    m = _margins(l1, l2, ma, mb)
    value, _ = combined_margin(m, TH)
    assert value == pytest.approx(_reference_margin(m, TH), abs=1e-12)
    vec = combined_margin_vec(np.array([l1]), np.array([l2]), np.array([ma]), np.array([mb]), TH)
    assert vec[0] == pytest.approx(value, abs=1e-12)


def test_combined_margin_vec_minus_inf_on_nan() -> None:
    vec = combined_margin_vec([1.0, math.nan], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0], TH)
    assert vec[0] == pytest.approx(1.0)
    assert vec[1] == -math.inf


# ---- configuration ---------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [
    {"halt_threshold": 0.2, "decelerate_threshold": 0.15},
    {"halt_threshold": 0.0},
    {"decelerate_threshold": 1.0},
    {"leaving_multiplier": 0.9},
    {"stale_timeout_s": 0.0},
    {"halt_threshold": math.nan},
    {"leaving_min_scale": 0.0},
])
def test_watchdog_config_refuses_bad_thresholds(kwargs: dict[str, float]) -> None:
    with pytest.raises(errors.ConfigError):
        WatchdogConfig(**kwargs)


# ---- check_pose ------------------------------------------------------------------------------

def test_check_pose_ok_at_centre_gives_joints_and_margin() -> None:
    verdict = check_pose(GEOMETRY, 0.0, 0.0, 0.0, WD)
    assert verdict.status == CommandStatus.OK
    assert verdict.joints == pytest.approx((-1.0, -1.0, -GEOMETRY.L2))
    assert verdict.margin == pytest.approx(1.0)


@pytest.mark.parametrize("pose", [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf)])
def test_check_pose_refuses_non_finite(pose: tuple[float, float, float]) -> None:
    verdict = check_pose(GEOMETRY, *pose, WD)
    assert verdict.status == CommandStatus.REFUSED_NON_FINITE
    assert "finite" in verdict.reason


def test_check_pose_refuses_outside_the_square_and_the_beta_range() -> None:
    # The default square is at 45 deg around S with side 0.5: (0.2, 0.2) is outside it
    # (u = 0.283 > 0.25) although |x|, |y| < 0.25.
    outside = check_pose(GEOMETRY, 0.2, 0.2, 0.0, WD)
    assert outside.status == CommandStatus.REFUSED_OUTSIDE_WORKSPACE
    assert "useful workspace square" in outside.reason
    assert check_pose(GEOMETRY, 0.1, 0.1, 0.0, WD).status == CommandStatus.OK
    beta = check_pose(GEOMETRY, 0.0, 0.0, GEOMETRY.beta_range[1] + 0.01, WD)
    assert beta.status == CommandStatus.REFUSED_OUTSIDE_WORKSPACE
    assert "beta" in beta.reason


def _open_geometry(**kwargs: object) -> Geometry:
    """The paper's machine with a huge square and no joint limits, to reach the other checks."""
    base = {"workspace": Workspace((0.0, 0.0), 4.0, 0.0), "joint_limits": None, "beta_range": (-3.0, 3.0)}
    base.update(kwargs)
    return Geometry(**base)  # type: ignore[arg-type]


def test_check_pose_refuses_unreachable() -> None:
    verdict = check_pose(_open_geometry(), 1.2, 0.0, 0.0, WD)
    assert verdict.status == CommandStatus.REFUSED_UNREACHABLE
    assert verdict.joints is None


def test_check_pose_refuses_joint_limits_naming_the_joint() -> None:
    # (0.2, 0, 0): rho1 = 0.2 - 1 = -0.8 m; a travel ending at -0.9 m refuses it.
    limits = GEOMETRY.joint_limits
    assert limits is not None
    tight = type(limits)((type(limits.axes[0])(-1.5, -0.9, 0.5, 5.0, 2000.0), limits.axes[1], limits.axes[2]))
    geometry = _open_geometry(joint_limits=tight)
    verdict = check_pose(geometry, 0.2, 0.0, 0.0, WD)
    assert verdict.status == CommandStatus.REFUSED_JOINT_LIMIT
    assert "rho1" in verdict.reason


def test_check_pose_refuses_low_margin() -> None:
    geometry = _open_geometry()
    # Walk out along x until the independently computed margin is just below the halt threshold.
    x = 0.0
    while True:
        x += 0.005
        m = margins(geometry, x, 0.0, 0.0)
        assert m is not None
        if _reference_margin(m, TH) <= WD.halt_threshold:
            break
    verdict = check_pose(geometry, x, 0.0, 0.0, WD)
    assert verdict.status == CommandStatus.REFUSED_SINGULARITY
    assert verdict.binding in ("lambda_1", "lambda_2", "m_a", "m_b")
    assert check_pose(geometry, x - 0.02, 0.0, 0.0, WD).status == CommandStatus.OK


# ---- check_setpoint --------------------------------------------------------------------------

def _setpoint(**kwargs: object) -> CommandStatus:
    args: dict[str, object] = {"frame_id": "pkm_base", "expected_frame": "pkm_base", "stamp_age_s": 0.01,
                               "max_age_s": 0.5, "watchdog": WD}
    args.update(kwargs)
    return check_setpoint(GEOMETRY, 0.05, 0.0, 0.1, **args).status  # type: ignore[arg-type]


def test_check_setpoint_statuses() -> None:
    assert _setpoint() == CommandStatus.OK
    assert _setpoint(frame_id="") == CommandStatus.REFUSED_FRAME
    assert _setpoint(frame_id="world") == CommandStatus.REFUSED_FRAME
    assert _setpoint(stamp_age_s=0.6) == CommandStatus.REFUSED_STALE
    assert _setpoint(stamp_age_s=-0.6) == CommandStatus.REFUSED_STALE
    assert _setpoint(stamp_age_s=math.nan) == CommandStatus.REFUSED_STALE
    assert _setpoint(stamp_age_s=None) == CommandStatus.OK  # zero stamp = now
    # The frame is checked before the pose, the pose after the stamp.
    bad_pose = check_setpoint(GEOMETRY, math.nan, 0.0, 0.0, frame_id="", expected_frame="pkm_base",
                              stamp_age_s=0.0, max_age_s=0.5, watchdog=WD)
    assert bad_pose.status == CommandStatus.REFUSED_FRAME
    bad_pose = check_setpoint(GEOMETRY, math.nan, 0.0, 0.0, frame_id="pkm_base", expected_frame="pkm_base",
                              stamp_age_s=0.0, max_age_s=0.5, watchdog=WD)
    assert bad_pose.status == CommandStatus.REFUSED_NON_FINITE


def test_status_values_match_the_messages() -> None:
    from pathlib import Path
    msg_dir = Path(__file__).resolve().parents[1] / "src" / "pkm_interfaces" / "msg"
    pairs = ((WatchdogStatus, "SingularityMargins.msg"), (CommandStatus, "ControllerState.msg"))
    for enum_type, msg in pairs:
        constants = {}
        for line in (msg_dir / msg).read_text().splitlines():
            parts = line.split("#")[0].split()
            if len(parts) == 4 and parts[1].startswith("STATUS_") and parts[2] == "=":
                constants[parts[1].removeprefix("STATUS_")] = int(parts[3])
        assert constants == {member.name: member.value for member in enum_type}


def test_status_labels_are_the_constant_names_and_every_code_has_one() -> None:
    # The CLI and the bag summary print these labels; a code no member has prints as its number.
    for enum_type in (WatchdogStatus, CommandStatus):
        for member in enum_type:
            assert enum_type.label_of(member.value) == member.name
    assert CommandStatus.label_of(3) == "REFUSED_STALE" and WatchdogStatus.label_of(-1) == "INVALID_INPUT"
    assert CommandStatus.label_of(99) == "99" and WatchdogStatus.label_of(7) == "7"


def test_watchdog_status_follows_jazzy_moveit_servo_numbering() -> None:
    # Issue 10: the numbers were Humble's (JOINT_BOUND 5, DECELERATE_LEAVING 6). Jazzy's
    # moveit_servo/utils/datatypes.hpp StatusCode: INVALID -1, NO_WARNING 0,
    # DECELERATE_FOR_APPROACHING_SINGULARITY 1, HALT_FOR_SINGULARITY 2,
    # DECELERATE_FOR_LEAVING_SINGULARITY 3, DECELERATE_FOR_COLLISION 4, HALT_FOR_COLLISION 5,
    # JOINT_BOUND 6, POSE_ACHIEVED 7.
    jazzy = {"INVALID_INPUT": -1, "OK": 0, "DECELERATE_APPROACHING": 1, "HALT": 2,
             "DECELERATE_LEAVING": 3, "JOINT_BOUND": 6}
    assert {name: WatchdogStatus[name].value for name in jazzy} == jazzy
    # pkm's own code is none of Servo's (-1..7).
    assert WatchdogStatus.STALE_INPUT.value not in range(-1, 8)


def test_the_refusals_are_the_refused_codes() -> None:
    refusals = [code for code in range(-2, 20) if CommandStatus.is_refusal(code)]
    assert refusals == [*range(1, 9), 11, 12, 13, 14]
    assert all(CommandStatus(code).name.startswith("REFUSED_") for code in refusals)


# ---- hysteresis ------------------------------------------------------------------------------

def test_hysteresis_approach_decelerate_halt_latch_leave_ok() -> None:
    monitor = HysteresisMonitor(WD)
    d = monitor.update(0.5, 0.45)
    assert (d.status, d.velocity_scale) == (WatchdogStatus.OK, 1.0)
    d = monitor.update(0.11, 0.09)
    assert d.status == WatchdogStatus.DECELERATE_APPROACHING
    assert d.velocity_scale == pytest.approx((0.09 - 0.03) / (0.15 - 0.03))
    d = monitor.update(0.04, 0.025)
    assert (d.status, d.velocity_scale) == (WatchdogStatus.HALT, 0.0)
    assert monitor.latched
    # Latched: neither further approach nor standing still releases it.
    assert monitor.update(0.025, 0.02).status == WatchdogStatus.HALT
    assert monitor.update(0.025, 0.025).status == WatchdogStatus.HALT
    # Motion that increases the margin releases it at the reduced leaving speed.
    d = monitor.update(0.025, 0.026)
    assert d.status == WatchdogStatus.DECELERATE_LEAVING
    assert d.velocity_scale == pytest.approx(WD.leaving_min_scale)
    assert not monitor.latched
    # Hysteresis: at 0.2 leaving is still slowed (relaxed threshold 0.225), approaching is not.
    d = monitor.update(0.2, 0.21)
    assert d.status == WatchdogStatus.DECELERATE_LEAVING
    assert WD.leaving_min_scale < d.velocity_scale < 1.0
    assert monitor.update(0.23, 0.24) == monitor.update(0.23, 0.24)
    assert monitor.update(0.23, 0.24).status == WatchdogStatus.OK
    assert monitor.update(0.2, 0.19).status == WatchdogStatus.OK
    assert monitor.state == WatchdogStatus.OK


def test_hysteresis_scale_falls_monotonically_while_approaching() -> None:
    monitor = HysteresisMonitor(WD)
    scales = [monitor.update(m + 0.001, m).velocity_scale for m in np.linspace(0.2, 0.0, 60)]
    assert all(a >= b for a, b in itertools.pairwise(scales))
    assert scales[0] == 1.0 and scales[-1] == 0.0


def test_hysteresis_catches_a_step_that_jumps_over_the_band() -> None:
    monitor = HysteresisMonitor(WD)
    assert monitor.update(0.5, 0.01).status == WatchdogStatus.HALT


def test_hysteresis_non_finite_is_invalid_and_reset_clears_latch() -> None:
    monitor = HysteresisMonitor(WD)
    d = monitor.update(math.nan, 0.5)
    assert (d.status, d.velocity_scale) == (WatchdogStatus.INVALID_INPUT, 0.0)
    monitor.update(0.02, 0.01)
    assert monitor.latched
    monitor.reset()
    assert not monitor.latched
    assert monitor.update(0.5, 0.4).status == WatchdogStatus.OK


# ---- stale inputs ----------------------------------------------------------------------------

def test_stale_input_monitor() -> None:
    monitor = StaleInputMonitor(0.5)
    assert monitor.is_stale(0.0) and monitor.age(0.0) == math.inf
    monitor.feed(10.0)
    assert not monitor.is_stale(10.4)
    assert monitor.age(10.4) == pytest.approx(0.4)
    assert monitor.is_stale(10.51)
    with pytest.raises(errors.ConfigError):
        StaleInputMonitor(0.0)


def test_a_pose_in_the_other_assembly_mode_is_refused_without_a_workspace_square():
    # (-0.8167, -0.8167, 0) has det A < 0 with both lambdas inside [1/3, 3]: only the square kept
    # it out before (found while writing docs/kinematics.md).
    import dataclasses

    from pkm_controller.machine import load_machine
    from pkm_controller.safety import CommandStatus, WatchdogConfig, check_pose

    geometry = dataclasses.replace(load_machine(None), workspace=None)
    verdict = check_pose(geometry, -0.8167, -0.8167, 0.0, WatchdogConfig())
    assert verdict.status == CommandStatus.REFUSED_SINGULARITY and "assembly mode" in verdict.reason
    assert check_pose(geometry, 0.1, 0.1, 0.0, WatchdogConfig()).status == CommandStatus.OK
