"""The controller core stepped with a made-up clock, in one process, no ROS (as ros2_controllers'
JTC tests step update()): moves, the margin band, late and stale inputs, faults, every refusal."""

from __future__ import annotations

import itertools
import math

import pytest

from pkm_controller import controller_core, plant_core, safety
from pkm_controller.controller_core import (
    CommandKind,
    ControllerConfig,
    ControllerCore,
    ControllerInputs,
    ControllerMode,
    Feedback,
    WatchdogVerdict,
)
from pkm_controller.errors import ConfigError
from pkm_controller.kinematics import inverse_kinematics
from pkm_controller.machine import load_machine
from pkm_controller.safety import CommandStatus, WatchdogStatus
from sim_machine import BASE, SimulatedMachine, setpoint, trajectory_command

GEOMETRY = load_machine(None)


def within_limits(joints: tuple[float, float, float]) -> bool:
    limits = GEOMETRY.joint_limits
    assert limits is not None
    return all(a.lower <= q <= a.upper for a, q in zip(limits.axes, joints, strict=True))


def test_a_setpoint_arrives_on_a_straight_line_within_the_feed() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(setpoint(0.2, 0.1, 0.1, feed=0.1))
    assert machine.run_until_arrived(10.0)
    last = machine.states[-1]
    assert last.mode == ControllerMode.HOLD and last.status == CommandStatus.OK
    assert last.reference_tool == pytest.approx((0.2, 0.1, 0.1), abs=1e-6)
    assert max(abs(e) for e in last.error_joints) < 1e-4
    # Straight line in (x, y) and the feed respected (within one period's rounding).
    xy = [(s.reference_tool[0], s.reference_tool[1]) for s in machine.states]
    for x, y in xy:
        assert abs(y - 0.5 * x) < 1e-6
    speeds = [math.dist(a, b) / machine.period_s for a, b in itertools.pairwise(xy)]
    assert max(speeds) <= 0.1 * (1 + 1e-6)
    assert all(within_limits(s.reference_joints) for s in machine.states)


def test_the_first_command_is_answered_in_the_same_period() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    rest = machine.states[-1].reference_joints
    machine.send(setpoint(0.1, 0.0, 0.0, stamp_ns=machine.now_ns))
    state = machine.step()
    assert state is not None and state.last_command_stamp_ns == machine.now_ns - machine.period_ns
    assert state.mode == ControllerMode.SETPOINT
    assert state.reference_joints != rest  # the first joint command already moves


def test_the_watchdog_slows_and_halts_a_move_across_the_margin_band() -> None:
    # The goal is accepted by the controller (margin 0.21 > its halt threshold 0.03), but the
    # watchdog watches a stricter band: it slows the approach below 0.6 and halts at 0.45.
    strict = safety.WatchdogConfig(decelerate_threshold=0.6, halt_threshold=0.45)
    machine = SimulatedMachine(watchdog=strict)
    machine.run(0.05)
    machine.send(setpoint(0.0, 0.89, 0.0, feed=0.2))
    machine.run(8.0)
    commanded = [r for r in machine.reports if r.source == "commanded"]
    assert WatchdogStatus.DECELERATE_APPROACHING in [r.status for r in commanded]
    # The scale falls linearly to 0 at the halt threshold: the controller halts once it is below
    # MIN_SCALE (or at a HALT, whichever comes first).
    assert commanded[-1].status == WatchdogStatus.HALT or \
        commanded[-1].velocity_scale < controller_core.MIN_SCALE
    last = machine.states[-1]
    assert last.mode == ControllerMode.HALTED and last.status == CommandStatus.HALTED_BY_WATCHDOG
    assert "watchdog" in last.reason
    margin = safety.combined_margin(
        safety.inverse_kinematics(GEOMETRY, *last.reference_tool).margins,  # type: ignore[arg-type]
        GEOMETRY.thresholds)[0]
    assert strict.halt_threshold - 0.02 < margin < strict.decelerate_threshold
    # It slowed before halting: the speed in the decelerate band is below the feed.
    y = [s.reference_tool[1] for s in machine.states]
    speeds = [(b - a) / machine.period_s for a, b in itertools.pairwise(y)]
    assert max(speeds) == pytest.approx(0.2, rel=1e-3)
    assert 0.0 < speeds[-200] < 0.1 or speeds[-1] == 0.0
    # And it stays halted: no motion toward the band.
    before = machine.states[-1].reference_tool
    machine.run(0.5)
    assert machine.states[-1].reference_tool == pytest.approx(before, abs=1e-9)


