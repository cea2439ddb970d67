"""The plant's command scheduler with a made-up clock (no ROS): commands applied at their due time
in order, late commands waited for, held past the extrapolation horizon, a stop when they end."""

from __future__ import annotations

import pytest

from pkm_controller import plant_core, plant_model
from pkm_controller.errors import ConfigError
from pkm_controller.kinematics import inverse_kinematics
from pkm_controller.machine import load_machine

GEOMETRY = load_machine(None)
START = inverse_kinematics(GEOMETRY, 0.0, 0.0, 0.0).joints
assert START is not None


def make(following_error_limit: float = 0.03, **config: float) -> plant_core.CommandScheduler:
    """A scheduler over the default machine's plant (30 mm following error bound, as the node's)."""
    model = plant_model.PlantModel(plant_model.PlantConfig.from_geometry(
        GEOMETRY, command_timeout_s=0.2, following_error_limit=following_error_limit), GEOMETRY, START)
    return plant_core.CommandScheduler(plant_core.SchedulerConfig(**config), model)  # type: ignore[arg-type]


def ramp(t: float, speed: float = 0.05) -> tuple[float, float, float]:
    return (START[0] + speed * t, START[1], START[2])


def test_commands_are_applied_at_their_due_time_and_tracked() -> None:
    scheduler = make()
    for k in range(1, 501):
        t = k * 0.002
        scheduler.push(t, ramp(t), (0.05, 0.0, 0.0))
        state = scheduler.update(t)
    assert scheduler.sim_t == pytest.approx(1.0)
    assert state.positions[0] == pytest.approx(ramp(1.0)[0], abs=5e-4)
    assert not state.faults and not state.stopping


def test_late_commands_are_waited_for_then_replayed_in_order() -> None:
    scheduler = make(input_wait_s=0.5)
    scheduler.push(0.002, ramp(0.002), (0.05, 0.0, 0.0))
    scheduler.update(0.002)
    # 100 ms with no command: the simulation waits (it does not run ahead of the newest command).
    state = scheduler.update(0.1)
    assert scheduler.sim_t == pytest.approx(0.002)
    # The delayed commands arrive in a burst and are applied at their own times.
    for k in range(2, 51):
        scheduler.push(k * 0.002, ramp(k * 0.002), (0.05, 0.0, 0.0))
    state = scheduler.update(0.1)
    assert scheduler.sim_t == pytest.approx(0.1)
    assert state.positions[0] == pytest.approx(ramp(0.1)[0], abs=5e-4)
    assert scheduler.queued == 0


def test_a_controller_gone_for_longer_than_the_wait_leaves_the_plant_in_real_time_and_stopped() -> None:
    scheduler = make(input_wait_s=0.05)
    for k in range(1, 101):
        scheduler.push(k * 0.002, ramp(k * 0.002), (0.05, 0.0, 0.0))
        scheduler.update(k * 0.002)
    for k in range(101, 501):  # the plant's loop goes on, no command comes
        state = scheduler.update(k * 0.002)
    assert scheduler.sim_t == pytest.approx(0.95)  # real time minus the wait
    for k in range(501, 751):
        state = scheduler.update(k * 0.002)
    assert state.stopping  # the model's command timeout: a controlled stop
    assert abs(state.velocities[0]) < 1e-6


def test_past_the_horizon_the_last_command_is_held_not_extrapolated() -> None:
    scheduler = make(extrapolation_horizon_s=0.01, input_wait_s=0.0)
    scheduler.push(0.002, ramp(0.002), (0.05, 0.0, 0.0))
    for k in range(1, 51):
        state = scheduler.update(k * 0.002)
    # Held at the command extrapolated by 10 ms, not by 98 ms.
    assert state.positions[0] == pytest.approx(ramp(0.012)[0], abs=2e-4)


def test_the_queue_is_bounded() -> None:
    scheduler = make(max_queue=10)
    for k in range(25):
        scheduler.push(10.0 + k, START, (0.0, 0.0, 0.0))
    assert scheduler.queued == 10 and scheduler.dropped == 15 and scheduler.commands == 25


@pytest.mark.parametrize("config", [{"extrapolation_horizon_s": -1.0}, {"input_wait_s": float("nan")},
                                    {"max_queue": 0}])
