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
