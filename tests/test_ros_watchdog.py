"""Integration test of the singularity watchdog over real DDS: a move that crosses the margin band
is slowed down and halted before the hard threshold; a silent watchdog halts the controller.

The watchdog runs with thresholds raised above the defaults (chosen from the margins along the
test path, so the test follows the machine file), while the controller keeps its defaults and so
accepts the goal: the halt comes from the watchdog (defence in depth). The thresholds are the
machine file's, so the watchdog is given a copy of the machine file with them raised.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import signal

import numpy as np
import pytest

from pkm_controller import conversions, kinematics, safety
from pkm_controller.machine import dump_machine, load_machine
from pkm_controller.safety import CommandStatus, WatchdogStatus
from ros_client import (
    STALL_TOLERANT_SAFETY,
    MachineClient,
    stall_tolerant_machine,
    start_machine,
    stop_machine,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _path_and_thresholds(geometry):
    """A straight path from the workspace centre (beta 0) to the in-workspace pose of lowest
    combined margin among corners x beta ends (10 % inside), along which the margin falls
    monotonically; thresholds at 40 % (decelerate) and 70 % (halt) of the way down."""
    ws = geometry.workspace
    start = (ws.center[0], ws.center[1], 0.0)
    best = None
    for cx, cy in ws.corners():
        for beta in (0.9 * geometry.beta_range[0], 0.0, 0.9 * geometry.beta_range[1]):
            goal = (ws.center[0] + 0.9 * (cx - ws.center[0]), ws.center[1] + 0.9 * (cy - ws.center[1]), beta)
            s = np.linspace(0.0, 1.0, 101)
            pts = [tuple(a + f * (b - a) for a, b in zip(start, goal, strict=True)) for f in s]
            margins = []
            for p in pts:
                m = kinematics.margins(geometry, *p)
                margins.append(safety.combined_margin(m, geometry.thresholds)[0] if m else -math.inf)
            margins = np.array(margins)
            if not np.all(np.isfinite(margins)) or np.any(np.diff(margins) > 1e-9):
                continue
            verdict = safety.check_pose(geometry, *goal, safety.WatchdogConfig())
            if verdict.status != safety.CommandStatus.OK:
                continue
            if best is None or margins[-1] < best[2][-1]:
                best = (start, goal, margins)
    assert best is not None, "no monotone test path on this machine"
    start, goal, margins = best
    drop = margins[0] - margins[-1]
    assert drop > 0.1, f"margin falls only {drop:.3f} along the path"
    return start, goal, margins[0] - 0.4 * drop, margins[0] - 0.7 * drop


@pytest.fixture(scope="module")
def geometry():
    return load_machine(None)


@pytest.fixture(scope="module")
def band_machine(tmp_path_factory, geometry):
    start, goal, decelerate, halt = _path_and_thresholds(geometry)
    raised = dataclasses.replace(geometry.thresholds, decelerate_threshold=decelerate, halt_threshold=halt,
                                 leaving_multiplier=1.0)
    machine_file = tmp_path_factory.mktemp("band_machine") / "machine.yaml"
    machine_file.write_text(dump_machine(dataclasses.replace(stall_tolerant_machine(), thresholds=raised)))
    params = {"watchdog": [f"machine_file:={machine_file}"]}
    procs = start_machine(tmp_path_factory.mktemp("band"), params=params)
    client = MachineClient("test_watchdog_client", streams=("state", "joints", "commanded"))
    try:
        assert client.wait_ready(30.0) and client.wait_for(lambda: client.get("commanded") is not None, 10.0)
        yield procs, client, (start, goal, decelerate, halt)
    finally:
        client.close()
        stop_machine(procs)


def test_crossing_the_band_slows_then_halts_before_the_hard_threshold(band_machine):
    _, client, (_, goal, decelerate, halt) = band_machine
    m = client.get("commanded")
    assert math.isclose(m.halt_threshold, halt) and math.isclose(m.decelerate_threshold, decelerate)
    result = client.move(*goal, feed=0.1, timeout_s=60.0)
    assert result.outcome == "halted", result
    assert result.status == CommandStatus.HALTED_BY_WATCHDOG
    commanded = [msg for msg in client.since("commanded", 0.0)
                 if msg.status != WatchdogStatus.STALE_INPUT
                 and all(math.isfinite(v) for v in (msg.x, msg.y, msg.margin))]
    statuses = [int(msg.status) for msg in commanded]
    # Slowed down in the band.
    assert WatchdogStatus.DECELERATE_APPROACHING in statuses, "never DECELERATE_APPROACHING"
    # The commanded pose never went below the hard threshold (tolerance: one control period of
    # crawl at the 2 % scale floor).
    margins = [msg.margin for msg in commanded]
    assert min(margins) > halt - 0.01
    # Slower in the band than before it: speeds of the reference from consecutive commanded poses.
    speeds_out, speeds_in = [], []
    for a, b in itertools.pairwise(commanded):
        dt = (conversions.time_to_ns(b.header.stamp) - conversions.time_to_ns(a.header.stamp)) * 1e-9
        if dt <= 0:
            continue
        v = math.hypot(b.x - a.x, b.y - a.y) / dt
        (speeds_in if a.margin < decelerate - 0.5 * (decelerate - halt) else speeds_out).append(v)
    assert speeds_in and speeds_out
    assert np.median(speeds_in) < 0.6 * max(speeds_out)
    # It stopped short of the goal and the machine is at rest.
    state = client.get("state")
    assert math.dist(state.reference_tool[:2], goal[:2]) > 1e-3


def test_halted_machine_may_move_away_again(band_machine):
    _, client, (start, _, _, _) = band_machine
    result = client.move(*start, feed=0.1, timeout_s=60.0)
    assert result.outcome == "arrived", result


def test_silent_watchdog_halts_the_controller(band_machine):
    procs, client, _ = band_machine
    procs["watchdog"].send_signal(signal.SIGKILL)
    # At rest nothing is latched: the state shows the watchdog's silence while it lasts.
    silence_s = STALL_TOLERANT_SAFETY["watchdog_timeout_s"] + 5.0  # its timeout, then a loaded host
    assert client.wait_for(lambda: client.get("state").status == CommandStatus.HALTED_BY_WATCHDOG
                           and "watchdog silent" in client.get("state").reason, silence_s), \
        client.get("state")
    ws = load_machine(None).workspace
    result = client.move(ws.center[0] + 0.05 * ws.side, ws.center[1], 0.0, timeout_s=10.0)
    # A command meanwhile is refused with the reason (REFUSED_HALTED, issue 9).
    assert result.outcome == "halted" and "watchdog silent" in result.reason, result
    assert result.status == CommandStatus.REFUSED_HALTED, result
