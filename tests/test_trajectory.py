"""Unit tests of the Cartesian limiter (trajectory.py), without ROS."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pkm_controller import errors
from pkm_controller.kinematics import Geometry, JointLimits, Status, inverse_kinematics
from pkm_controller.safety import CommandStatus
from pkm_controller.trajectory import CartesianLimiter, LimiterConfig, LimiterStep, Waypoint

GEOMETRY = Geometry.paper_default()
CONFIG = LimiterConfig()
# Discretisation tolerance on every limit (the brief allows a few %).
TOL = 1.03


def _in_square(u: float, v: float, beta_fraction: float,
               geometry: Geometry = GEOMETRY) -> tuple[float, float, float]:
    """A pose from square coordinates u, v in [-1, 1] and a beta fraction in [-1, 1]."""
    ws = geometry.workspace
    assert ws is not None
    half = 0.5 * ws.side * 0.95
    c, s = math.cos(ws.angle), math.sin(ws.angle)
    lo, hi = geometry.beta_range
    beta = 0.5 * (lo + hi) + 0.5 * (hi - lo) * 0.95 * beta_fraction
    return (ws.center[0] + half * (u * c - v * s), ws.center[1] + half * (u * s + v * c), beta)


def _run(limiter: CartesianLimiter, max_steps: int, scale: float = 1.0) -> list[LimiterStep]:
    steps = []
    for _ in range(max_steps):
        step = limiter.step(scale)
        steps.append(step)
        if step.arrived:
            break
    return steps


def _check_limits(steps: list[LimiterStep], config: LimiterConfig, geometry: Geometry, feed: float,
                  previous: LimiterStep | None = None) -> None:
    """Every limit of the brief, checked from the returned poses and joints by finite differences."""
    assert geometry.joint_limits is not None
    axes = geometry.joint_limits.axes
    dt = config.period_s
    prev = previous
    prev_v: tuple[float, ...] | None = None
    prev_jv: tuple[float, ...] | None = None
    for step in steps:
        # Every pose has valid IK and the reported joints are that IK.
        ik = inverse_kinematics(geometry, *step.pose)
        assert ik.status == Status.OK and ik.joints is not None
        assert step.joints == pytest.approx(ik.joints, abs=1e-12)
        for axis, rho in zip(axes, step.joints, strict=True):
            assert axis.lower <= rho <= axis.upper
        if prev is not None:
            v = tuple((a - b) / dt for a, b in zip(step.pose, prev.pose, strict=True))
            jv = tuple((a - b) / dt for a, b in zip(step.joints, prev.joints, strict=True))
            assert math.hypot(v[0], v[1]) <= feed * TOL + 1e-9
            assert abs(v[2]) <= config.max_beta_rate * TOL + 1e-9
            for axis, value in zip(axes, jv, strict=True):
                assert abs(value) <= axis.velocity * TOL + 1e-9
            if prev_v is not None and prev_jv is not None:
                a = tuple((p - q) / dt for p, q in zip(v, prev_v, strict=True))
                assert math.hypot(a[0], a[1]) <= config.max_accel * TOL + 1e-6
                assert abs(a[2]) <= config.max_beta_accel * TOL + 1e-6
                for axis, p, q in zip(axes, jv, prev_jv, strict=True):
                    assert abs((p - q) / dt) <= axis.acceleration * TOL + 1e-6
            prev_v, prev_jv = v, jv
        prev = step


def test_config_validation() -> None:
    with pytest.raises(errors.ConfigError):
        LimiterConfig(max_feed=0.0)
    with pytest.raises(errors.ConfigError):
        LimiterConfig(period_s=math.nan)
    with pytest.raises(errors.ConfigError):
        LimiterConfig(default_feed=0.5, max_feed=0.2)


def test_straight_trapezoidal_move_arrives_within_limits() -> None:
    start, goal = _in_square(-1, -1, -1), _in_square(1, 0.5, 1)
    limiter = CartesianLimiter(CONFIG, GEOMETRY, start)
    limiter.set_goal(*goal, feed=0.15)
    steps = _run(limiter, 20000)
    assert steps[-1].arrived and steps[-1].pose == pytest.approx(goal, abs=1e-9)
    assert steps[-1].status == CommandStatus.OK
    _check_limits(steps, CONFIG, GEOMETRY, 0.15)
    # Straight line in (x, y, beta): every pose is start + s (goal - start) for one s in [0, 1].
    delta = [g - s for g, s in zip(goal, start, strict=True)]
    norm2 = sum(d * d for d in delta)
    for step in steps:
        s = sum((p - q) * d for p, q, d in zip(step.pose, start, delta, strict=True)) / norm2
        assert -1e-9 <= s <= 1 + 1e-9
        on_line = [q + s * d for q, d in zip(start, delta, strict=True)]
        assert step.pose == pytest.approx(on_line, abs=1e-9)
    # The time-optimal trapezoid in the line parameter s in [0, 1] (x-y at the feed, beta at
    # most max_beta_rate * feed / max_feed): the limiter is close to it.
    d_xy, d_b = math.hypot(delta[0], delta[1]), abs(delta[2])
    s_speed = min(0.15 / d_xy, CONFIG.max_beta_rate * 0.15 / CONFIG.max_feed / d_b)
    s_accel = min(CONFIG.max_accel / d_xy, CONFIG.max_beta_accel / d_b)
    assert s_speed * s_speed / s_accel < 1.0  # long enough for a cruise phase
    optimal = 1.0 / s_speed + s_speed / s_accel
    assert optimal <= steps[-1].t <= optimal * 1.1 + 0.05
    s_dots = [math.hypot(st.velocity[0], st.velocity[1]) / d_xy for st in steps]
    assert max(s_dots) == pytest.approx(s_speed, rel=0.01)


def test_reference_starts_from_rest_without_a_jump() -> None:
    start = _in_square(0, 0, 0)
    limiter = CartesianLimiter(CONFIG, GEOMETRY, start)
    limiter.set_goal(*_in_square(1, 1, 1), feed=0.2)
    first = limiter.step()
    # One period of the acceleration limit from rest: at most a dt^2 (explicit integration).
    dt = CONFIG.period_s
    assert math.dist(first.pose[:2], start[:2]) <= CONFIG.max_accel * dt * dt * (1 + 1e-9)
    assert abs(first.pose[2] - start[2]) <= CONFIG.max_beta_accel * dt * dt * (1 + 1e-9)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1),
                          st.one_of(st.just(0.0), st.floats(0.02, 0.2)), st.integers(0, 400)),
                min_size=1, max_size=3))
def test_random_goal_jumps_respect_limits_and_arrive(
        jumps: list[tuple[float, float, float, float, int]]) -> None:
    limiter = CartesianLimiter(CONFIG, GEOMETRY, _in_square(0, 0, 0))
    steps: list[LimiterStep] = []
    feeds = []
    for u, v, b, feed, steps_before_next in jumps:
        limiter.set_goal(*_in_square(u, v, b), feed=feed)
        feeds.append(feed if feed > 0 else CONFIG.default_feed)
        steps.extend(_run(limiter, steps_before_next))
    steps.extend(_run(limiter, 20000))
    assert steps[-1].arrived
    assert steps[-1].pose == pytest.approx(_in_square(*jumps[-1][:3]), abs=1e-9)
    # While the goal changes mid-move the speed may still be the earlier, higher feed.
    _check_limits(steps, CONFIG, GEOMETRY, max(feeds))


def _slow_joint_geometry(velocity: float, acceleration: float) -> Geometry:
    assert GEOMETRY.joint_limits is not None
    axes = tuple(replace(a, velocity=velocity, acceleration=acceleration) for a in GEOMETRY.joint_limits.axes)
    return replace(GEOMETRY, joint_limits=JointLimits((axes[0], axes[1], axes[2])))


def test_joint_limits_bind_and_are_respected() -> None:
    geometry = _slow_joint_geometry(0.08, 0.4)
    limiter = CartesianLimiter(CONFIG, geometry, _in_square(-1, -1, -1, geometry))
    limiter.set_goal(*_in_square(0.2, 0.2, 0.5, geometry), feed=0.2)
    steps = _run(limiter, 20000)
    assert steps[-1].arrived
    _check_limits(steps, CONFIG, geometry, 0.2)
    fastest = max(max(abs(v) for v in st.joint_velocities) for st in steps)
    assert fastest == pytest.approx(0.08, rel=0.1)  # the limit binds (it is not just far away)


def test_hold_stops_within_the_braking_distance_and_stays() -> None:
    limiter = CartesianLimiter(CONFIG, GEOMETRY, _in_square(-1, 0, 0))
    limiter.set_goal(*_in_square(1, 0, 0), feed=0.2)
    for _ in range(300):  # 0.6 s: at cruise (0.2 m/s reached after 0.2 s)
        step = limiter.step()
    speed = math.hypot(step.velocity[0], step.velocity[1])
    assert speed == pytest.approx(0.2, rel=1e-6)
    at_hold = step.pose
    limiter.hold()
    steps = [limiter.step() for _ in range(400)]
    braking = speed ** 2 / (2 * CONFIG.max_accel)
    stop = steps[-1].pose
    assert math.dist(stop, at_hold) <= braking * 1.02 + 1e-4
    assert steps[-1].velocity == (0.0, 0.0, 0.0)
    assert limiter.step().pose == stop
    assert not steps[-1].arrived  # a hold is not an arrival at the goal
    _check_limits(steps, CONFIG, GEOMETRY, 0.2, previous=step)


def test_velocity_scale_zero_halts_within_braking_distance_and_resumes() -> None:
    goal = _in_square(1, 0, 0)
    limiter = CartesianLimiter(CONFIG, GEOMETRY, _in_square(-1, 0, 0))
    limiter.set_goal(*goal, feed=0.2)
    for _ in range(300):
        step = limiter.step()
    before = step
    halted = [limiter.step(0.0) for _ in range(300)]
    assert halted[-1].velocity == (0.0, 0.0, 0.0)
    assert halted[-1].status == CommandStatus.HALTED_BY_WATCHDOG
    assert math.dist(halted[-1].pose, before.pose) <= 0.2 ** 2 / (2 * CONFIG.max_accel) * 1.02 + 1e-4
    _check_limits(halted, CONFIG, GEOMETRY, 0.2, previous=before)
    half = [limiter.step(0.5) for _ in range(200)]
    assert max(math.hypot(s.velocity[0], s.velocity[1]) for s in half) <= 0.1 * (1 + 1e-9)
    rest = _run(limiter, 20000)
    assert rest[-1].arrived and rest[-1].pose == pytest.approx(goal, abs=1e-9)
    assert rest[-1].status == CommandStatus.OK


def test_path_in_order_not_earlier_than_its_times_with_dwell() -> None:
    start = _in_square(0, 0, 0)
    a, b = _in_square(0.3, 0, 0), _in_square(0.3, 0.3, 0.5)
    limiter = CartesianLimiter(CONFIG, GEOMETRY, start)
    limiter.set_path([Waypoint(0.0, *a, feed=0.1, dwell_s=0.3), Waypoint(2.0, *b, feed=0.1)])
    reached: dict[int, float] = {}
    steps = []
    for _ in range(5000):
        step = limiter.step()
        steps.append(step)
        for index, target in ((0, a), (1, b)):
            if index not in reached and math.dist(step.pose, target) < 1e-9:
                reached[index] = step.t
        if step.arrived:
            break
    assert steps[-1].arrived and steps[-1].pose == pytest.approx(b, abs=1e-9)
    assert reached[0] < reached[1]
    assert reached[1] >= 2.0 - 1e-9
    assert reached[1] <= 2.0 + 0.1  # the departure is timed, not just late
    # The dwell at a: the reference stays at a for at least 0.3 s.
    at_a = [s.t for s in steps if math.dist(s.pose, a) < 1e-12]
    assert at_a[-1] - at_a[0] >= 0.3 - 1e-9
    _check_limits(steps, CONFIG, GEOMETRY, 0.1)


def test_goal_beyond_travel_holds_and_reports_without_leaving_travel() -> None:
    # Beyond the default square but reachable: (0.6, 0, 0) needs rho1 = -0.4 m, beyond -0.45 m.
    geometry = Geometry.paper_default()
    limiter = CartesianLimiter(CONFIG, geometry, (0.0, 0.0, 0.0))
    limiter.set_goal(0.6, 0.0, 0.0, feed=0.05)
    steps = _run(limiter, 10000)
    assert steps[-1].status == CommandStatus.REFUSED_JOINT_LIMIT
    assert "rho1" in steps[-1].reason or "travel" in steps[-1].reason
    assert geometry.joint_limits is not None
    for step in steps:
        for axis, rho in zip(geometry.joint_limits.axes, step.joints, strict=True):
            assert axis.lower <= rho <= axis.upper
    assert not steps[-1].arrived


def test_bad_inputs_raise() -> None:
    with pytest.raises(errors.InputError):
        CartesianLimiter(CONFIG, GEOMETRY, (2.0, 0.0, 0.0))
    limiter = CartesianLimiter(CONFIG, GEOMETRY, (0.0, 0.0, 0.0))
    with pytest.raises(errors.InputError):
        limiter.set_goal(math.nan, 0.0, 0.0)
    with pytest.raises(errors.InputError):
        limiter.set_path([])


def test_lookahead_points_toward_the_goal() -> None:
    limiter = CartesianLimiter(CONFIG, GEOMETRY, (0.0, 0.0, 0.0))
    assert limiter.lookahead(0.01) == (0.0, 0.0, 0.0)
    limiter.set_goal(0.1, 0.0, 0.0)
    assert limiter.lookahead(0.01) == pytest.approx((0.01, 0.0, 0.0))
    assert limiter.lookahead(1.0) == pytest.approx((0.1, 0.0, 0.0))  # not beyond the goal


def test_no_joint_limits_geometry_is_usable() -> None:
    limiter = CartesianLimiter(CONFIG, replace(GEOMETRY, joint_limits=None), (0.0, 0.0, 0.0))
    limiter.set_goal(0.05, 0.05, 0.1)
    assert _run(limiter, 5000)[-1].arrived


def test_step_is_fast() -> None:
    limiter = CartesianLimiter(CONFIG, GEOMETRY, _in_square(-1, -1, -1))
    limiter.set_goal(*_in_square(1, 1, 1), feed=0.2)
    n = 1000
    t0 = time.perf_counter()
    for _ in range(n):
        limiter.step()
    per_step = (time.perf_counter() - t0) / n
    # Target < 50 us on an idle core; bound loosely because the test machine is shared.
    assert per_step < 200e-6



def test_closed_loop_with_the_watchdog_slows_and_stops_at_the_band_then_leaves() -> None:
    from pkm_controller.kinematics import Workspace, margins
    from pkm_controller.safety import HysteresisMonitor, WatchdogConfig, WatchdogStatus, combined_margin

    # A machine with a huge square and no travel limits, so only the margin stops the move.
    geometry = replace(GEOMETRY, workspace=Workspace((0.0, 0.0), 4.0, 0.0), joint_limits=None)
    watchdog = WatchdogConfig()
    monitor = HysteresisMonitor(watchdog)
    limiter = CartesianLimiter(CONFIG, geometry, (0.0, 0.0, 0.0))

    def margin_at(pose: tuple[float, float, float]) -> float:
        m = margins(geometry, *pose)
        return -math.inf if m is None else combined_margin(m, geometry.thresholds)[0]

    def loop(n: int) -> tuple[list[float], list[WatchdogStatus], LimiterStep]:
        seen, statuses = [], []
        for _ in range(n):
            speed = math.hypot(*limiter.velocity[:2])
            now = margin_at(limiter.pose)
            ahead = limiter.lookahead(max(speed * 10 * CONFIG.period_s, 1e-3))
            decision = monitor.update(now, margin_at(ahead))
            step = limiter.step(decision.velocity_scale)
            seen.append(margin_at(step.pose))
            statuses.append(decision.status)
        return seen, statuses, step

    limiter.set_goal(0.95, 0.0, 0.0, feed=0.2)  # far beyond the band edge along x
    seen, statuses, step = loop(4000)
    assert WatchdogStatus.DECELERATE_APPROACHING in statuses
    assert min(seen) >= watchdog.halt_threshold - 0.01  # stopped at the hard threshold, not beyond
    assert math.hypot(*step.velocity[:2]) < 1e-3  # (nearly) at rest
    assert not step.arrived
    # A goal back toward the centre leaves the band, slowly first, then at full speed.
    limiter.set_goal(0.0, 0.0, 0.0, feed=0.2)
    _, statuses, step = loop(4000)
    assert WatchdogStatus.DECELERATE_LEAVING in statuses
    assert statuses[-1] == WatchdogStatus.OK
    assert step.arrived
