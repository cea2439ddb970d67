"""Issue 9 over real DDS: plant, controller and watchdog in three processes, real foreign
publishers in their own processes.

- after a controller fault the axes stop within the stopping distance at the plant's deceleration
  limit plus one period (no backlog of queued commands is worked through);
- a fake `pkm_plant:` ERROR on /diagnostics, or a fake PlantState from another node, does not
  fault the controller (the plant's typed state from the plant's own publisher does);
- joint commands from any publisher but the controller are refused, and the intruder is named on
  /pkm_plant/state; the controller keeps control.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO_ROOT, ManagedProcess
from pkm_controller import conversions
from pkm_controller.controller_core import ControllerMode
from pkm_controller.machine import load_machine
from ros_client import (
    MachineClient,
    machine_and_client,
    max_joint_motion,
    now_ns,
    stall_tolerant_machine,
    wait_settled,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FAKE = str(REPO_ROOT / "tests" / "fake_publisher.py")
# The plant's drives brake at drive_headroom (1.5, plant.yaml) x the joint acceleration limit.
DRIVE_HEADROOM = 1.5
PERIOD_S = 0.002  # the machine's loop period (500 Hz)
ENCODER_M = 1e-6


CONTROLLER_FOLLOWING_ERROR_M = 0.005
"""The controller's following-error bound on this module's machine (its machine file's safety:
read-only at run time): 5 mm, so that a stuck axis faults the controller within ~25 ms at speed,
long before the plant's own 30 mm bound."""


@pytest.fixture(scope="module")
def machine(tmp_path_factory):
    from dataclasses import replace

    from pkm_controller.machine import dump_machine
    log_dir = tmp_path_factory.mktemp("machine")
    tolerant = stall_tolerant_machine()
    strict = log_dir / "strict_following_error.yaml"
    strict.write_text(dump_machine(replace(
        tolerant, safety=replace(tolerant.safety, following_error_limit=CONTROLLER_FOLLOWING_ERROR_M))))
    with machine_and_client(log_dir, "test_plant_safety", ready_timeout_s=90.0,
                            streams=("state", "joints", "plant"),  # what these tests read
                            params={"controller": [f"machine_file:={strict}"]}) as running:
        yield running


@pytest.fixture(scope="module")
def geometry():
    return load_machine(None)


def fake(tmp_path: Path, *args: str) -> ManagedProcess:
    proc = ManagedProcess([sys.executable, FAKE, *args], timeout_s=120, log_path=tmp_path / f"{args[0]}.log")
    deadline = time.monotonic() + 60.0  # a loaded 2-core host takes its time to start rclpy
    while "publishing" not in proc.output() and time.monotonic() < deadline and proc.running():
        time.sleep(0.1)
    assert "publishing" in proc.output(), proc.output()
    return proc


def mode(client: MachineClient) -> int:
    return int(client.get("state").mode)


def test_a_fake_plant_error_on_diagnostics_or_a_fake_plant_state_does_not_fault_the_controller(
        machine, geometry, tmp_path):
    _, client = machine
    assert wait_settled(client, 30.0)
    assert mode(client) != ControllerMode.FAULT
    diagnostics = fake(tmp_path, "diagnostics", "fake_diagnostics")
    plant_state = fake(tmp_path, "plant_state", "fake_plant")
    try:
        # The fake ERROR is on /diagnostics (this client sees it) ...
        assert client.wait_for(lambda: (d := client.diagnostic("pkm_plant: axes")) is not None
                               and "fake" in d.message, 30.0)
        # ... and the fake PlantState in fault too, for longer than the controller's graph check.
        assert client.wait_for(lambda: (p := client.get("plant")) is not None and "fake" in p.reason, 30.0)
        time.sleep(2.0)
        states = client.since("state", time.monotonic() - 2.0)
        assert states and all(s.mode != ControllerMode.FAULT for s in states)
        # The controller still moves the machine.
        centre = geometry.workspace.center
        result = client.move(centre[0] + 0.05, centre[1], 0.0, feed=0.1, timeout_s=60.0)
        assert result.outcome == "arrived", result
    finally:
        diagnostics.stop()
        plant_state.stop()


