"""The watchdog core with a made-up clock (no ROS): every sample evaluated, the band, stale inputs."""

from __future__ import annotations

import math

import pytest

from pkm_controller import safety, watchdog_core
from pkm_controller.kinematics import inverse_kinematics
from pkm_controller.machine import load_machine
from pkm_controller.safety import WatchdogStatus

GEOMETRY = load_machine(None)
T0 = 1_700_000_000 * 10**9
MS = 1_000_000


def joints(x: float, y: float, beta: float) -> tuple[float, float, float]:
    q = inverse_kinematics(GEOMETRY, x, y, beta).joints
    assert q is not None
    return q


def test_every_sample_gives_a_report_with_the_margins_of_its_pose() -> None:
    core = watchdog_core.WatchdogCore(GEOMETRY, safety.WatchdogConfig())
    reports = [core.on_measured(T0 + k * MS, T0 + k * MS, joints(0.001 * k, 0.0, 0.0)) for k in range(100)]
    assert all(r is not None and r.status == WatchdogStatus.OK for r in reports)
    assert core.measured.count == 100
    last = reports[-1]
    assert last is not None and last.pose == pytest.approx((0.099, 0.0, 0.0), abs=1e-9)
    assert 0.0 < last.margin < 1.0 and last.velocity_scale == 1.0


def test_approaching_the_band_decelerates_then_halts_and_leaving_is_allowed() -> None:
    config = safety.WatchdogConfig(decelerate_threshold=0.6, halt_threshold=0.45)
    core = watchdog_core.WatchdogCore(GEOMETRY, config)
    statuses = []
    y = 0.0
    for k in range(400):  # toward the corner (0, 0.936) at 2 mm per ms
        y = 0.002 * k
        core.on_measured(T0 + k * MS, T0 + k * MS, joints(0.0, y, 0.0))
        statuses.append(core.on_commanded(T0 + k * MS, T0 + k * MS, (0.0, y, 0.0), (0.0, 0.9, 0.0)).status)
        if statuses[-1] == WatchdogStatus.HALT:
            break
    assert WatchdogStatus.DECELERATE_APPROACHING in statuses and statuses[-1] == WatchdogStatus.HALT
    assert [e for e in core.events if "HALT" in e[1]]
    k += 1
    core.on_measured(T0 + k * MS, T0 + k * MS, joints(0.0, y, 0.0))
    back = core.on_commanded(T0 + k * MS, T0 + k * MS, (0.0, y - 0.002, 0.0), (0.0, 0.0, 0.0))
    assert back.status == WatchdogStatus.DECELERATE_LEAVING and back.velocity_scale > 0.0


def test_a_silent_input_is_stale_and_halts_the_commanded_verdict() -> None:
    core = watchdog_core.WatchdogCore(GEOMETRY, safety.WatchdogConfig(stale_timeout_s=0.5))
    assert {r.source for r in core.stale_reports(T0)} == {"commanded", "measured"}
    core.on_measured(T0, T0, joints(0.0, 0.0, 0.0))
    report = core.on_commanded(T0 + 100 * MS, T0 + 100 * MS, (0.0, 0.0, 0.0), None)
    assert report.status == WatchdogStatus.OK
    report = core.on_commanded(T0 + 700 * MS, T0 + 700 * MS, (0.0, 0.0, 0.0), None)
    assert report.status == WatchdogStatus.STALE_INPUT and report.velocity_scale == 0.0
    assert "joint_states silent for 0.700 s" in report.reason
    stale = core.stale_reports(T0 + 700 * MS)
    assert [r.source for r in stale] == ["measured"]


def test_lost_feedback_is_no_input_and_unassemblable_joints_are_invalid() -> None:
    core = watchdog_core.WatchdogCore(GEOMETRY, safety.WatchdogConfig())
    assert core.on_measured(T0, T0, None) is None and core.measured.count == 0
    report = core.on_measured(T0, T0, (5.0, 5.0, 5.0))
    assert report is not None and report.status == WatchdogStatus.INVALID_INPUT
    assert "direct kinematics failed" in report.reason and report.velocity_scale == 0.0


def test_lookahead_pose() -> None:
    assert watchdog_core.lookahead_pose((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), None, 0.02) == (0.02, 0.0, 0.0)
    ahead = watchdog_core.lookahead_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.02)
    assert ahead == pytest.approx((0.0, 1e-3, 0.0))
    assert watchdog_core.lookahead_pose((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), None, 0.02) == (1.0, 2.0, 3.0)
    assert math.isfinite(watchdog_core.lookahead_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                                      (0.0, 0.0, 0.0), 0.02)[0])