def test_a_halt_lets_the_machine_move_away_again() -> None:
    strict = safety.WatchdogConfig(decelerate_threshold=0.6, halt_threshold=0.45)
    machine = SimulatedMachine(watchdog=strict)
    machine.run(0.05)
    machine.send(setpoint(0.0, 0.89, 0.0, feed=0.2))
    machine.run(8.0)
    assert machine.states[-1].mode == ControllerMode.HALTED
    # The watchdog's halt near the band is not latched (moving away is allowed, as MoveIt Servo).
    assert machine.states[-1].status == CommandStatus.HALTED_BY_WATCHDOG
    assert not machine.controller.latch.latched
    machine.send(setpoint(0.0, 0.0, 0.0, feed=0.2))
    assert machine.run_until_arrived(15.0)
    assert machine.states[-1].reference_tool == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_the_own_monitor_slows_the_approach_without_the_watchdog() -> None:
    # The watchdog allows full speed; the controller's own band (decelerate below 0.45) slows the
    # approach to a goal at margin 0.28 by itself (defence in depth).
    own = safety.WatchdogConfig(decelerate_threshold=0.45, halt_threshold=0.2)

    def speed_at(machine: SimulatedMachine, y_mark: float) -> float:
        y = [s.reference_tool[1] for s in machine.states]
        index = next(i for i, v in enumerate(y) if v >= y_mark)
        return (y[index] - y[index - 1]) / machine.period_s

    speeds = []
    for config in (safety.WatchdogConfig(), own):
        machine = SimulatedMachine(controller_watchdog=config)
        machine.run(0.05)
        machine.send(setpoint(0.0, 0.87, 0.0, feed=0.2))
        assert machine.run_until_arrived(10.0)
        speeds.append(speed_at(machine, 0.83))
    assert speeds[0] == pytest.approx(0.2, rel=1e-3)
    assert speeds[1] < 0.15


def test_a_trajectory_reaches_each_waypoint_no_earlier_than_its_time() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    t0 = machine.now_ns
    machine.send(trajectory_command([(1.0, 0.05, 0.0, 0.0, 0.1), (2.0, 0.05, 0.05, 0.0, 0.1)], stamp_ns=t0))
    assert machine.run_until_arrived(10.0)
    states = machine.states
    first_at = next(s.stamp_ns for s in states if s.reference_tool[1] > 1e-6)
    assert (first_at - t0) * 1e-9 >= 1.0 - 2 * machine.period_s  # waypoint 0 not reached before 1 s
    assert states[-1].reference_tool == pytest.approx((0.05, 0.05, 0.0), abs=1e-6)
    assert any(s.mode == ControllerMode.TRAJECTORY for s in states)


