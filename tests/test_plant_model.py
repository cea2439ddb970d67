"""Unit tests of the simulated plant (plant_model.py), without ROS."""

from __future__ import annotations

import math
import random
import statistics
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pkm_controller import errors
from pkm_controller.kinematics import Geometry, direct_kinematics, inverse_kinematics
from pkm_controller.plant_model import FaultInjection, PlantConfig, PlantModel, PlantState

GEOMETRY = Geometry.paper_default()
HOME = inverse_kinematics(GEOMETRY, 0.0, 0.0, 0.0).joints
assert HOME is not None
DT = 0.001


def _plant(**overrides: object) -> PlantModel:
    return PlantModel(PlantConfig.from_geometry(GEOMETRY, **overrides), GEOMETRY, HOME)


def _hold(plant: PlantModel, positions: tuple[float, float, float], t0: float, duration: float,
          velocities: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> list[PlantState]:
    """Command the same positions every servo period for duration seconds from t0."""
    states = []
    n = round(duration / DT)
    for i in range(1, n + 1):
        t = t0 + i * DT
        plant.command(positions, velocities, t)
        states.append(plant.step(t))
    return states


def _check_dynamics(plant: PlantModel, states: list[PlantState]) -> None:
    """Velocity and acceleration limits of the true motion, and travel."""
    axes = plant.config.axes
    for a, b, c in zip(states, states[1:], states[2:], strict=False):
        for i, axis in enumerate(axes):
            v1 = (b.true_positions[i] - a.true_positions[i]) / DT
            v2 = (c.true_positions[i] - b.true_positions[i]) / DT
            assert abs(v2) <= axis.max_velocity * 1.001 + 1e-9
            assert abs(v2 - v1) / DT <= axis.max_acceleration * 1.001 + 1e-6
    for state in states:
        for i, axis in enumerate(axes):
            assert axis.lower <= state.true_positions[i] <= axis.upper


def test_from_geometry_and_validation() -> None:
    config = PlantConfig.from_geometry(GEOMETRY, drive_lag_s=0.002)
    assert GEOMETRY.joint_limits is not None
    for axis, limits, name in zip(config.axes, GEOMETRY.joint_limits.axes, ("rho1", "rho2", "rho3"),
                                  strict=True):
        assert (axis.name, axis.lower, axis.upper, axis.max_velocity) == (
            name, limits.lower, limits.upper, limits.velocity)
        assert axis.drive_lag_s == 0.002
    with pytest.raises(errors.ConfigError):
        PlantConfig.from_geometry(GEOMETRY, no_such_parameter=1.0)
    with pytest.raises(errors.ConfigError):
        PlantConfig.from_geometry(replace(GEOMETRY, joint_limits=None))
    with pytest.raises(errors.ConfigError):
        PlantConfig.from_geometry(GEOMETRY, period_s=0.0)
    with pytest.raises(errors.ConfigError):
        FaultInjection(stuck_axis=3)


def test_step_response_settles_within_limits() -> None:
    plant = _plant()
    plant.step(0.0)
    target = (HOME[0] + 0.002, HOME[1] - 0.001, HOME[2] + 0.003)
    states = _hold(plant, target, 0.0, 0.3)
    final = states[-1]
    assert not final.faults
    assert final.positions == pytest.approx(target, abs=2e-6)  # encoder resolution 1e-6
    assert max(abs(v) for v in final.velocities) < 1e-4
    # Settled within 0.1 s (gain 200 1/s, lag 5 ms): within 10 um of the target.
    at_100ms = states[99]
    assert at_100ms.true_positions == pytest.approx(target, abs=1e-5)
    _check_dynamics(plant, states)
    # The pose is the direct kinematics of the measured positions.
    fk = direct_kinematics(GEOMETRY, *final.positions)
    assert final.pose == fk.pose


def test_encoder_quantises_positions() -> None:
    plant = _plant(encoder_resolution=1e-4)
    plant.step(0.0)
    state = _hold(plant, (HOME[0] + 0.00123, HOME[1], HOME[2]), 0.0, 0.2)[-1]
    for p in state.positions:
        assert p / 1e-4 == pytest.approx(round(p / 1e-4), abs=1e-6)
    assert abs(state.positions[0] - state.true_positions[0]) <= 0.5e-4 + 1e-12


def test_ramp_tracking_with_feed_forward_keeps_a_small_following_error() -> None:
    plant = _plant()
    plant.step(0.0)
    v = 0.1  # m/s on rho1
    states = []
    for i in range(1, 400):
        t = i * DT
        plant.command((HOME[0] + v * t, HOME[1], HOME[2]), (v, 0.0, 0.0), t)
        states.append(plant.step(t))
    assert not plant.faulted
    assert abs(states[-1].following_errors[0]) < 1e-4
    _check_dynamics(plant, states)


def test_following_error_fault_names_the_axis_and_stops_all_axes() -> None:
    plant = _plant(faults=FaultInjection(stuck_axis=1))
    plant.step(0.0)
    states = []
    # A ramp on every axis: rho2 is stuck, so its following error grows past 5 mm.
    for i in range(1, 300):
        t = i * DT
        ramp = 0.05 * t
        plant.command((HOME[0] + ramp, HOME[1] + ramp, HOME[2] + ramp), (0.05, 0.05, 0.05), t)
        states.append(plant.step(t))
    assert plant.faulted
    names = [name for name, _ in plant.faults]
    assert names == ["rho2"]
    assert "following error" in plant.faults[0][1]
    fault_index = next(i for i, s in enumerate(states) if s.faults)
    assert states[fault_index].following_errors[1] == pytest.approx(0.005, abs=1e-4)
    assert states[-1].stopping
    # The others come to a controlled stop (within max deceleration) and hold.
    assert states[-1].velocities[0] == 0.0 and states[-1].velocities[2] == 0.0
    _check_dynamics(plant, states)
    # Reset is refused while the following error is beyond its bound (the ramp went on).
    ok, message = plant.reset_faults()
    assert not ok and "following error" in message
    # Free the axis, command where the axes are: the reset succeeds and tracking resumes.
    plant.set_faults(FaultInjection())
    here = states[-1].positions
    _hold(plant, here, 0.3, 0.01)
    ok, message = plant.reset_faults()
    assert ok and "rho2" in message
    assert not plant.faulted


def test_big_command_jump_faults_that_axis() -> None:
    plant = _plant()
    plant.step(0.0)
    states = _hold(plant, (HOME[0], HOME[1], HOME[2] + 0.05), 0.0, 0.1)
    assert [name for name, _ in plant.faults] == ["rho3"]
    _check_dynamics(plant, states)


def test_stale_commands_bring_a_controlled_stop_and_hold() -> None:
    plant = _plant()
    plant.step(0.0)
    v = 0.2
    t = 0.0
    for i in range(1, 301):
        t = i * DT
        plant.command((HOME[0] + v * t, HOME[1], HOME[2]), (v, 0.0, 0.0), t)
        plant.step(t)
    assert not plant.faulted
    states = []
    for i in range(1, 400):  # commands stop arriving
        states.append(plant.step(t + i * DT))
    timeout = plant.config.command_timeout_s
    before_timeout = [s for s in states if s.t - t <= timeout - DT]
    after = [s for s in states if s.t - t > timeout + DT]
    assert not any(s.stopping for s in before_timeout)
    assert all(s.stopping for s in after)
    assert states[-1].velocities == (0.0, 0.0, 0.0)
    assert not plant.faulted  # a stop for stale commands is not a fault
    _check_dynamics(plant, states)
    # Braking distance from the time the stop starts: v^2 / (2 a) plus the servo's lag.
    axis = plant.config.axes[0]
    start = after[0].true_positions[0]
    assert states[-1].true_positions[0] - start <= v * v / (2 * axis.max_acceleration) + v * 0.01
    assert states[-1].true_positions[0] == states[-2].true_positions[0]


def test_travel_limits_are_hard_stops_and_a_command_beyond_faults() -> None:
    plant = _plant()
    plant.step(0.0)
    upper = plant.config.axes[0].upper
    states = _hold(plant, (upper + 0.01, HOME[1], HOME[2]), 0.0, 1.0)
    assert plant.faulted
    assert plant.faults[0][0] == "rho1"
    assert "commanded beyond travel" in plant.faults[0][1]
    for state in states:
        assert state.true_positions[0] <= upper


def test_axis_stops_at_travel_end_when_the_position_loop_drives_it_there() -> None:
    # A command just inside travel with a velocity feed-forward that drives the axis outward.
    plant = _plant(following_error_limit=1.0)
    plant.step(0.0)
    lower = plant.config.axes[1].lower
    for i in range(1, 3000):
        t = i * DT
        plant.command((HOME[0], lower + 1e-4, HOME[2]), (0.0, -0.5, 0.0), t)
        state = plant.step(t)
        assert state.true_positions[1] >= lower


def test_efforts_satisfy_virtual_work_against_dk_finite_differences() -> None:
    rng = random.Random(7)
    load = (40.0, -25.0, 12.0)
    for _ in range(5):
        x, y, beta = rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(-0.5, 0.5)
        joints = inverse_kinematics(GEOMETRY, x, y, beta).joints
        assert joints is not None
        plant = PlantModel(PlantConfig.from_geometry(GEOMETRY, tool_load=load, encoder_resolution=0.0),
                           GEOMETRY, joints)
        tau = plant.step(0.0).efforts
        for _ in range(3):
            rho_dot = np.array([rng.uniform(-1, 1) for _ in range(3)])
            # t_dot from central differences of the direct kinematics (independent of J).
            eps = 1e-6
            plus = direct_kinematics(GEOMETRY, *(np.array(joints) + eps * rho_dot)).pose
            minus = direct_kinematics(GEOMETRY, *(np.array(joints) - eps * rho_dot)).pose
            assert plus is not None and minus is not None
            t_dot = (np.array(plus) - np.array(minus)) / (2 * eps)
            power_tool, power_joints = float(np.dot(load, t_dot)), float(np.dot(tau, rho_dot))
            assert power_tool == pytest.approx(power_joints, rel=1e-5, abs=1e-6)


def test_zero_load_gives_zero_effort() -> None:
    assert _plant().step(0.0).efforts == (0.0, 0.0, 0.0)


def test_lost_feedback_freezes_measurement_and_faults_on_motion() -> None:
    plant = _plant()
    plant.step(0.0)
    _hold(plant, HOME, 0.0, 0.05)
    plant.set_faults(FaultInjection(lost_feedback=True))
    states = []
    for i in range(1, 300):
        t = 0.05 + i * DT
        plant.command((HOME[0] + 0.05 * i * DT, HOME[1], HOME[2]), (0.05, 0.0, 0.0), t)
        states.append(plant.step(t))
    assert not states[0].feedback_valid
    assert states[0].positions == states[-1].positions  # frozen
    assert states[-1].true_positions[0] != states[0].true_positions[0] or plant.faulted
    assert plant.faulted and plant.faults[0][0] == "rho1"
    plant.set_faults(FaultInjection())
    assert plant.step(0.4).feedback_valid


def test_noise_has_the_injected_spread_and_is_seeded() -> None:
    def run(seed: int) -> list[float]:
        plant = _plant(faults=FaultInjection(noise_std=2e-5, seed=seed), encoder_resolution=0.0)
        plant.step(0.0)
        return [s.positions[0] for s in _hold(plant, HOME, 0.0, 0.5)]

    first = run(3)
    assert run(3) == first
    assert run(4) != first
    spread = statistics.pstdev(first[100:])
    assert 1.4e-5 < spread < 2.8e-5  # 2e-5 m injected; the servo reacts a little to its own noise


def test_a_long_gap_is_sub_stepped() -> None:
    one, many = _plant(), _plant()
    target = (HOME[0] + 0.001, HOME[1], HOME[2])
    for plant in (one, many):
        plant.step(0.0)
        plant.command(target, (0.0, 0.0, 0.0), 0.0)
    for i in range(1, 51):
        many.step(i * DT)
    state_one = one.step(0.05)
    assert state_one.true_positions == pytest.approx(many.step(0.05).true_positions, abs=1e-12)
    assert state_one.true_positions[0] != HOME[0]


def test_non_finite_commands_are_ignored() -> None:
    plant = _plant()
    plant.step(0.0)
    _hold(plant, HOME, 0.0, 0.01)
    plant.command((math.nan, HOME[1], HOME[2]), None, 0.011)
    state = plant.step(0.011)
    assert not plant.faulted
    assert state.true_positions == pytest.approx(HOME, abs=1e-9)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.3, 0.3),
                          st.floats(-1.0, 1.0), st.integers(1, 80)), min_size=1, max_size=6))
def test_random_commands_never_leave_travel_or_exceed_dynamics(
        commands: list[tuple[float, float, float, float, int]]) -> None:
    plant = _plant(following_error_limit=10.0)  # no fault stop: keep the axes moving
    plant.step(0.0)
    t = 0.0
    states = []
    for d1, d2, d3, velocity, periods in commands:
        target = (HOME[0] + d1, HOME[1] + d2, HOME[2] + d3)
        for _ in range(periods):
            t += DT
            plant.command(target, (velocity, -velocity, velocity), t)
            states.append(plant.step(t))
    _check_dynamics(plant, states)
