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


def make(**config: float) -> plant_core.CommandScheduler:
    model = plant_model.PlantModel(plant_model.PlantConfig.from_geometry(GEOMETRY, command_timeout_s=0.2),
                                   GEOMETRY, START)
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
    state = scheduler.update(1.0)
    assert scheduler.sim_t == pytest.approx(0.95)  # real time minus the wait
    state = scheduler.update(1.5)
    assert state.stopping  # the model's command timeout: a controlled stop
    assert abs(state.velocities[0]) < 1e-6


def test_past_the_horizon_the_last_command_is_held_not_extrapolated() -> None:
    scheduler = make(extrapolation_horizon_s=0.01, input_wait_s=0.0)
    scheduler.push(0.002, ramp(0.002), (0.05, 0.0, 0.0))
    scheduler.update(0.002)
    state = scheduler.update(0.1)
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