@pytest.mark.parametrize(("command", "status", "words"), [
    (setpoint(math.nan, 0.0, 0.0), CommandStatus.REFUSED_NON_FINITE, "not a finite"),
    (setpoint(0.0, 0.0, 0.0, frame_id="world"), CommandStatus.REFUSED_FRAME, "world"),
    (setpoint(0.0, 0.0, 0.0, frame_id=""), CommandStatus.REFUSED_FRAME, "empty frame_id"),
    (setpoint(0.9, 0.9, 0.0), CommandStatus.REFUSED_OUTSIDE_WORKSPACE, "outside the useful workspace"),
    (setpoint(0.0, 0.0, 1.2), CommandStatus.REFUSED_OUTSIDE_WORKSPACE, "beta range"),
    (setpoint(0.0, 0.936, 0.0), CommandStatus.REFUSED_SINGULARITY, "halt threshold"),
    (setpoint(0.0, 0.0, 0.0, feed=-1.0), CommandStatus.REFUSED_NON_FINITE, "feed_rate"),
    (trajectory_command([]), CommandStatus.REFUSED_EMPTY, "no waypoints"),
    (trajectory_command([(0.5, 0.1, 0.0, 0.0, 0.0), (1.0, 0.9, 0.9, 0.0, 0.0)]),
     CommandStatus.REFUSED_OUTSIDE_WORKSPACE, "waypoint 1"),
])
def test_each_refusal_holds_with_its_status_and_reason(command: controller_core.Command,
                                                       status: CommandStatus, words: str) -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(setpoint(0.1, 0.0, 0.0))
    machine.run(0.2)  # moving
    machine.send(command)
    state = machine.step()
    assert state is not None
    assert state.status == status and words in state.reason
    assert any(e.severity == "warning" and words in e.text for e in machine.events)
    machine.run(1.0)
    assert machine.states[-1].mode == ControllerMode.HOLD  # the move was stopped, not continued
    assert machine.states[-1].reference_tool[0] < 0.1 - 1e-3
    assert machine.controller.refusals == 1


def test_a_stale_command_is_refused_and_a_fresh_one_accepted() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(setpoint(0.1, 0.0, 0.0, stamp_ns=machine.now_ns - 10**9))
    state = machine.step()
    assert state is not None and state.status == CommandStatus.REFUSED_STALE and "old" in state.reason
    machine.send(setpoint(0.1, 0.0, 0.0, stamp_ns=machine.now_ns))
    state = machine.step()
    assert state is not None and state.status == CommandStatus.OK


def test_disabled_refuses_and_holds() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.controller.set_enabled(False)
    machine.send(setpoint(0.1, 0.0, 0.0))
    state = machine.step()
    assert state is not None and state.mode == ControllerMode.DISABLED
    assert state.status == CommandStatus.REFUSED_DISABLED


def test_a_late_period_catches_up_in_limiter_time_but_never_jumps() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(setpoint(0.2, 0.0, 0.0, feed=0.2))
    machine.run(0.5)
    before = machine.states[-1].reference_tool[0]
    machine.now_ns += 10 * machine.period_ns  # the loop was descheduled for 10 periods
    state = machine.step()
    assert state is not None
    # The reference caught up 10 ms at most (max_catch_up_s): at most 0.2 m/s x 12 ms.
    assert 0.0 < state.reference_tool[0] - before <= 0.2 * 0.012 + 1e-9



@pytest.mark.parametrize("stalled", ["plant", "controller"])
@pytest.mark.parametrize("stall_s", [0.1, 0.4])
def test_a_move_at_full_feed_rides_out_either_process_descheduled(stalled: str, stall_s: float) -> None:
    """A loaded host deschedules one node for a while mid-move (below the feedback timeout): the
    move goes on and arrives, nothing faults. A CI run's plant, stalled alone, faulted on
    "following error 42.893 mm" (its scheduler jumped over the stall's commands)."""
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(setpoint(0.2, 0.0, 0.0, feed=0.2))
    machine.run(0.3)
    assert _tool_speed(machine) == pytest.approx(0.2, rel=0.02)
    moving_from = len(machine.states)
    setattr(machine, f"{stalled}_running", False)
    machine.run(stall_s)
    setattr(machine, f"{stalled}_running", True)
    assert machine.run_until_arrived(3.0), machine.states[-1]
    assert not [state.reason for state in machine.states[moving_from:]
                if state.mode in (ControllerMode.FAULT, ControllerMode.HALTED)]
    assert machine.scheduler.status().mode == plant_core.PlantMode.OK, machine.scheduler.status()


