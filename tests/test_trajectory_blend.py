"""Corner blending of paths (LimiterConfig.blend_tolerance, G64-like), without ROS: a dense path
runs without stopping at intermediate waypoints, stays near the polyline, keeps every limit, and
still ends exactly at rest on its last waypoint; without blending it stops at each waypoint."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest

from pkm_controller import errors
from pkm_controller.trajectory import CartesianLimiter, LimiterConfig, LimiterStep, Waypoint
from test_trajectory import CONFIG, GEOMETRY, _check_limits, _in_square

FEED = 0.05


def _dense_arc(n: int) -> list[Waypoint]:
    """n waypoints along a quarter circle in the square, 1-2 cm apart, beta slowly changing."""
    points = []
    for i in range(1, n + 1):
        angle = 0.5 * math.pi * i / n
        points.append(_in_square(0.5 * math.cos(angle), 0.5 * math.sin(angle), 0.2 * i / n))
    return [Waypoint(0.0, *p, feed=FEED) for p in points]


def _run_path(config: LimiterConfig, path: list[Waypoint]) -> list[LimiterStep]:
    start = (path[0].x, path[0].y, path[0].beta)
    limiter = CartesianLimiter(config, GEOMETRY, start)
    limiter.set_path(path)
    steps = []
    for _ in range(200_000):
        step = limiter.step()
        steps.append(step)
        if step.arrived:
            break
    return steps


def _speed(step: LimiterStep) -> float:
    return math.hypot(step.velocity[0], step.velocity[1])


def _distance_to_polyline(point: tuple[float, float], path: list[Waypoint]) -> float:
    best = math.inf
    for a, b in itertools.pairwise(path):
        ax, ay, bx, by = a.x, a.y, b.x, b.y
        dx, dy = bx - ax, by - ay
        t = max(0.0, min(1.0, ((point[0] - ax) * dx + (point[1] - ay) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(point[0] - ax - t * dx, point[1] - ay - t * dy))
    return best


def test_blended_dense_path_does_not_stop_between_waypoints() -> None:
    path = _dense_arc(40)
    blended = replace(CONFIG, blend_tolerance=1e-3)
    steps = _run_path(blended, path)
    assert steps[-1].arrived and steps[-1].pose == pytest.approx((path[-1].x, path[-1].y, path[-1].beta),
                                                                abs=1e-9)
    # Between the acceleration from rest and the final braking the tool never stops.
    cruise = [s for s in steps if _speed(s) > 0.5 * FEED]
    first, last = steps.index(cruise[0]), steps.index(cruise[-1])
    assert min(_speed(s) for s in steps[first:last + 1]) > 0.2 * FEED
    # It stays near the polyline: within the blend tolerance plus the rounding of a corner at the
    # acceleration bound (v^2 / a at the feed, an upper bound).
    bound = blended.blend_tolerance + FEED * FEED / blended.max_accel
    assert max(_distance_to_polyline(s.pose[:2], path) for s in steps) <= bound
    _check_limits(steps, blended, GEOMETRY, FEED)


def test_exact_stop_without_blending_stops_at_every_waypoint() -> None:
    path = _dense_arc(8)
    steps = _run_path(CONFIG, path)  # blend_tolerance 0: G61
    assert steps[-1].arrived
    for w in path:
        assert any(math.dist(s.pose, (w.x, w.y, w.beta)) < 1e-9 and _speed(s) == 0.0 for s in steps), w


def test_blending_is_faster_than_exact_stop_on_the_same_path() -> None:
    path = _dense_arc(20)
    exact = _run_path(CONFIG, path)
    blended = _run_path(replace(CONFIG, blend_tolerance=1e-3), path)
    assert blended[-1].t < 0.8 * exact[-1].t


def test_a_dwell_or_a_later_departure_still_stops_exactly() -> None:
    path = _dense_arc(6)
    path[2] = replace(path[2], dwell_s=0.2)
    steps = _run_path(replace(CONFIG, blend_tolerance=1e-3), path)
    w = path[2]
    at_w = [s.t for s in steps if math.dist(s.pose, (w.x, w.y, w.beta)) < 1e-12]
    assert at_w and at_w[-1] - at_w[0] >= 0.2 - 1e-9
    # A waypoint that may not be reached before t = 5 s: the path stops exactly at the one before.
    path = _dense_arc(6)
    path[4] = replace(path[4], time_from_start_s=5.0)
    steps = _run_path(replace(CONFIG, blend_tolerance=1e-3), path)
    w = path[3]
    assert any(math.dist(s.pose, (w.x, w.y, w.beta)) < 1e-9 and _speed(s) == 0.0 for s in steps)
    w4 = path[4]
    # Blending past w4 starts within blend_tolerance of it, i.e. the last ~1 mm (under 0.1 s at
    # this feed) before the time it is due.
    reached = next(s.t for s in steps if math.dist(s.pose[:2], (w4.x, w4.y)) < 1e-3)
    assert reached >= 5.0 - 0.1


def test_negative_blend_tolerance_is_a_configuration_error() -> None:
    with pytest.raises(errors.ConfigError):
        LimiterConfig(blend_tolerance=-1e-3)


# ---- per-waypoint tolerance (a part program's G61 / G64 P) -------------------------------------

def _stops_at(steps: list[LimiterStep], w: Waypoint) -> bool:
    return any(math.dist(s.pose, (w.x, w.y, w.beta)) < 1e-9 and _speed(s) == 0.0 for s in steps)


def test_a_waypoint_tolerance_overrides_the_config() -> None:
    path = _dense_arc(6)
    # Config exact stop; waypoint 2 blends within 1 mm: no stop there, a stop at waypoint 3.
    path[2] = replace(path[2], blend_tolerance=1e-3)
    steps = _run_path(CONFIG, path)
    assert steps[-1].arrived and not _stops_at(steps, path[2]) and _stops_at(steps, path[3])
    # Config blends; waypoint 3 asks for an exact stop (G61): it stops there only.
    path = [replace(w, blend_tolerance=0.0) if i == 3 else w for i, w in enumerate(_dense_arc(6))]
    steps = _run_path(replace(CONFIG, blend_tolerance=1e-3), path)
    assert steps[-1].arrived and _stops_at(steps, path[3]) and not _stops_at(steps, path[2])


def test_a_bad_waypoint_tolerance_is_refused() -> None:
    limiter = CartesianLimiter(CONFIG, GEOMETRY, (_dense_arc(1)[0].x, _dense_arc(1)[0].y, 0.0))
    for bad in (-1e-3, math.nan, math.inf):
        with pytest.raises(errors.InputError):
            limiter.set_path([replace(_dense_arc(2)[1], blend_tolerance=bad)])


def test_waypoints_from_program_keep_the_path_mode() -> None:
    from pkm_controller.part_program import parse_gcode
    from pkm_controller.trajectory import waypoints_from_program

    text = ("G21 G90 F600\nG1 X1\nG64\nG1 X2\nG64 P0.05\nG1 X3\nG1 X4\nM0\nG1 X5 G4 P1\nG61\n"
            "G1 X6\nG0 X7\n")
    waypoints = waypoints_from_program(parse_gcode(text, "p.ngc"), CONFIG, (0.0, 0.0, 0.0))
    assert [(round(w.x * 1e3, 6), w.blend_tolerance, w.dwell_s) for w in waypoints] == [
        (1.0, 0.0, 0.0),             # G61 (the default): an exact stop
        (2.0, None, 0.0),            # G64: the limiter's own tolerance
        (3.0, pytest.approx(5e-5), 0.0),  # G64 P0.05 mm
        (4.0, 0.0, 1.0),             # the pause (M0) stops here exactly; the dwell of line 9 holds
        (5.0, pytest.approx(5e-5), 0.0),  # (G4 comes before the motion of its line)
        (6.0, 0.0, 0.0),
        (7.0, 0.0, 0.0),
    ]
    assert waypoints[-1].feed == CONFIG.max_feed  # a rapid


def test_duration_helpers() -> None:
    from pkm_controller.trajectory import MIN_FEED, effective_feed, trapezoid_duration

    assert effective_feed(CONFIG, 0.0) == CONFIG.default_feed
    assert effective_feed(CONFIG, 10.0) == CONFIG.max_feed
    assert effective_feed(CONFIG, 1e-9) == MIN_FEED
    # Trapezoid: 0.1 m at 0.05 m/s with 1 m/s^2: cruise 0.1 / 0.05 plus one ramp time 0.05 s.
    assert trapezoid_duration(0.1, 0.05, 1.0) == pytest.approx(2.05)
    # Triangle: 1 mm, never reaching 0.05 m/s: 2 sqrt(d / a).
    assert trapezoid_duration(1e-3, 0.05, 1.0) == pytest.approx(2.0 * math.sqrt(1e-3))


def test_a_path_continued_at_its_last_waypoint_runs_on_through_it() -> None:
    """A program sent in pieces: the second piece starts at the first one's last waypoint and
    arrives while the first is executed; the motion does not stop at the joint."""
    path = _dense_arc(40)
    first, second = path[:20], path[19:]  # the joint, path[19], is in both
    blended = replace(CONFIG, blend_tolerance=1e-3)
    limiter = CartesianLimiter(blended, GEOMETRY, (path[0].x, path[0].y, path[0].beta))
    limiter.set_path(first)
    steps = [limiter.step() for _ in range(50)]  # under way, far from the joint
    assert limiter.continue_path(second)
    assert limiter.goal == (path[-1].x, path[-1].y, path[-1].beta)
    for _ in range(200_000):
        steps.append(limiter.step())
        if steps[-1].arrived:
            break
    assert steps[-1].arrived and steps[-1].pose == pytest.approx((path[-1].x, path[-1].y, path[-1].beta),
                                                                abs=1e-9)
    cruise = [s for s in steps if _speed(s) > 0.5 * FEED]
    start, end = steps.index(cruise[0]), steps.index(cruise[-1])
    assert min(_speed(s) for s in steps[start:end + 1]) > 0.2 * FEED  # no stop at the joint
    assert max(_distance_to_polyline(s.pose[:2], path) for s in steps) <= \
        blended.blend_tolerance + FEED * FEED / blended.max_accel
    _check_limits(steps, blended, GEOMETRY, FEED)


def test_a_path_that_does_not_start_at_the_last_waypoint_is_not_continued() -> None:
    path = _dense_arc(10)
    limiter = CartesianLimiter(replace(CONFIG, blend_tolerance=1e-3), GEOMETRY, (path[0].x, path[0].y, 0.0))
    assert not limiter.continue_path(path)  # no path under way
    limiter.set_path(path[:5])
    limiter.step()
    assert not limiter.continue_path(path[5:])  # starts elsewhere: nothing changes
    assert limiter.goal == (path[4].x, path[4].y, path[4].beta)
    assert not limiter.continue_path([])


def test_chained_waypoints_index_their_parts_and_shift_their_times() -> None:
    from pkm_controller.trajectory import ChainedWaypoints

    a = [Waypoint(0.1 * i, i, 0.0, 0.0) for i in range(3)]
    b = [Waypoint(0.1 * i, 2 + i, 0.0, 0.0) for i in range(4)]  # b[0] is a[-1]
    chain = ChainedWaypoints(a)
    chain.add(b, skip=1, time_offset_s=5.0)
    assert len(chain) == 6
    assert [w.x for w in chain] == [0, 1, 2, 3, 4, 5]
    assert chain[3].time_from_start_s == pytest.approx(5.1)
    assert chain[2].time_from_start_s == pytest.approx(0.2)
    assert chain[-1].x == 5 and [w.x for w in chain[1:3]] == [1, 2]
    with pytest.raises(IndexError):
        chain[6]
