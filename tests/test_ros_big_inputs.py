"""Big inputs to a live machine over real DDS (plant, controller, watchdog in three processes):
a 100 000-waypoint ToolTrajectory is taken while the controller keeps publishing its state, one
over max_trajectory_points is refused as too large, and the machine stays responsive.
Behaviour only: the loop's period figures are bench/bench_big_inputs.py's."""

from __future__ import annotations

import math
import time

import pytest

from pkm_controller import cdr, conversions, topics
from pkm_controller.controller_core import ControllerMode
from pkm_controller.safety import CommandStatus
from ros_client import MachineClient, start_machine, stop_machine, wait_settled

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STEP_CPU_BOUND_S = 0.02
"""Most CPU time (s) one control period's step may use, by the loop thread's own clock, over an
intake of 100 000 waypoints: 10 periods at 500 Hz. Before the intake existed the step that took
such a trajectory ran for 2-6 s. The loop thread's CPU time is what the step did, not how long the
host kept it from a core (a wall-clock bound on the state's stamp gaps failed in a CI run whose
host took the cores away for 1.1 s); the period figures are bench/bench_big_inputs.py's."""


@pytest.fixture(scope="module")
def machine(tmp_path_factory):
    procs = start_machine(tmp_path_factory.mktemp("big_inputs"))
    client = MachineClient("test_big_inputs", history=60_000)
    try:
        assert client.wait_ready(30.0), "machine did not come up: " + " | ".join(
            p.output()[-400:] for p in procs.values())
        yield client
    finally:
        client.close()
        stop_machine(procs)


def _send_raw_trajectory(client: MachineClient, count: int, *, stamped: bool = True) -> int:
    """Publish a ToolTrajectory of `count` waypoints on a small circle around the centre (1 us
    apart, as ./pkm run spaces them) as CDR bytes; returns its stamp (ns; 0 = "now")."""
    points = [(1000 * (i + 1), 0.01 * math.cos(i * 1e-4) - 0.01, 0.01 * math.sin(i * 1e-4), 0.0, 0.05)
              for i in range(count)]
    stamp_ns = int(client.node.get_clock().now().nanoseconds) if stamped else 0
    client._wait_matched(client.trajectory_pub, topics.TOOL_TRAJECTORY.name)
    client.trajectory_pub.publish(cdr.encode_tool_trajectory(stamp_ns, topics.BASE_FRAME, points))
    return stamp_ns


def _answered(client: MachineClient, stamp_ns: int):
    state = client.get("state")
    if state is not None and conversions.time_to_ns(state.last_command_stamp) == stamp_ns:
        return state
    return None


def _intake_diagnostics(client: MachineClient) -> str:
    """The controller's own account of its intake (its "command" diagnostics), for a failure."""
    status = client.diagnostics.get(topics.CONTROLLER_COMMAND_STATUS)
    return "no diagnostics" if status is None else repr([(kv.key, kv.value) for kv in status.values])


def _max_step_cpu_s(client: MachineClient, after_ns: int) -> float | None:
    """The controller's most CPU-hungry step since its start (s), from a loop diagnostic stamped
    after after_ns (ns); None until one came."""
    status, stamp = client.diagnostic_with_stamp(topics.CONTROLLER_LOOP_STATUS)
    if status is None or conversions.time_to_ns(stamp) <= after_ns:
        return None
    value = next((kv.value for kv in status.values if kv.key == topics.MAX_STEP_CPU_KEY), None)
    return None if value is None else float(value)


def test_a_100000_waypoint_trajectory_is_taken_while_the_loop_keeps_running(machine):
    client = machine
    assert wait_settled(client)
    # A stamped command first, so that the answer to the zero-stamped trajectory below shows as a
    # change of last_command_stamp. The trajectory's stamp is zero ("now"): its 4 MB took 2.3 s
    # from publish to the controller's take here under a load average of 25, and a stamped one
    # was (rightly) refused as stale at arrival; the transport is not what this test is about.
    assert client.wait_for(lambda: client.get("state").mode != ControllerMode.HALTED, 30.0), \
        client.get("state").reason  # the watchdog's first verdicts (start-up on a loaded host)
    result = client.move(0.01, 0.01, 0.0, feed=0.1, timeout_s=30.0)
    assert result.outcome == "arrived", result
    t0 = time.monotonic()
    stamp_ns = _send_raw_trajectory(client, 100_000, stamped=False)
    # 100 000 / 50 points per period = 2000 periods: 4 s at 500 Hz on a quiet host; allow a load.
    assert client.wait_for(lambda: _answered(client, stamp_ns) is not None, 120.0), (
        client.get("state"), _intake_diagnostics(client))
    state = _answered(client, stamp_ns)
    assert state.status == CommandStatus.OK and state.refused_index == -1, state.reason
    assert state.mode in (ControllerMode.TRAJECTORY, ControllerMode.HALTED), state
    # The loop ran on through the intake: states kept coming, and no step did the intake's work
    # at once (the largest step since the start, read from a report made after the acceptance).
    assert len(client.since("state", t0)) > 100
    answered_ns = conversions.time_to_ns(state.header.stamp)
    assert client.wait_for(lambda: _max_step_cpu_s(client, answered_ns) is not None, 10.0)
    step_cpu_s = _max_step_cpu_s(client, answered_ns)
    loop_status = client.diagnostic(topics.CONTROLLER_LOOP_STATUS)
    assert step_cpu_s is not None and step_cpu_s < STEP_CPU_BOUND_S, (
        f"a step used {step_cpu_s} s of CPU; loop: {[(kv.key, kv.value) for kv in loop_status.values]}; "
        f"intake: {_intake_diagnostics(client)}")
    # Still responsive: a setpoint replaces the long trajectory and arrives.
    result = client.move(0.01, 0.0, 0.0, feed=0.1, timeout_s=30.0)
    assert result.outcome == "arrived", result


def test_a_trajectory_over_the_limit_is_refused_as_too_large(machine):
    client = machine
    stamp_ns = _send_raw_trajectory(client, 100_001)
    assert client.wait_for(lambda: _answered(client, stamp_ns) is not None, 30.0), client.get("state")
    state = _answered(client, stamp_ns)
    assert state.status == CommandStatus.REFUSED_TOO_LARGE, state
    assert "max_trajectory_points = 100000" in state.reason and state.refused_index == -1