def test_until_the_plant_takes_its_commands_the_controller_holds_a_move_and_latches_nothing() -> None:
    """A fresh machine's first move faulted ("following error -43.165 mm"): the plant had not yet
    verified the controller's publisher and dropped its commands, then jumped to the first one it
    took. Now the move is held (not latched, not refused) until the plant's state names the
    controller, and then goes."""
    machine = SimulatedMachine()
    machine.plant_serving = False
    machine.run(0.05)
    start = machine.states[-1].reference_tool
    machine.send(setpoint(0.1, 0.0, 0.0, feed=0.2))
    state = machine.run(0.5)
    assert state is not None and state.mode == ControllerMode.HALTED
    assert state.status == CommandStatus.HALTED_BY_WATCHDOG
    assert state.reason == controller_core.PLANT_NOT_SERVING
    assert state.reference_tool == start
    machine.plant_serving = True
    assert machine.run_until_arrived(3.0), machine.states[-1]
    assert machine.states[-1].reference_tool[0] == pytest.approx(0.1)

def _moving_machine(**overrides: object) -> SimulatedMachine:
    """A machine 0.3 s into a move toward x = 0.2 m at 0.2 m/s (at full speed by then)."""
    machine = SimulatedMachine(**overrides)  # type: ignore[arg-type]
    machine.run(0.05)
    machine.send(setpoint(0.2, 0.0, 0.0, feed=0.2))
    machine.run(0.3)
    return machine


def _tool_speed(machine: SimulatedMachine) -> float:
    a, b = machine.states[-2].reference_tool, machine.states[-1].reference_tool
    return math.dist(a, b) / machine.period_s


def _assert_latched(state: controller_core.ControllerState | None, words: str) -> None:
    assert state is not None
    assert state.mode == ControllerMode.HALTED and state.status == CommandStatus.REFUSED_HALTED, state
    assert words in state.reason and "refused until resume" in state.reason, state.reason


def test_a_halt_latches_until_resume_and_refuses_commands_meanwhile() -> None:
    # Issue 9: "./pkm halt lasts until the next setpoint".
    machine = _moving_machine()
    speed, x_at_halt = _tool_speed(machine), machine.states[-1].reference_tool[0]
    assert speed > 0.1
    assert "refused until resume" in machine.controller.halt()
    machine.run(0.5)
    _assert_latched(machine.states[-1], controller_core.HALT_BY_SERVICE)
    assert any(e.severity == "warning" and "latched" in e.text for e in machine.events)
    held = machine.states[-1].reference_tool
    # Decelerated at the limit (within the braking distance at max_accel) and stopped short.
    max_accel = machine.controller_config.limiter.max_accel
    assert 0.0 < held[0] - x_at_halt <= speed ** 2 / (2 * max_accel) * 1.05 + 1e-4
    assert held[0] < 0.2 - 1e-3
    # A setpoint while halted is refused with the reason, matched by its stamp; nothing moves.
    machine.send(setpoint(0.0, 0.1, 0.0, stamp_ns=machine.now_ns))
    state = machine.step()
    _assert_latched(state, controller_core.HALT_BY_SERVICE)
    assert state is not None and state.last_command_stamp_ns == machine.now_ns - machine.period_ns
    machine.send(trajectory_command([(0.0, 0.0, 0.1, 0.0, 0.1)]))
    machine.run(1.0)
    assert machine.states[-1].reference_tool == pytest.approx(held, abs=1e-12)
    # A second halt keeps the first reason.
    assert machine.controller.halt(controller_core.HALT_BY_CLIENT_INTERRUPT).startswith("already halted")
    # Resume clears it, the halted move is not continued, and the next setpoint is accepted.
    ok, message = machine.controller.resume()
    assert ok and "resumed" in message
    machine.run(0.5)
    state = machine.states[-1]
    assert (state.mode, state.status) == (ControllerMode.HOLD, CommandStatus.OK), state
    assert state.reference_tool == pytest.approx(held, abs=1e-12)
    assert machine.controller.resume() == (True, "not halted: nothing to resume")
    machine.send(setpoint(0.0, 0.1, 0.0))
    assert machine.run_until_arrived(10.0)


