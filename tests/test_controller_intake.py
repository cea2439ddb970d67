"""The controller's command intake stepped with a made-up clock (no ROS): a big trajectory is
checked a bounded slice per period while the current motion goes on, times must increase
strictly, and every refusal names its waypoint (refused_index)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import overload

import pytest

from pkm_controller.controller_core import Command, CommandKind, CommandPoint, ControllerMode
from pkm_controller.errors import ConfigError
from pkm_controller.safety import CommandStatus
from sim_machine import BASE, SimulatedMachine, setpoint, trajectory_command


class CountingPoints(Sequence[CommandPoint]):
    """Command points made on demand (as the node's PackedCommandPoints), recording how many the
    controller reads per period: the proof that its work per period is bounded."""

    def __init__(self, count: int, point: Callable[[int], CommandPoint]) -> None:
        self.count = count
        self.point = point
        self.reads: list[int] = []  # points read per access

    def __len__(self) -> int:
        return self.count

    @overload
    def __getitem__(self, index: int) -> CommandPoint: ...
    @overload
    def __getitem__(self, index: slice) -> list[CommandPoint]: ...

    def __getitem__(self, index: int | slice) -> CommandPoint | list[CommandPoint]:
        if isinstance(index, slice):
            indices = range(*index.indices(self.count))
            self.reads.append(len(indices))
            return [self.point(i) for i in indices]
        self.reads.append(1)
        return self.point(index % self.count)


def circle_point(i: int) -> CommandPoint:
    """Waypoint i of a circle of radius 50 mm around the centre, 1 ms apart."""
    angle = i * 1e-3
    return CommandPoint(0.05 * math.cos(angle) - 0.05, 0.05 * math.sin(angle), 0.0, 0.05, 1e-3 * (i + 1))


def moving_machine(**overrides: object) -> SimulatedMachine:
    """A machine moving toward (0.3, 0, 0) at 0.05 m/s (a 6 s move) when the test sends its
    command."""
    machine = SimulatedMachine(**overrides)
    machine.run(0.05)
    machine.send(setpoint(0.3, 0.0, 0.0, feed=0.05))
    machine.run(0.2)
    assert machine.states[-1].mode == ControllerMode.SETPOINT
    return machine


def test_a_100000_waypoint_trajectory_is_taken_over_many_periods_while_the_motion_goes_on() -> None:
    budget = 50
    machine = moving_machine(intake_points_per_period=budget)
    points = CountingPoints(100_000, circle_point)
    stamp = machine.now_ns
    machine.send(Command(CommandKind.TRAJECTORY, stamp, BASE, points))
    before = len(machine.states)
    periods = 0
    while machine.states[-1].last_command_stamp_ns != stamp:
        machine.step()
        periods += 1
        assert periods <= 100_000 // budget + 1, "the intake did not finish"
    assert periods == 100_000 // budget  # exactly ceil(N / budget) periods
    # Bounded work: no period read more than the budget of points (plus the last one, once).
    assert max(points.reads) <= budget and sum(points.reads) <= 100_000 + 2
    during = machine.states[before - 1:-1]
    # Meanwhile the setpoint's motion went on, continuously (no stop, no jump) ...
    assert all(s.mode == ControllerMode.SETPOINT and s.status == CommandStatus.OK for s in during)
    xs = [s.reference_tool[0] for s in during]
    steps = [b - a for a, b in itertools.pairwise(xs)]
    assert min(steps) > 0.0 and max(steps) <= 0.05 * machine.period_s * (1 + 1e-6)
    # ... and then the trajectory took over, with no jump either.
    last = machine.states[-1]
    assert last.status == CommandStatus.OK and last.refused_index == -1
    assert last.mode == ControllerMode.TRAJECTORY
    assert last.goal_tool == pytest.approx((circle_point(99_999).x, circle_point(99_999).y, 0.0))
    assert math.dist(last.reference_tool, during[-1].reference_tool) <= 0.2 * machine.period_s


def test_the_stamp_is_judged_at_arrival_not_after_the_intake() -> None:
    # 1000 points at 10 per period take 0.2 s; the stamp is 0.4 s old at arrival (timeout 0.5 s)
    # and 0.6 s old when the last point is checked: accepted.
    machine = moving_machine(intake_points_per_period=10)
    stamp = machine.now_ns + machine.period_ns - 400_000_000
    machine.send(Command(CommandKind.TRAJECTORY, stamp, BASE, CountingPoints(1000, circle_point)))
    machine.run(0.25)
    last = machine.states[-1]
    assert last.last_command_stamp_ns == stamp and last.status == CommandStatus.OK
    assert last.mode == ControllerMode.TRAJECTORY
    # A stale one is refused in its arrival period, before any point is read.
    points = CountingPoints(1000, circle_point)
    machine.send(Command(CommandKind.TRAJECTORY, machine.now_ns - 600_000_000, BASE, points))
    state = machine.step()
    assert state is not None and state.status == CommandStatus.REFUSED_STALE and points.reads == []


@pytest.mark.parametrize(("times", "index", "words"), [
    ([-0.5, 1.0, 2.0], 0, "time_from_start = -0.5 s is negative"),
    ([0.1, 0.2, 0.3, 0.3, 0.4], 3, "not after the previous waypoint's 0.3 s"),
    ([0.1, 0.2, 0.15], 2, "times must increase strictly"),
    ([0.0, 1e-9, 2e-9], -1, ""),  # time 0 first, then 1 ns apart: accepted
])
def test_waypoint_times_must_increase_strictly(times: list[float], index: int, words: str) -> None:
    machine = moving_machine()
    stamp = machine.now_ns
    machine.send(trajectory_command([(t, 0.01 * i, 0.0, 0.0, 0.0) for i, t in enumerate(times)],
                                    stamp_ns=stamp))
    state = machine.step()
    assert state is not None and state.last_command_stamp_ns == stamp
    if index < 0:
        assert state.status == CommandStatus.OK and state.refused_index == -1
        return
    assert state.status == CommandStatus.REFUSED_TIMING
    assert state.refused_index == index and state.reason.startswith(f"waypoint {index}: ")
    assert words in state.reason
    machine.run(1.0)
    assert machine.states[-1].mode == ControllerMode.HOLD  # the refusal stopped the move


def test_a_refusal_deep_in_a_big_trajectory_names_its_waypoint() -> None:
    machine = moving_machine(intake_points_per_period=50)

    def point(i: int) -> CommandPoint:
        if i == 1234:
            return CommandPoint(0.9, 0.9, 0.0, 0.0, 1e-3 * (i + 1))  # outside the workspace
        if i == 4321:
            return CommandPoint(0.0, 0.0, 0.0, 0.0, 0.0)  # time goes back
        return circle_point(i)

    stamp = machine.now_ns
    machine.send(Command(CommandKind.TRAJECTORY, stamp, BASE, CountingPoints(10_000, point)))
    for _ in range(1234 // 50):
        state = machine.step()
        assert state is not None and state.last_command_stamp_ns != stamp  # still in intake
    state = machine.step()
    assert state is not None and state.last_command_stamp_ns == stamp
    assert state.status == CommandStatus.REFUSED_OUTSIDE_WORKSPACE and state.refused_index == 1234
    assert state.reason.startswith("waypoint 1234: ")


def test_an_empty_trajectory_has_its_own_status() -> None:
    machine = moving_machine()
    machine.send(trajectory_command([]))
    state = machine.step()
    assert state is not None and state.status == CommandStatus.REFUSED_EMPTY
    assert "no waypoints" in state.reason and state.refused_index == -1


def test_a_trajectory_over_the_limit_is_refused_naming_the_limit() -> None:
    machine = moving_machine(max_trajectory_points=1000)
    points = CountingPoints(1001, circle_point)
    machine.send(Command(CommandKind.TRAJECTORY, 0, BASE, points))
    state = machine.step()
    assert state is not None and state.status == CommandStatus.REFUSED_TOO_LARGE
    assert "1001 waypoints" in state.reason and "max_trajectory_points = 1000" in state.reason
    assert points.reads == [] and state.refused_index == -1
    machine.send(Command(CommandKind.TRAJECTORY, 0, BASE, CountingPoints(1000, circle_point)))
    machine.run(0.1)
    assert machine.states[-1].status == CommandStatus.OK


def test_a_new_command_replaces_one_in_intake_and_a_halt_refuses_it() -> None:
    machine = moving_machine(intake_points_per_period=10)
    machine.send(Command(CommandKind.TRAJECTORY, 0, BASE, CountingPoints(1000, circle_point)))
    machine.run(0.02)
    assert machine.controller.intake_progress() == (100, 1000)
    stamp = machine.now_ns
    machine.send(setpoint(0.0, 0.05, 0.0, stamp_ns=stamp))
    state = machine.step()
    assert state is not None and state.last_command_stamp_ns == stamp
    assert state.mode == ControllerMode.SETPOINT
    assert machine.controller.intake_progress() is None
    pending = stamp + 1
    machine.send(Command(CommandKind.TRAJECTORY, pending, BASE, CountingPoints(1000, circle_point)))
    machine.run(0.02)
    machine.controller.halt()
    machine.run(1.0)
    assert machine.controller.intake_progress() is None
    # The trajectory never started: the machine came to rest where the halt stopped it, and its
    # sender is told (REFUSED_HALTED on its stamp).
    last = machine.states[-1]
    assert last.last_command_stamp_ns == pending and last.status == CommandStatus.REFUSED_HALTED
    assert "halt requested" in last.reason and last.goal_tool != pytest.approx((-0.05, 0.0, 0.0))
    assert last.reference_tool == machine.states[-100].reference_tool


def test_disabling_during_the_intake_refuses_the_trajectory() -> None:
    machine = moving_machine(intake_points_per_period=10)
    stamp = machine.now_ns
    machine.send(Command(CommandKind.TRAJECTORY, stamp, BASE, CountingPoints(1000, circle_point)))
    machine.run(0.02)
    machine.controller.set_enabled(False)
    state = machine.step()
    assert state is not None and state.last_command_stamp_ns == stamp
    assert state.status == CommandStatus.REFUSED_DISABLED


def test_waypoint_times_count_from_arrival() -> None:
    # 500 points at 10 per period: 0.1 s of intake; waypoint 0 is due 0.5 s after arrival.
    machine = SimulatedMachine(intake_points_per_period=10)
    machine.run(0.05)
    arrival = machine.now_ns + machine.period_ns
    points = [(0.5 + 1e-3 * i, 0.02 + 1e-5 * i, 0.0, 0.0, 0.1) for i in range(500)]
    machine.send(trajectory_command(points, stamp_ns=arrival))
    machine.run(2.0)
    first_at = next(s.stamp_ns for s in machine.states if s.reference_tool[0] > 0.02 - 1e-6)
    assert 0.5 - 2 * machine.period_s <= (first_at - arrival) * 1e-9 <= 0.6


def test_intake_configuration_is_checked() -> None:
    with pytest.raises(ConfigError, match="intake_points_per_period"):
        SimulatedMachine(intake_points_per_period=0)
    with pytest.raises(ConfigError, match="max_trajectory_points"):
        SimulatedMachine(max_trajectory_points=0)