def test_invalid_configuration_raises(config: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        plant_core.SchedulerConfig(**config)  # type: ignore[arg-type]


# --- issue 9: no backlog after a fault --------------------------------------------------------

PERIOD = 0.002  # the plant's loop period (s)
SPEED = 0.3  # m/s on rho1, toward the middle of its travel
A_MAX = plant_model.PlantConfig.from_geometry(GEOMETRY).axes[0].max_acceleration


def stopping_bound(speed: float) -> float:
    """The issue's bound: stopping distance at the deceleration limit plus one period (m)."""
    return speed * speed / (2.0 * A_MAX) + speed * PERIOD


def ramp_at(t: float) -> tuple[float, float, float]:
    return (START[0] + SPEED * t, START[1], START[2])


def cruise(scheduler: plant_core.CommandScheduler, until_s: float, late_s: float,
           t0: float = 0.0) -> float:
    """Commands of a ramp at SPEED, one per period, each delivered late_s after it was due; the
    scheduler updated every period up to until_s. Returns the last update time."""
    t = t0
    k = round(t0 / PERIOD)
    while t < until_s - 1e-12:
        k += 1
        t = k * PERIOD
        due = t - late_s  # what arrives now was due late_s ago
        if due > 0.0:
            scheduler.push(due, ramp_at(due), (SPEED, 0.0, 0.0))
        scheduler.update(t)
    return t


def run_to_rest(scheduler: plant_core.CommandScheduler, t: float,
                limit_s: float = 2.0) -> tuple[float, float]:
    """Update every period until rho1 is at rest; returns (rest position of rho1, time)."""
    for _ in range(round(limit_s / PERIOD)):
        t += PERIOD
        state = scheduler.update(t)
        if abs(scheduler.model.axes[0].velocity) == 0.0 and state.stopping:
            return state.true_positions[0], t
    raise AssertionError("rho1 did not come to rest")


@pytest.mark.parametrize("input_wait_s", [0.1, 0.5])
def test_a_controller_fault_stops_the_axes_within_the_stopping_distance_not_through_the_queue(
        input_wait_s: float) -> None:
    """The issue's failure: commands queued 0.45 s ahead of the plant's simulation (it waits for
    late ones) were worked through after the controller faulted, 68-140 mm. Now the queue is
    dropped and the axes brake at the acceleration limit."""
    scheduler = make(input_wait_s=input_wait_s)
    # Commands published one period ahead of their due time, so that a long queue builds up ahead
    # of the simulation (the worst case: everything the controller sent is in the plant).
    for k in range(1, 600):
        scheduler.push(k * PERIOD, ramp_at(k * PERIOD), (SPEED, 0.0, 0.0))
    t = 0.0
    for _ in range(250):
        t += PERIOD
        state = scheduler.update(t)
    assert scheduler.queued > 300 and not state.stopping
    speed = abs(scheduler.model.axes[0].velocity)
    assert speed == pytest.approx(SPEED, rel=0.05)
    before = state.true_positions[0]
    scheduler.set_controller_fault("following error on rho2: 0.06 m > 0.05 m")
    rest, _ = run_to_rest(scheduler, t)
    assert abs(rest - before) <= stopping_bound(speed) + 1e-9
    assert scheduler.queued == 0 and scheduler.refused > 300
    assert scheduler.status().mode == plant_core.PlantMode.STOPPING
    assert "controller in fault" in scheduler.status().reason


def test_late_commands_of_a_lagging_simulation_are_dropped_on_a_controller_fault() -> None:
    """The simulation 0.45 s behind real time (old input_wait_s 0.5, commands arriving late): the
    fault the controller reports stops the axes at once, whatever is still queued or arrives."""
    scheduler = make(input_wait_s=0.5)
    t = cruise(scheduler, 0.8, late_s=0.45)
    assert 0.3 < t - scheduler.sim_t < 0.5
    speed = abs(scheduler.model.axes[0].velocity)
    before = scheduler.model.axes[0].position
    scheduler.set_controller_fault("following error")
    for k in range(1, 50):  # what the controller sent before its fault keeps arriving
        scheduler.push(t + k * PERIOD, ramp_at(t + k * PERIOD), (SPEED, 0.0, 0.0))
    rest, t_rest = run_to_rest(scheduler, t)
    assert abs(rest - before) <= stopping_bound(speed) + 1e-9
    assert scheduler.sim_t == pytest.approx(t_rest)  # real time again: nothing to wait for
    # The controller leaves its fault (reset, holding at the measured pose): tracking resumes.
    scheduler.set_controller_fault("")
    for k in range(1, 51):
        scheduler.push(t_rest + k * PERIOD, (rest, START[1], START[2]), (0.0, 0.0, 0.0))
        state = scheduler.update(t_rest + k * PERIOD)
    assert not state.stopping and not state.faults
    assert state.true_positions[0] == pytest.approx(rest, abs=1e-5)
    assert scheduler.status().mode == plant_core.PlantMode.OK


def test_a_plant_fault_stops_the_other_axes_within_the_stopping_distance() -> None:
    scheduler = make()
    model = scheduler.model
    # rho1 and rho3 ramp; rho2 is commanded a ramp while stuck, so it faults on its following error.
    t = 0.0
    fault_seen = None
    speed = 0.0
    before = 0.0
    for k in range(1, 1000):
        t = k * PERIOD
        if k == 100:
            model.set_faults(plant_model.FaultInjection(stuck_axis=1))
        scheduler.push(t, (START[0] + SPEED * t, START[1] + SPEED * t, START[2]), (SPEED, SPEED, 0.0))
        if fault_seen is None:
            speed, before = abs(model.axes[0].velocity), model.axes[0].position
        state = scheduler.update(t)
        if state.faults and fault_seen is None:
            fault_seen = t
        if fault_seen is not None and model.axes[0].velocity == 0.0:
            break
    assert fault_seen is not None and model.axes[0].velocity == 0.0
    assert speed == pytest.approx(SPEED, rel=0.05)
    assert abs(model.axes[0].position - before) <= stopping_bound(speed) + 1e-9
    status = scheduler.status()
    assert status.mode == plant_core.PlantMode.FAULT
    assert status.fault == plant_model.PlantFault.FOLLOWING_ERROR and status.faulted_axes == ("rho2",)
    assert "rho2" in status.reason
    # At rest the reference is where the axes are: once freed, the reset succeeds.
    model.set_faults(plant_model.FaultInjection())
    scheduler.update(t + PERIOD)
    ok, message = model.reset_faults()
    assert ok, message


def test_after_the_command_timeout_the_axes_stop_within_the_stopping_distance() -> None:
    scheduler = make(input_wait_s=0.1)
    t = cruise(scheduler, 0.5, late_s=0.0)
    # The controller goes silent: the plant waits input_wait_s, holds the extrapolated command,
    # then at the command timeout (0.2 s of plant time) brakes.
    timed_out = None
    for _ in range(500):
        speed, before = abs(scheduler.model.axes[0].velocity), scheduler.model.axes[0].position
        t += PERIOD
        state = scheduler.update(t)
        if state.stopping:
            timed_out = t
            break
    assert timed_out is not None
    rest, _ = run_to_rest(scheduler, t)
    assert abs(rest - before) <= stopping_bound(speed) + 1e-9
    assert scheduler.status().mode == plant_core.PlantMode.STOPPING


def test_stale_commands_only_the_newest_is_applied() -> None:
    scheduler = make(input_wait_s=0.1)
    scheduler.update(1.0)
    # 50 commands due between 0.2 and 0.3 s, taken at 1.0 s: stale. Only the last one counts; the
    # axis goes to it (0.2 mm steps: the older ones would have been passed on the way anyway).
    for k in range(50):
        scheduler.push(0.2 + k * PERIOD, (START[0] + 2e-4 * (k + 1), START[1], START[2]), (0.0, 0.0, 0.0))
    scheduler.update(1.0 + PERIOD)
    assert scheduler.stale_dropped == 49 and scheduler.queued == 0
    assert scheduler.sim_t == pytest.approx(1.0 + PERIOD - 0.1)  # the wait, no further behind
    for k in range(2, 76):
        state = scheduler.update(1.0 + k * PERIOD)
    assert state.true_positions[0] == pytest.approx(START[0] + 2e-4 * 50, abs=1e-5)



@pytest.mark.parametrize("stall_s", [0.15, 0.4, 1.0])
def test_commands_due_while_the_plant_itself_stalled_are_applied_in_order_not_jumped_to(
        stall_s: float) -> None:
    """A CI run: the plant's process alone descheduled mid-move while the controller's commands
    queued up for it; the scheduler held the last command, dropped the queue as stale and jumped to
    the newest one, v x stall at once: "following error 42.893 mm". A command due while the
    plant's loop was not running is not late: the stall's commands are applied at their times."""
    scheduler = make(input_wait_s=0.1)
    t = cruise(scheduler, 0.5, late_s=0.0)
    for k in range(1, round(stall_s / PERIOD) + 1):  # the plant is not running: they queue up
        due = t + k * PERIOD
        scheduler.push(due, ramp_at(due), (SPEED, 0.0, 0.0))
    t += stall_s
    state = scheduler.update(t)
    assert not state.faults and not state.stopping, state.faults
    assert scheduler.stale_dropped == 0 and scheduler.queued == 0
    assert scheduler.sim_t == pytest.approx(t)
    assert state.true_positions[0] == pytest.approx(ramp_at(t)[0], abs=1e-3)
    t = cruise(scheduler, t + 0.2, late_s=0.0, t0=t)
    assert not scheduler.update(t).faults


def test_after_its_own_stall_the_plant_waits_for_the_stalls_commands_at_most_its_command_timeout() -> None:
    """The controller gone during the plant's stall: nothing of the stall comes; the simulation
    waits at most the command timeout (0.2 s here) after the plant resumed, then runs in real
    time again and brakes on the command timeout."""
    scheduler = make(input_wait_s=0.1)
    t = cruise(scheduler, 0.5, late_s=0.0)
    t += 0.4
    scheduler.update(t)  # resumed: waits for the stall's commands
    assert scheduler.sim_t < t - 0.39
    for _ in range(round(0.2 / PERIOD) + 1):
        t += PERIOD
        state = scheduler.update(t)
    assert scheduler.sim_t == pytest.approx(t - 0.1)
    assert state.stopping  # the command timeout, in the simulation's time
    assert scheduler.stalls == 1


def test_a_stall_while_no_command_was_coming_does_not_hold_the_simulation_back() -> None:
    """A starting plant (no command admitted yet) stalled: nothing is due, so the simulation goes
    on in real time (frozen, its states' stamps stopped and a demo run latched "joint_states
    silent for 1.415 s")."""
    scheduler = make(input_wait_s=0.1)
    for k in range(1, 11):
        scheduler.update(k * PERIOD)
    scheduler.update(0.5)
    assert scheduler.sim_t == pytest.approx(0.4)  # real time minus the wait, as before
    assert scheduler.stalls == 0

def test_commands_late_while_the_plant_ran_are_still_stale() -> None:
    """The rule above is about the plant's own stall only: commands that arrive a stall late while
    the plant kept updating (a slow link) are stale, only the newest is applied."""
    scheduler = make(input_wait_s=0.1)
    t = cruise(scheduler, 0.5, late_s=0.0)
    for _ in range(200):  # 0.4 s without a command, the plant updating every period
        t += PERIOD
        scheduler.update(t)
    for k in range(1, 201):  # then those 0.4 s of commands in a burst
        due = t - 0.4 + k * PERIOD
        scheduler.push(due, (START[0] + SPEED * 0.5, START[1], START[2]), (0.0, 0.0, 0.0))
    scheduler.update(t + PERIOD)
    assert scheduler.stale_dropped >= 140

# --- one owner --------------------------------------------------------------------------------

def test_the_gate_admits_only_the_controllers_publisher_and_names_the_others() -> None:
    gate = plant_core.PublisherGate("/pkm_controller")
    real, intruder, impostor = b"\x01" * 16, b"\x02" * 16, b"\x03" * 16
    assert not gate.admit(real) and gate.unverified == 1  # before the graph showed it
    assert gate.update_graph([plant_core.Endpoint("/pkm_controller", real)])
    assert gate.owner == "/pkm_controller" and gate.foreign == ()
    assert gate.admit(real)
    assert gate.update_graph([plant_core.Endpoint("/pkm_controller", real),
                              plant_core.Endpoint("/intruder", intruder),
                              plant_core.Endpoint("/pkm_controller", impostor)])
    assert gate.admit(real) and not gate.admit(intruder) and not gate.admit(impostor)
    assert gate.refused == 2
    assert gate.foreign == ("/intruder", "/pkm_controller (a second publisher of that name)")
    assert not gate.update_graph([plant_core.Endpoint("/pkm_controller", impostor),
                                  plant_core.Endpoint("/pkm_controller", real),
                                  plant_core.Endpoint("/intruder", intruder)])  # order: no change
    # The controller restarts: its new endpoint is bound, the old one's samples are refused.
    assert gate.update_graph([plant_core.Endpoint("/pkm_controller", impostor)])
    assert gate.admit(impostor) and not gate.admit(real) and gate.foreign == ()
    assert gate.update_graph([]) and gate.owner == ""
    assert gate.admit(None)  # no GID readable: admitted (the graph report is all there is)