def test_an_interrupted_client_halt_names_the_interrupt() -> None:
    machine = _moving_machine()
    machine.controller.halt(controller_core.HALT_BY_CLIENT_INTERRUPT)
    machine.run(0.5)
    _assert_latched(machine.states[-1], "interrupted by the client (Ctrl-C)")
    assert _tool_speed(machine) == 0.0


def test_a_stale_feedback_halt_latches_and_the_old_goal_is_not_resumed() -> None:
    # Issue 9: "after a stale-feedback halt the controller resumed the old goal by itself".
    machine = _moving_machine()
    machine.deliver_feedback = False
    machine.run(machine.controller.config.feedback_timeout_s + 0.3)
    _assert_latched(machine.states[-1], "joint_states stale")
    ok, message = machine.controller.resume()
    assert not ok and "joint_states stale" in message  # not while the cause lasts
    machine.deliver_feedback = True
    machine.run(1.0)
    held = machine.states[-1].reference_tool
    _assert_latched(machine.states[-1], "joint_states stale")
    machine.run(1.0)
    assert machine.states[-1].reference_tool == pytest.approx(held, abs=1e-12)
    assert held[0] < 0.2 - 1e-3  # the old goal was dropped
    ok, _ = machine.controller.resume()
    assert ok
    machine.run(1.0)
    assert machine.states[-1].mode == ControllerMode.HOLD
    assert machine.states[-1].reference_tool == pytest.approx(held, abs=1e-12)
    machine.send(setpoint(0.2, 0.0, 0.0, feed=0.2))
    assert machine.run_until_arrived(10.0)