def test_joint_commands_of_a_foreign_publisher_are_refused_and_it_is_named(machine, geometry, tmp_path):
    _, client = machine
    assert wait_settled(client, 30.0)
    joints = client.get("joints").position
    target = [joints[0] + 0.02, joints[1] - 0.02, joints[2] + 0.02]  # within travel, 20 mm away
    t0 = now_ns(client)
    intruder = fake(tmp_path, "joint_commands", "intruder", *(f"{v:.6f}" for v in target))
    try:
        def named() -> bool:
            plant = client.get("plant")
            return plant is not None and "/intruder" in plant.foreign_publishers and \
                plant.foreign_commands_refused > 0
        assert client.wait_for(named, 30.0), client.get("plant")
        time.sleep(1.0)
        # The plant did not move toward the intruder's target.
        assert max_joint_motion(client, t0) < 2.5 * ENCODER_M
        plant = client.get("plant")
        assert plant.controller == "/pkm_controller" and plant.state == plant.STATE_OK
        assert client.wait_for(lambda: (d := client.diagnostic("pkm_plant: command source")) is not None
                               and "/intruder" in d.message, 15.0)
        # The controller keeps control while the intruder publishes.
        centre = geometry.workspace.center
        result = client.move(centre[0] - 0.05, centre[1] + 0.05, 0.0, feed=0.1, timeout_s=60.0)
        assert result.outcome == "arrived", result
    finally:
        intruder.stop()
    # Up to 30 s: an intruder killed rather than stopped (a loaded host) leaves the graph only at
    # the end of its participant's 20 s lease (a CI run: still named after 15 s).
    assert client.wait_for(lambda: not client.get("plant").foreign_publishers, 30.0)


def _stamp_s(msg) -> float:
    return conversions.time_to_ns(msg.header.stamp) * 1e-9


def test_after_a_controller_following_error_fault_the_axes_stop_within_the_stopping_distance(
        machine, geometry):
    """The issue's failure: after a following-error fault of the controller the axes ran on
    68-140 mm through commands queued in the plant, then the plant faulted too. Here rho1 is
    stuck and the controller's following-error bound is 5 mm (the plant's stays 30 mm), so the
    controller faults first during a fast move; the other axes must stop within
    v^2 / (2 a) + v * period of where they were when the plant learnt of it, and the plant must
    not fault."""
    _, client = machine
    assert wait_settled(client, 30.0)
    centre = geometry.workspace.center
    try:
        start = client.move(centre[0] - 0.3, centre[1] - 0.2, 0.0, feed=0.2, timeout_s=60.0)
        assert start.outcome == "arrived", start
        # A long fast move; at full speed rho1 sticks (fault injection), so that the controller's
        # following error passes its 5 mm bound within a few periods, at speed.
        t_send = time.monotonic()
        client.send_setpoint(centre[0] + 0.4, centre[1] + 0.3, 0.0, feed=0.2)
        assert client.wait_for(lambda: max(abs(v) for v in client.get("joints").velocity) > 0.1, 30.0)
        assert client.set_parameters("pkm_plant", {"stuck_axis": 0})[0].successful
        assert client.wait_for(lambda: mode(client) == ControllerMode.FAULT, 30.0)
        assert "following error" in client.get("state").reason, client.get("state").reason
        assert wait_settled(client, 5.0)
        time.sleep(0.3)
        plant_states = client.since("plant", t_send)
        learnt = next((p for p in plant_states if "controller in fault" in p.reason), None)
        assert learnt is not None, [p.reason for p in plant_states]
        # The plant stopped for the controller's fault without faulting itself.
        assert all(p.state != p.STATE_FAULT for p in client.since("plant", t_send))
        t_learnt = _stamp_s(learnt)
        samples = [m for m in client.since("joints", t_send) if all(math.isfinite(v) for v in m.position)]
        # The last measurement before the period in which the plant learnt of the fault.
        before = [m for m in samples if _stamp_s(m) < t_learnt - 1e-6]
        assert before, "no joint state before the plant learnt of the fault"
        at_fault = before[-1]
        # A client on a loaded host can miss samples: the travel between its last sample and the
        # period in which the plant learnt of the fault, at that speed, is not the plant's.
        missed_s = max(0.0, t_learnt - _stamp_s(at_fault) - PERIOD_S)
        assert missed_s < 0.05, f"the client's last sample before the fault is {missed_s * 1e3:.1f} ms older"
        rest = samples[-1]
        accel = max(a.acceleration for a in geometry.joint_limits.axes) * DRIVE_HEADROOM
        for i in (1, 2):  # the axes that were moving (rho1 is stuck)
            v = abs(at_fault.velocity[i])
            travel = abs(rest.position[i] - at_fault.position[i])
            bound = v * v / (2.0 * accel) + v * (PERIOD_S + missed_s) + 2 * ENCODER_M
            assert travel <= bound, (f"rho{i + 1}: {travel * 1e3:.3f} mm after the fault at "
                                     f"{v:.3f} m/s, bound {bound * 1e3:.3f} mm")
        # It was at speed (nominally 0.1-0.14 m/s; on a starved host the fault came at 0.043 m/s).
        assert max(abs(v) for v in at_fault.velocity[1:]) > 0.02
    finally:
        client.set_parameters("pkm_plant", {"stuck_axis": -1})
        plant, controller = client.reset_faults()
    assert plant.success, plant.message
    assert controller.success, controller.message
    back = client.move(centre[0], centre[1], 0.0, timeout_s=60.0)
    assert back.outcome == "arrived", back