def _largest_difference(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Largest joint difference (m) of two joint triples."""
    return max(abs(p - q) for p, q in zip(a, b, strict=True))


def test_after_a_cut_link_the_reference_takes_the_measured_pose_so_nothing_moves_by_itself() -> None:
    # Issue 9, several hosts: the plant, cut off, stops on its own command timeout away from the
    # controller's decelerated reference; when the link returns the axes must not move to it.
    machine = _moving_machine()
    machine.deliver_feedback = False
    machine.deliver_commands = False
    machine.run(machine.controller.config.feedback_timeout_s + 0.5)
    assert machine.plant_state is not None
    cut_off = machine.plant_state.true_positions
    reference = machine.states[-1].reference_joints
    assert _largest_difference(cut_off, reference) > 1e-4  # they differ
    machine.deliver_feedback = True
    machine.deliver_commands = True
    machine.run(1.0)
    after = machine.plant_state.true_positions
    assert _largest_difference(after, cut_off) < 2.5e-6  # not one count
    last = machine.states[-1]
    assert last.reference_joints == pytest.approx(after, abs=2.5e-6)
    _assert_latched(last, "joint_states stale")
    assert any("joint feedback back" in e.text for e in machine.events)
    # Only the links were cut here: the same with the commands still flowing, which the
    # controller itself withholds while its feedback is stale.
    assert machine.controller.resume()[0]
    machine.send(setpoint(0.0, 0.0, 0.0, feed=0.2))
    assert machine.run_until_arrived(10.0)


def test_no_joint_command_goes_out_while_the_feedback_is_stale() -> None:
    machine = _moving_machine()
    machine.deliver_feedback = False  # the commands still reach the plant: only feedback is lost
    timeout = machine.controller.config.feedback_timeout_s
    machine.run(timeout + 0.5)
    stopped = machine.plant_state.true_positions if machine.plant_state else None
    assert stopped is not None
    machine.run(0.5)
    assert machine.plant_state is not None
    # Not commanded, the plant stopped on its command timeout and stays where it stopped.
    assert _largest_difference(machine.plant_state.true_positions, stopped) < 2.5e-6
    machine.deliver_feedback = True
    machine.run(1.0)
    assert _largest_difference(machine.plant_state.true_positions, stopped) < 2.5e-6
    _assert_latched(machine.states[-1], "joint_states stale")


def test_a_silent_watchdog_latches_a_halt_of_a_motion() -> None:
    machine = _moving_machine()
    machine.deliver_watchdog = False
    machine.run(1.0)
    _assert_latched(machine.states[-1], "watchdog silent")
    machine.deliver_watchdog = True
    machine.run(0.5)
    held = machine.states[-1].reference_tool
    _assert_latched(machine.states[-1], "watchdog silent")
    machine.run(0.5)
    assert machine.states[-1].reference_tool == pytest.approx(held, abs=1e-12)
    assert machine.controller.resume()[0]


def test_a_stale_input_at_rest_refuses_commands_while_it_lasts_and_latches_nothing() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    rest = machine.states[-1].reference_tool
    machine.deliver_watchdog = False
    machine.run(1.0)
    state = machine.states[-1]
    assert state.mode == ControllerMode.HALTED and "watchdog silent" in state.reason
    machine.send(setpoint(0.1, 0.0, 0.0))
    state = machine.step()
    assert state is not None and state.status == CommandStatus.REFUSED_HALTED
    assert "watchdog silent" in state.reason and "while it lasts" in state.reason
    machine.deliver_watchdog = True
    machine.run(0.5)
    # The refused setpoint does not run once the watchdog is back; nothing was latched.
    assert machine.states[-1].reference_tool == pytest.approx(rest, abs=1e-12)
    assert not machine.controller.latch.latched
    machine.send(setpoint(0.1, 0.0, 0.0))
    assert machine.run_until_arrived(10.0)


def test_a_watchdog_not_yet_heard_at_start_latches_nothing() -> None:
    machine = SimulatedMachine()
    machine.deliver_watchdog = False
    machine.run(1.0)
    machine.send(setpoint(0.1, 0.0, 0.0))
    state = machine.step()
    assert state is not None and state.status == CommandStatus.HALTED_BY_WATCHDOG  # accepted, waiting
    assert not machine.controller.latch.latched
    machine.deliver_watchdog = True
    assert machine.run_until_arrived(10.0)


def test_resume_is_refused_while_faulted_and_reset_clears_the_fault_and_the_halt() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.controller.halt()
    machine.now_ns += machine.period_ns
    outputs = machine.controller.update(machine.now_ns, ControllerInputs(plant_fault="axis rho2: stuck"))
    assert outputs.state is not None and outputs.state.mode == ControllerMode.FAULT
    ok, message = machine.controller.resume()
    assert not ok and "reset_faults" in message
    ok, _ = machine.controller.reset_faults()
    assert ok and not machine.controller.latch.latched
    state = machine.step()
    assert state is not None and (state.mode, state.status) == (ControllerMode.HOLD, CommandStatus.OK)
    machine.send(setpoint(0.1, 0.0, 0.0))
    assert machine.run_until_arrived(10.0)


def test_a_following_error_faults_and_the_command_takes_the_measured_position() -> None:
    machine = SimulatedMachine(following_error_limit=0.002, plant_following_error=1.0)
    machine.run(0.05)
    machine.model.set_faults(safety_faults(stuck_axis=0))
    machine.send(setpoint(0.2, 0.0, 0.0, feed=0.2))
    machine.run(1.0)
    last = machine.states[-1]
    assert last.mode == ControllerMode.FAULT and last.status == CommandStatus.FAULT
    assert "following error on rho1" in last.reason
    assert any(e.severity == "error" for e in machine.events)
    # Motion stopped: the reference holds where the machine was measured.
    held = last.reference_joints
    machine.run(0.5)
    assert machine.states[-1].reference_joints == pytest.approx(held, abs=1e-9)
    # Commands are refused while faulted; reset clears it.
    machine.send(setpoint(0.0, 0.1, 0.0))
    assert machine.step().status == CommandStatus.FAULT  # type: ignore[union-attr]
    machine.model.set_faults(safety_faults(stuck_axis=-1))
    ok, _ = machine.controller.reset_faults()
    assert ok and machine.step().mode == ControllerMode.HOLD  # type: ignore[union-attr]


def test_a_plant_fault_faults_the_controller() -> None:
    machine = SimulatedMachine()
    machine.run(0.05)
    outputs = machine.controller.update(machine.now_ns + machine.period_ns,
                                        ControllerInputs(plant_fault="axis rho2: following error"))
    assert outputs.state is not None and outputs.state.mode == ControllerMode.FAULT
    assert "plant fault: axis rho2" in outputs.state.reason


def test_nothing_is_commanded_before_the_first_feedback() -> None:
    geometry = GEOMETRY
    core = ControllerCore(ControllerConfig(), geometry, base_frame=BASE)
    out = core.update(10**18, ControllerInputs(commands=[setpoint(0.1, 0.0, 0.0)]))
    assert out.state is None and "no joint feedback" in out.events[0].text
    joints = inverse_kinematics(geometry, 0.0, 0.0, 0.0).joints
    assert joints is not None
    out = core.update(10**18 + 2_000_000, ControllerInputs(
        feedback=Feedback(10**18, joints), watchdog=WatchdogVerdict(0, 1.0, "ok")))
    assert out.state is not None and out.state.reference_joints == pytest.approx(joints)


def test_invalid_configuration_raises() -> None:
    with pytest.raises(ConfigError):
        ControllerConfig(period_s=0.0)
    with pytest.raises(ConfigError):
        ControllerConfig(period_s=0.001)  # the limiter's default period is 2 ms


def test_command_kinds_are_named() -> None:
    assert CommandKind.SETPOINT.value == "setpoint" and CommandKind.TRAJECTORY.value == "trajectory"


def test_modes_match_the_message_constants() -> None:
    from pkm_interfaces.msg import ControllerState

    for mode in ControllerMode:
        assert getattr(ControllerState, f"MODE_{mode.name}") == mode.value


def test_mode_labels_are_the_constant_names() -> None:
    for mode in ControllerMode:
        assert ControllerMode.label_of(mode.value) == mode.name
    assert ControllerMode.label_of(3) == "TRAJECTORY" and ControllerMode.label_of(6) == "6"


def safety_faults(stuck_axis: int) -> object:
    from pkm_controller.plant_model import FaultInjection

    return FaultInjection(stuck_axis=stuck_axis)


def test_a_plant_fault_reported_before_the_reset_does_not_fault_again_and_one_after_it_does() -> None:
    """A fresh-clone CI run: the plant reset, then the controller, and the plant's last state in
    fault, still in the controller's queue, faulted the next move at once."""
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.now_ns += machine.period_ns
    faulted_at = machine.now_ns
    outputs = machine.controller.update(faulted_at, ControllerInputs(plant_fault="axis rho1: following error",
                                                                     plant_fault_stamp_ns=faulted_at))
    assert outputs.state is not None and outputs.state.mode == ControllerMode.FAULT
    reset_at = faulted_at + 5 * machine.period_ns
    ok, _ = machine.controller.reset_faults(reset_at)
    assert ok
    # Taken after the reset, stamped before it: the fault the reset cleared.
    machine.now_ns = reset_at + machine.period_ns
    outputs = machine.controller.update(machine.now_ns, ControllerInputs(
        plant_fault="axis rho1: following error", plant_fault_stamp_ns=reset_at - machine.period_ns))
    assert outputs.state is not None and outputs.state.mode == ControllerMode.HOLD, outputs.state.reason
    machine.send(setpoint(0.1, 0.0, 0.0))
    assert machine.run_until_arrived(10.0)
    # A plant still in fault after the reset faults the controller again.
    machine.now_ns += machine.period_ns
    outputs = machine.controller.update(machine.now_ns, ControllerInputs(
        plant_fault="axis rho1: following error", plant_fault_stamp_ns=machine.now_ns))
    assert outputs.state is not None and outputs.state.mode == ControllerMode.FAULT
    assert "plant fault: axis rho1" in outputs.state.reason


def test_faults_cross_between_controller_and_plant_as_the_nodes_states_carry_them() -> None:
    """The simulated machine links the two faults as the nodes do: a controller fault stops the
    plant (queued commands dropped, axes braked to rest), a plant fault faults the controller."""
    # The controller's following error first: the plant hears of it and brakes to rest.
    machine = SimulatedMachine(following_error_limit=0.002, plant_following_error=1.0)
    machine.run(0.05)
    machine.send(setpoint(0.2, 0.0, 0.0, feed=0.2))
    machine.run(0.3)
    machine.model.set_faults(safety_faults(stuck_axis=0))
    for _ in range(500):
        if machine.step().mode == ControllerMode.FAULT:  # type: ignore[union-attr]
            break
    assert machine.states[-1].mode == ControllerMode.FAULT
    machine.step()
    assert machine.scheduler.controller_fault.startswith("following error on rho1")
    assert machine.plant_state is not None
    speed = max(abs(v) for v in machine.plant_state.velocities)
    brake = min(a.max_acceleration for a in machine.model.config.axes)
    machine.run(speed / brake + 0.05)
    assert machine.plant_state is not None and max(abs(v) for v in machine.plant_state.velocities) < 1e-6
    # The plant's following error first: the controller faults with the plant's reason.
    machine = SimulatedMachine(following_error_limit=1.0, plant_following_error=0.003)
    machine.run(0.05)
    machine.model.set_faults(safety_faults(stuck_axis=1))
    machine.send(setpoint(0.2, 0.1, 0.0, feed=0.2))
    machine.run(1.0)
    last = machine.states[-1]
    assert last.mode == ControllerMode.FAULT and last.reason.startswith("plant fault: axis rho2"), last.reason


def test_a_trajectory_that_starts_at_the_last_waypoint_continues_the_current_one() -> None:
    """`./pkm run` sends a long program in pieces, each starting at the last waypoint of the one
    before, while that one is executed: the controller appends it (every waypoint of the first
    is still visited) instead of replacing the current motion; any other trajectory replaces it."""
    corner = [(0.01 * i, 0.0, 0.0) for i in range(1, 6)] + [(0.05, 0.01 * i, 0.0) for i in range(1, 6)]
    first = [(1e-6 * i, x, y, b, 0.1) for i, (x, y, b) in enumerate(corner[:6])]
    second = [(1e-6 * i, x, y, b, 0.1) for i, (x, y, b) in enumerate(corner[5:])]
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(trajectory_command(first))
    machine.run(0.1)  # under way toward the first waypoints
    taken = len(machine.states)
    stamp_ns = machine.now_ns
    machine.send(trajectory_command(second, stamp_ns=stamp_ns))
    assert machine.run_until_arrived(20.0)
    after = machine.states[taken:]
    assert after[-1].last_command_stamp_ns == stamp_ns and after[-1].status == CommandStatus.OK
    visited = [i for i, (x, y, _) in enumerate(corner)
               if any(math.dist(s.reference_tool[:2], (x, y)) < 1e-9 for s in after)]
    assert visited == list(range(len(corner))), visited  # the first piece's waypoints too
    # A trajectory that starts elsewhere replaces the current one: the corner is cut.
    machine = SimulatedMachine()
    machine.run(0.05)
    machine.send(trajectory_command(first))
    machine.run(0.1)
    taken = len(machine.states)
    machine.send(trajectory_command(second[1:]))
    assert machine.run_until_arrived(20.0)
    assert not any(math.dist(s.reference_tool[:2], corner[5][:2]) < 1e-9 for s in machine.states[taken:])
