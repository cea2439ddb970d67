"""The paper's design method (sections 3.3 and 3.4) as vectorised numpy computations.

The definitions are the spec's (docs/kinematics.md, "Design optimisation"); the
kinematics come from `kinematics` (no copy here). SI units and radians throughout; L, L1, L2,
sides and centres in m, angles in rad (the CLI converts to degrees for display).

3.3, useful workspace: the largest square of a given orientation (sides along e1/e2, or at
45 deg) in which lambda_min <= lambda_1 and lambda_2 <= lambda_max at every point.
    Method. For a centre c, a square of half-side r around c is the union of the segments
    c + rho u, 0 <= rho <= r, over the points u of the unit square's boundary. So the largest
    half-side at c is the smallest first exit rho_exit(u) from the band along those rays: the
    interior is covered by construction, not only the sides. rho_exit is found per ray by a
    march in small steps and a bisection to ~1e-12 m; the minimum over u is refined by a golden
    section search between samples. The centre is first located on a grid by an erosion of the
    feasible set with the square's own shape (a discrete Chebyshev distance in the square's
    frame), then refined by a compass search on the exact half-side. The result is checked by an
    independent `check_square` (dense edges with refinement plus a dense interior grid).

3.4, range of beta: for leg lengths L1, L2, the square (centre C, side s) and the threshold T,
the widest interval containing 0 such that at every P of the square and every beta in it leg 3
assembles and m_a > T and m_b > T.
    Method. With psi along one side of the square, the margins depend on P only through
    (d_j, d_n) in [-s/2, s/2]^2. For a fixed beta, the minimum over the square of each margin is
    attained at a small set of candidate points (derived below, and tested against dense
    sampling): m_a at the corners; m_b at d_j = +-s/2 (cos beta >= 0) or d_j = 0 (cos beta < 0),
    and at d_n = +-s/2 or at the stationary point of the convex case. The ends of the interval
    are the first roots of that minimum on each side of 0: a march in small steps, a check of
    local minima between samples (so that a narrow dip is not stepped over), then bisection.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import cast

import numpy as np
import numpy.typing as npt

from pkm_controller.errors import ConfigError, InputError
from pkm_controller.kinematics import (
    JOINT_NAMES,
    AxisLimits,
    Geometry,
    JointLimits,
    Status,
    Thresholds,
    Workspace,
    inverse_kinematics_vec,
    leg3_margins_vec,
    margins_vec,
    translational_lambdas_vec,
)

FloatArray = npt.NDArray[np.float64]
ProgressCallback = Callable[[int, int], None]
"""progress(done, total): called by long sweeps after each unit of work."""

ANGLE_A = 0.0
"""Square (a): sides along e1 and e2 (rad)."""
ANGLE_B = math.pi / 4.0
"""Square (b): sides at 45 deg from e1 (rad)."""
SQUARE_ANGLES: dict[str, float] = {"a": ANGLE_A, "b": ANGLE_B}

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


class DesignStatus(StrEnum):
    """Outcome of a design computation; the value is the JSON string."""

    OK = "ok"
    EMPTY = "empty"
    """No feasible design: not even the centre (or beta = 0) satisfies the bounds."""
    AT_EDGE = "at_edge"
    """The optimum lies on the edge of the searched range: a bound, not an optimum."""


# --------------------------------------------------------------------------------------------
# 3.3: the band of the velocity amplification factors
# --------------------------------------------------------------------------------------------

LAMBDA_1_BOUND = "lambda_1 = lambda_min"
LAMBDA_2_BOUND = "lambda_2 = lambda_max"
BOTH_BOUNDS = "lambda_1 = lambda_min and lambda_2 = lambda_max"
UNREACHABLE_BOUND = "unreachable"


def band_margin(L: float, x: npt.ArrayLike, y: npt.ArrayLike, thresholds: Thresholds) -> FloatArray:
    """Log-margin of the lambda band (dimensionless) over arrays of points (m).

    min(ln(lambda_1 / lambda_min), ln(lambda_max / lambda_2)): >= 0 exactly inside the band,
    0 on its edge, -inf where the point is unreachable (so that no NaN reaches a comparison).
    """
    lambda_1, lambda_2 = translational_lambdas_vec(L, x, y)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = np.minimum(np.log(lambda_1 / thresholds.lambda_min),
                            np.log(thresholds.lambda_max / lambda_2))
    return np.where(np.isnan(margin), -np.inf, margin)


def binding_bound(L: float, x: float, y: float, thresholds: Thresholds) -> tuple[str, float, float]:
    """Which bound of the band is nearest at (x, y) (m): (name, lambda_1, lambda_2)."""
    lambda_1, lambda_2 = translational_lambdas_vec(L, x, y)
    l1 = float(lambda_1)
    l2 = float(lambda_2)
    if math.isnan(l1) or math.isnan(l2):
        return (UNREACHABLE_BOUND, l1, l2)
    lower = abs(math.log(l1 / thresholds.lambda_min))
    upper = abs(math.log(thresholds.lambda_max / l2)) if math.isfinite(l2) else math.inf
    if abs(lower - upper) < 1e-9:
        # Both at once (e.g. on the axes, where det J = 1 and lambda_1 = 1 / lambda_2).
        return (BOTH_BOUNDS, l1, l2)
    return (LAMBDA_1_BOUND if lower < upper else LAMBDA_2_BOUND, l1, l2)


def _frame(angle: float) -> tuple[FloatArray, FloatArray]:
    """Unit vectors (side, normal) of a square whose first side is at `angle` (rad) from e1."""
    side = np.array([math.cos(angle), math.sin(angle)])
    normal = np.array([-math.sin(angle), math.cos(angle)])
    return side, normal


def square_boundary_directions(t: FloatArray, angle: float) -> FloatArray:
    """Points of the boundary of the square of half-side 1 around 0, shape (len(t), 2) (m/m).

    t in [0, 4) runs counter-clockwise over the four sides (integer t: the corners (1, 1),
    (-1, 1), (-1, -1), (1, -1) in the square's frame).
    """
    corners = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [1.0, 1.0]])
    t = np.mod(t, 4.0)
    k = np.minimum(np.floor(t).astype(int), 3)
    frac = (t - k)[:, None]
    local = corners[k] + frac * (corners[k + 1] - corners[k])
    side, normal = _frame(angle)
    return np.asarray(local[:, :1] * side + local[:, 1:] * normal)


def _golden_minimise(f: Callable[[FloatArray], FloatArray], a: FloatArray, b: FloatArray,
                     iterations: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Vectorised golden-section search of minima of f on the brackets [a, b].

    Returns (argmin, bracket width, f(argmin)): the best point evaluated in each bracket.
    """
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    fc = f(c)
    fd = f(d)
    for _ in range(iterations):
        left = fc < fd
        # left: the minimum is in [a, d]; the old c becomes the new d. Else in [c, b]; d -> c.
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        new = np.where(left, b - _GOLDEN * (b - a), a + _GOLDEN * (b - a))
        f_new = f(new)
        c, d = np.where(left, new, d), np.where(left, c, new)
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
    best = np.where(fc < fd, c, d)
    return best, b - a, np.minimum(fc, fd)


@dataclass(frozen=True)
class _RayProblem:
    L: float
    thresholds: Thresholds
    angle: float

    def margin(self, origins: FloatArray, directions: FloatArray, rho: FloatArray) -> FloatArray:
        """Band margin at o + rho u; origins and directions (n, 2), rho broadcast to (..., n)."""
        x = origins[:, 0] + rho * directions[:, 0]
        y = origins[:, 1] + rho * directions[:, 1]
        return band_margin(self.L, x, y, self.thresholds)


def _ray_exits(problem: _RayProblem, origins: FloatArray, directions: FloatArray,
               rho_start: FloatArray | float, step: float, rho_max: FloatArray | float) -> FloatArray:
    """First exit rho (in units of |u|) from the band along each ray c + rho u, rho >= rho_start.

    Assumes [0, rho_start] feasible on every ray; rays whose start point is already outside are
    re-marched from 0. Returns rho_max (per ray or for all) where no exit is found before it: a
    cap for rays that cannot bind.
    """
    n = len(directions)
    start = np.broadcast_to(np.asarray(rho_start, dtype=np.float64), (n,)).copy()
    cap = np.broadcast_to(np.asarray(rho_max, dtype=np.float64), (n,))
    if np.any(start > 0.0):
        outside = problem.margin(origins, directions, start) < 0.0
        start[outside] = 0.0
    lo = start.copy()
    hi = np.full(n, np.nan)
    pending = np.arange(n)
    # Small first chunks: a warm-started march (the compass search) exits within a few steps.
    chunk = 4
    offset = 0
    while pending.size:
        steps = start[pending] + step * (offset + np.arange(1, chunk + 1))[:, None]
        steps = np.minimum(steps, cap[pending])
        values = problem.margin(origins[pending], directions[pending], steps)
        bad = values < 0.0
        found = bad.any(axis=0)
        first = np.argmax(bad, axis=0)
        cols = pending[found]
        hi[cols] = steps[first[found], found]
        lo[cols] = np.where(first[found] > 0, steps[np.maximum(first[found] - 1, 0), found],
                            lo[cols] + step * offset)
        at_max = steps[-1] >= cap[pending]
        done = found | at_max
        capped = pending[~found & at_max]
        lo[capped] = cap[capped]
        hi[capped] = cap[capped]
        pending = pending[~done]
        offset += chunk
        chunk = min(2 * chunk, 64)
    return _refine_exits(problem, origins, directions, lo, hi)


def _refine_exits(problem: _RayProblem, origins: FloatArray, directions: FloatArray,
                  lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Shrink brackets [lo, hi] (feasible lo, infeasible hi) of the band's edge along rays."""
    return _bracket_root(lambda rho: problem.margin(origins, directions, rho), lo, hi,
                         1e-13 * problem.L)


def _bracket_root(f: Callable[[FloatArray], FloatArray], lo: FloatArray, hi: FloatArray,
                  tolerance: float) -> FloatArray:
    """Vectorised root of f in brackets [lo, hi] with f(lo) >= 0 > f(hi); returns the end where
    f >= 0 once every bracket is narrower than `tolerance` (or after 60 steps).

    Six halvings, then the Illinois variant of false position (superlinear on a smooth f);
    where f(hi) is -inf (beyond the reach) it keeps halving.
    """
    for _ in range(6):
        mid = 0.5 * (lo + hi)
        inside = f(mid) >= 0.0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    f_lo = f(lo)
    f_hi = f(hi)
    moved = np.zeros(len(lo))  # +1: lo moved last, -1: hi moved last (Illinois bookkeeping)
    for _ in range(60):
        if not np.any(hi - lo > tolerance):
            break
        usable = np.isfinite(f_hi) & (f_lo - f_hi > 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            secant = lo + f_lo * (hi - lo) / (f_lo - f_hi)
        x = np.where(usable, secant, 0.5 * (lo + hi))
        # Stay strictly inside the bracket, so that it always shrinks.
        x = np.clip(x, lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo))
        f_x = f(x)
        inside = f_x >= 0.0
        # Illinois: an end kept twice in a row has its value halved, so that the secant moves it.
        f_hi = np.where(inside & (moved > 0), 0.5 * f_hi, f_hi)
        f_lo = np.where(~inside & (moved < 0), 0.5 * f_lo, f_lo)
        lo = np.where(inside, x, lo)
        f_lo = np.where(inside, f_x, f_lo)
        hi = np.where(inside, hi, x)
        f_hi = np.where(inside, f_hi, f_x)
        moved = np.where(inside, 1.0, -1.0)
    return np.asarray(lo)


@dataclass(frozen=True)
class _HalfSide:
    half_side: float
    t: FloatArray
    exits: FloatArray


def _half_sides(problem: _RayProblem, centers: FloatArray, rho_start: FloatArray,
                samples_per_side: int, step: float, rho_cap: FloatArray | None = None) -> FloatArray:
    """Largest half-side (m) of squares around each of `centers` (k, 2) inside the band, over
    4 * samples_per_side sampled rays each (corners included), in one vectorised march.

    rho_cap (k,): the march of a centre stops there (its result is then min(half-side, cap))."""
    t = np.arange(4 * samples_per_side, dtype=np.float64) / samples_per_side
    directions = square_boundary_directions(t, problem.angle)
    k = len(centers)
    origins = np.repeat(centers, len(t), axis=0)
    cap = np.full(k, 4.0 * problem.L) if rho_cap is None else rho_cap
    exits = _ray_exits(problem, origins, np.tile(directions, (k, 1)),
                       np.repeat(rho_start, len(t)), step, np.repeat(cap, len(t)))
    return np.asarray(exits.reshape(k, len(t)).min(axis=1))


def _half_side(problem: _RayProblem, center: tuple[float, float], rho_start: float,
               samples_per_side: int, step: float) -> _HalfSide:
    """Largest half-side (m) of the square around `center`, refined between the sampled rays."""
    t = np.arange(4 * samples_per_side, dtype=np.float64) / samples_per_side
    rho_max = 4.0 * problem.L
    origin = np.array([center])

    def exits_at(tv: FloatArray, start: float) -> FloatArray:
        return _ray_exits(problem, np.repeat(origin, len(tv), axis=0),
                          square_boundary_directions(tv, problem.angle), start, step, rho_max)

    exits = exits_at(t, rho_start)
    # Golden-section search of the minimum of rho_exit(t) between samples, around the lowest
    # few local minima of the samples (several contacts can be almost equal).
    is_local_min = (exits <= np.roll(exits, 1)) & (exits <= np.roll(exits, -1))
    candidates = np.flatnonzero(is_local_min)
    candidates = candidates[np.argsort(exits[candidates])][:6]
    dt = 1.0 / samples_per_side
    start = max(0.0, float(exits.min()) - 4.0 * step)
    t_best, _width, exit_best = _golden_minimise(lambda tv: exits_at(tv, start),
                                                 t[candidates] - dt, t[candidates] + dt, 30)
    t_all = np.concatenate([t, np.mod(t_best, 4.0)])
    exits_all = np.concatenate([exits, exit_best])
    order = np.argsort(t_all)
    return _HalfSide(float(exits_all.min()), t_all[order], exits_all[order])


@dataclass(frozen=True)
class BindingPoint:
    """A point where the optimal square touches the edge of the band.

    x, y: the point (m), on the band's edge; bound: which bound (`LAMBDA_1_BOUND`, ...);
    lambda_1, lambda_2 there; gap: its distance outside the square's boundary along the ray
    from the centre (m, ~0 for a true contact).
    """

    x: float
    y: float
    bound: str
    lambda_1: float
    lambda_2: float
    gap: float


@dataclass(frozen=True)
class SquareResult:
    """The largest useful-workspace square of one orientation.

    side (m), area (m^2), center (m), angle (rad from e1); binding: the contact points;
    evaluations: number of centres tried by the search.
    """

    status: DesignStatus
    reason: str
    kind: str
    angle: float
    side: float
    area: float
    center: tuple[float, float]
    binding: tuple[BindingPoint, ...]
    evaluations: int
    grid_side: float = 0.0
    """Side found by the grid erosion (m), before refinement: a check of the refinement."""

    def workspace(self) -> Workspace:
        return Workspace(self.center, self.side, self.angle)


def _erosion_start(L: float, angle: float, thresholds: Thresholds, grid_points: int
                   ) -> tuple[tuple[float, float], float, float]:
    """Grid estimate (centre (m), half-side (m), grid step (m)) by erosion in the square's frame."""
    extent = math.sqrt(2.0) * L
    u = np.linspace(-extent, extent, grid_points)
    step = float(u[1] - u[0])
    side, normal = _frame(angle)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    x = uu * side[0] + vv * normal[0]
    y = uu * side[1] + vv * normal[1]
    geometry = Geometry(L=L, thresholds=thresholds)
    m = margins_vec(geometry, x, y, 0.0)
    with np.errstate(invalid="ignore"):
        feasible = ((m.lambda_1 >= thresholds.lambda_min) & (m.lambda_2 <= thresholds.lambda_max)
                    & (m.det_a > 0.0))
    if not feasible.any():
        return ((0.0, 0.0), 0.0, step)
    # Repeated erosion by the 3x3 square = discrete Chebyshev distance in the square's frame.
    level = feasible
    count = 0
    while True:
        eroded = level.copy()
        eroded[1:, :] &= level[:-1, :]
        eroded[:-1, :] &= level[1:, :]
        eroded[0, :] = False
        eroded[-1, :] = False
        shifted = eroded.copy()
        eroded[:, 1:] &= shifted[:, :-1]
        eroded[:, :-1] &= shifted[:, 1:]
        eroded[:, 0] = False
        eroded[:, -1] = False
        if not eroded.any():
            break
        level = eroded
        count += 1
    iu, iv = np.nonzero(level)
    cx = x[iu, iv]
    cy = y[iu, iv]
    # Of the deepest cells, the one nearest their centroid (the field's symmetry makes the
    # deepest set symmetric; its centroid need not be in it when there are two optima).
    k = int(np.argmin((cx - cx.mean()) ** 2 + (cy - cy.mean()) ** 2))
    return ((float(cx[k]), float(cy[k])), count * step, step)


def largest_square(L: float = 1.0, angle: float = ANGLE_B, thresholds: Thresholds | None = None,
                   *, kind: str = "", grid_points: int = 201, samples_per_side: int = 64,
                   center_tolerance: float = 1e-5) -> SquareResult:
    """The largest square (side at `angle` rad from e1) inside the lambda band, for leg length L (m).

    Searches the centre (dx, dy) and the size. The side is exact to well below 1e-4 m for L = 1
    (bisection to 1e-12 m along each ray, golden refinement between rays, centre refined until
    the compass step is below `center_tolerance` m).
    """
    thresholds = thresholds or Thresholds()
    if not (math.isfinite(L) and L > 0.0):
        raise ConfigError(f"L = {L!r}: must be a finite length > 0 (m)")
    if not math.isfinite(angle):
        raise ConfigError(f"angle = {angle!r}: must be finite (rad)")
    start_center, grid_half, grid_step = _erosion_start(L, angle, thresholds, grid_points)
    if grid_half <= 0.0 and band_margin(L, 0.0, 0.0, thresholds) < 0.0:
        return SquareResult(DesignStatus.EMPTY, "no point satisfies the lambda band", kind, angle,
                            0.0, 0.0, (0.0, 0.0), (), 0)
    march = 2e-3 * L
    side_vec, normal_vec = _frame(angle)
    problem = _RayProblem(L, thresholds, angle)
    compass = np.array([(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0),
                        (1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)])
    # Offsets of the compass in the world frame, and their Chebyshev length in the square's frame.
    offsets = compass[:, :1] * side_vec + compass[:, 1:] * normal_vec
    chebyshev = np.max(np.abs(compass), axis=1)
    best_center = np.array(start_center)
    best_half = float(_half_sides(problem, best_center[None, :], np.zeros(1), samples_per_side,
                                  march)[0])
    evaluations = 1
    step = 2.0 * grid_step
    while step > center_tolerance:
        centers = best_center + step * offsets
        # A square of half-side r - |offset| around a trial centre lies inside the current best
        # square (Chebyshev distance in the square's frame): the march may start there.
        rho_start = np.maximum(0.0, best_half - step * chebyshev - 2.0 * march)
        # Conversely the current square contains the trial's square shrunk by |offset|, so the
        # trial cannot beat best + |offset|: rays that go farther cannot bind, stop them there.
        rho_cap = best_half + step * chebyshev + 2.0 * march
        halves = _half_sides(problem, centers, rho_start, samples_per_side, march, rho_cap)
        evaluations += len(centers)
        k = int(np.argmax(halves))
        if halves[k] > best_half + 1e-13 * L:
            best_center = centers[k]
            best_half = float(halves[k])
        else:
            step *= 0.5
    center = (float(best_center[0]), float(best_center[1]))
    final = _half_side(problem, center, max(0.0, best_half - 2.0 * march), samples_per_side, march)
    half = final.half_side
    side = 2.0 * half
    binding = _binding_points(L, thresholds, center, angle, final, half)
    return SquareResult(DesignStatus.OK, "ok", kind, angle, side, side * side, center, binding,
                        evaluations, grid_side=2.0 * grid_half)


def _binding_points(L: float, thresholds: Thresholds, center: tuple[float, float], angle: float,
                    half: _HalfSide, half_side: float) -> tuple[BindingPoint, ...]:
    """Local minima of the exit radius that touch the square (gap below 1e-5 L)."""
    exits = half.exits
    is_min = (exits <= np.roll(exits, 1)) & (exits <= np.roll(exits, -1))
    tolerance = 1e-5 * L
    points: list[BindingPoint] = []
    directions = square_boundary_directions(half.t, angle)
    for i in np.flatnonzero(is_min & (exits <= half_side + tolerance)):
        x = center[0] + float(exits[i] * directions[i, 0])
        y = center[1] + float(exits[i] * directions[i, 1])
        if any(math.hypot(x - p.x, y - p.y) < 1e-3 * L for p in points):
            continue
        bound, l1, l2 = binding_bound(L, x, y, thresholds)
        gap = float(exits[i] - half_side) * float(np.max(np.abs(directions[i])))
        points.append(BindingPoint(x, y, bound, l1, l2, gap))
    return tuple(points)


@dataclass(frozen=True)
class SquareCheck:
    """Independent check of a square: the smallest band margin found and where (m)."""

    min_margin: float
    x: float
    y: float
    bound: str
    on_boundary: bool

    @property
    def inside(self) -> bool:
        return self.min_margin >= 0.0


def check_square(L: float, center: tuple[float, float], side: float, angle: float,
                 thresholds: Thresholds | None = None, *, edge_samples: int = 4000,
                 interior_samples: int = 301) -> SquareCheck:
    """Smallest log-margin of the lambda band over a square (side m at `angle` rad): edges densely
    sampled with golden refinement of the lowest local minima, plus a dense interior grid."""
    thresholds = thresholds or Thresholds()
    half = 0.5 * side
    side_vec, normal_vec = _frame(angle)

    def at(u: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
        return (center[0] + u * side_vec[0] + v * normal_vec[0],
                center[1] + u * side_vec[1] + v * normal_vec[1])

    t = np.arange(4 * edge_samples) / edge_samples
    local = square_boundary_directions(t, 0.0) * half
    xb, yb = at(local[:, 0], local[:, 1])
    gb = band_margin(L, xb, yb, thresholds)
    # Refine the lowest local minima along the boundary by golden-section search.
    is_min = (gb <= np.roll(gb, 1)) & (gb <= np.roll(gb, -1))
    cand = np.flatnonzero(is_min)
    cand = cand[np.argsort(gb[cand])][:8]
    dt = 1.0 / edge_samples
    a = t[cand] - dt
    b = t[cand] + dt

    def g_at(tv: FloatArray) -> FloatArray:
        loc = square_boundary_directions(tv, 0.0) * half
        xx, yy = at(loc[:, 0], loc[:, 1])
        return band_margin(L, xx, yy, thresholds)

    for _ in range(40):
        c = b - _GOLDEN * (b - a)
        d = a + _GOLDEN * (b - a)
        left = g_at(c) < g_at(d)
        b = np.where(left, d, b)
        a = np.where(left, a, c)
    t_ref = 0.5 * (a + b)
    g_ref = g_at(t_ref)
    u = np.linspace(-half, half, interior_samples)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    xi, yi = at(uu.ravel(), vv.ravel())
    gi = band_margin(L, xi, yi, thresholds)
    candidates_g = np.concatenate([gb, g_ref, gi])
    loc_ref = square_boundary_directions(t_ref, 0.0) * half
    xr, yr = at(loc_ref[:, 0], loc_ref[:, 1])
    all_x = np.concatenate([xb, xr, xi])
    all_y = np.concatenate([yb, yr, yi])
    k = int(np.argmin(candidates_g))
    on_boundary = k < len(gb) + len(g_ref) or bool(
        np.isclose(max(abs(uu.ravel()[k - len(gb) - len(g_ref)]),
                       abs(vv.ravel()[k - len(gb) - len(g_ref)])), half))
    bound, _l1, _l2 = binding_bound(L, float(all_x[k]), float(all_y[k]), thresholds)
    return SquareCheck(float(candidates_g[k]), float(all_x[k]), float(all_y[k]), bound, on_boundary)


def useful_workspaces(L: float = 1.0, thresholds: Thresholds | None = None
                      ) -> dict[str, SquareResult]:
    """Both optimal squares of the paper's 3.3: 'a' (sides along e1/e2), 'b' (sides at 45 deg)."""
    return {kind: largest_square(L, angle, thresholds, kind=kind)
            for kind, angle in SQUARE_ANGLES.items()}


# --------------------------------------------------------------------------------------------
# 3.4: range of beta of leg 3
# --------------------------------------------------------------------------------------------

M_A = "m_a"
M_B = "m_b"
ASSEMBLY = "assembly"


@dataclass(frozen=True)
class LegBinding:
    """Where an end of the beta interval is set: beta (rad), the point (x, y) (m) and its
    coordinates (d_j, d_n) (m) in the square's frame, which margin equals the threshold."""

    beta: float
    x: float
    y: float
    d_j: float
    d_n: float
    margin: str
    value: float


@dataclass(frozen=True)
class LegResult:
    """Range of beta of one leg-3 design: beta_min <= 0 <= beta_max (rad)."""

    status: DesignStatus
    reason: str
    L1: float
    L2: float
    side: float
    threshold: float
    beta_min: float
    beta_max: float
    binding_min: LegBinding | None
    binding_max: LegBinding | None

    @property
    def range(self) -> float:
        """beta_max - beta_min (rad)."""
        return self.beta_max - self.beta_min


@dataclass(frozen=True)
class LegProblem:
    """Leg 3 over a square: L1, L2 (m), square centre (m), side (m), psi (rad, along a side),
    threshold T of m_a and m_b (dimensionless)."""

    L1: float
    L2: float
    center: tuple[float, float]
    side: float
    psi: float
    threshold: float

    def __post_init__(self) -> None:
        for name in ("L1", "L2", "side"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise InputError(f"{name} = {value!r}: must be a finite length > 0 (m)")
        if not (math.isfinite(self.threshold) and 0.0 < self.threshold < 1.0):
            raise InputError(f"threshold = {self.threshold!r}: must be in (0, 1)")

    def batch(self) -> LegBatch:
        """This design as a batch of one."""
        return LegBatch(np.array([self.L1]), np.array([self.L2]), self.center, self.side, self.psi,
                        self.threshold)

    def point(self, d_j: FloatArray, d_n: FloatArray) -> tuple[FloatArray, FloatArray]:
        """World (x, y) (m) of square coordinates (d_j, d_n) (m)."""
        return _square_point(self.center, self.psi, d_j, d_n)

    def margins(self, d_j: FloatArray, d_n: FloatArray, beta: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
        """(m_a, m_b) from the kinematics at square coordinates (d_j, d_n) (m) and beta (rad)."""
        x, y = self.point(d_j, d_n)
        return leg3_margins_vec(self.L1, self.L2, self.psi, self.center, x, y, beta)

    def candidates(self, beta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(d_j, d_n) (m) of the candidate points at each beta, shape (len(beta), 7)."""
        beta = np.asarray(beta, dtype=np.float64)
        return self.batch().candidates(np.zeros(len(beta), dtype=np.intp), beta)

    def worst(self, beta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """min over the square of min(m_a, m_b) - T at each beta (rad) (-inf where leg 3 does not
        assemble somewhere), and the index of the candidate point that holds it."""
        beta = np.asarray(beta, dtype=np.float64)
        return self.batch().worst(np.zeros(len(beta), dtype=np.intp), beta)


def _square_point(center: tuple[float, float], psi: float, d_j: FloatArray, d_n: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
    j = (math.cos(psi), math.sin(psi))
    n = (-math.sin(psi), math.cos(psi))
    return (center[0] + d_j * j[0] + d_n * n[0], center[1] + d_j * j[1] + d_n * n[1])


@dataclass(frozen=True)
class LegBatch:
    """Several leg-3 designs (L1s[i], L2s[i]) (m) over one square, evaluated together.

    Every method takes flat arrays `rows` (design index) and `beta` (rad) of one length.
    """

    L1s: FloatArray
    L2s: FloatArray
    center: tuple[float, float]
    side: float
    psi: float
    threshold: float

    def candidates(self, rows: npt.NDArray[np.intp], beta: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:
        """(d_j, d_n) (m) of the points that hold the minimum of m_a and m_b over the square at
        each beta, shape (len(beta), 7).

        m_a = sqrt(L2^2 - d_j^2 - q^2) / L2 with q = d_n + L1 (1 - cos beta) linear in d_n: its
        minimum is at a corner. m_b = (h cos beta - q sin beta) / L2: h decreases with |d_j|, so
        the minimum over d_j is at |d_j| = s/2 when cos beta >= 0 and at d_j = 0 otherwise; over
        q it is concave when cos beta > 0 (minimum at an end) and convex when cos beta < 0
        (minimum at an end or at the stationary point q = R sin beta, R = sqrt(L2^2 - d_j^2),
        i.e. d_n = L2 sin beta - L1 (1 - cos beta) at d_j = 0). Tested against dense sampling.
        """
        half = 0.5 * self.side
        n = len(beta)
        d_j = np.broadcast_to(np.array([half, half, -half, -half, 0.0, 0.0, 0.0]), (n, 7))
        d_n = np.array([half, -half, half, -half, half, -half, 0.0]) * np.ones((n, 1))
        stationary = self.L2s[rows] * np.sin(beta) - self.L1s[rows] * (1.0 - np.cos(beta))
        d_n[:, 6] = np.clip(stationary, -half, half)
        return d_j, d_n

    def worst(self, rows: npt.NDArray[np.intp], beta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """min over the square of min(m_a, m_b) - T (-inf where leg 3 does not assemble somewhere)
        for design rows[i] at beta[i] (rad), and the index of the candidate that holds it."""
        d_j, d_n = self.candidates(rows, beta)
        x, y = _square_point(self.center, self.psi, d_j, d_n)
        # leg3_margins_vec broadcasts L1 and L2 like its other inputs (numpy arithmetic only);
        # its annotation says float, hence the casts: one call evaluates every design at once.
        L1 = cast(float, self.L1s[rows][:, None])
        L2 = cast(float, self.L2s[rows][:, None])
        m_a, m_b = leg3_margins_vec(L1, L2, self.psi, self.center, x, y, beta[:, None])
        g = np.minimum(m_a, m_b) - self.threshold
        g = np.where(np.isnan(g), -np.inf, g)
        k = np.argmin(g, axis=1)
        return g[np.arange(len(beta)), k], k.astype(np.float64)


def _dip_below_zero(problem: LegProblem, a: float, b: float) -> float | None:
    """A beta (rad) in [a, b] where the worst margin is negative, found by golden-section search
    of its minimum; None if the minimum stays >= 0."""
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    for _ in range(40):
        gc, gd = problem.worst(np.array([c, d]))[0]
        if gc < 0.0:
            return c
        if gd < 0.0:
            return d
        if gc < gd:
            b, d = d, c
            c = b - _GOLDEN * (b - a)
        else:
            a, c = c, d
            d = a + _GOLDEN * (b - a)
    return None


def _interval_ends(batch: LegBatch, step: float, beta_limit: float
                   ) -> list[tuple[tuple[float, bool], tuple[float, bool]]]:
    """For each design of the batch, the first beta (rad, signed) below and above 0 where the
    worst margin reaches the threshold: ((beta_min, found), (beta_max, found)).

    Samples every `step` rad on both sides, searches inside sampled local minima that come close
    to zero for a dip between samples, then refines every bracket together (`_bracket_root`,
    to 1e-13 rad)."""
    magnitudes = np.arange(0.0, beta_limit + 0.5 * step, step)
    n = len(magnitudes)
    k = len(batch.L1s)
    signed = np.concatenate([-magnitudes, magnitudes])
    rows = np.repeat(np.arange(k), 2 * n)
    g_all = batch.worst(rows, np.tile(signed, k))[0].reshape(k, 2, n)
    bad = g_all < 0.0
    stop = np.where(bad.any(axis=2), np.argmax(bad, axis=2), n)  # (k, 2)
    # Sampled local minima close to zero before the first crossing: a dip may hide between them.
    inner = g_all[:, :, 1:-1]
    is_low = (inner <= g_all[:, :, :-2]) & (inner <= g_all[:, :, 2:]) & (inner < 0.1)
    is_low &= np.arange(1, n - 1)[None, None, :] < (stop[:, :, None] - 1)
    bracket_rows: list[int] = []
    bracket_signs: list[float] = []
    lo: list[float] = []
    hi: list[float] = []
    for i in range(k):
        for side in range(2):
            sign = 1.0 if side else -1.0
            first = int(stop[i, side])
            bracket = (float(magnitudes[first - 1]), float(magnitudes[first])) if first < n else None
            for index in np.flatnonzero(is_low[i, side]) + 1:
                single = LegProblem(float(batch.L1s[i]), float(batch.L2s[i]), batch.center,
                                    batch.side, batch.psi, batch.threshold)
                dip = _dip_below_zero(single, sign * float(magnitudes[index - 1]),
                                      sign * float(magnitudes[index + 1]))
                if dip is not None:
                    bracket = (float(magnitudes[index - 1]), abs(dip))
                    break
            if bracket is not None:
                bracket_rows.append(i)
                bracket_signs.append(sign)
                lo.append(bracket[0])
                hi.append(bracket[1])
    ends = [((-float(magnitudes[-1]), False), (float(magnitudes[-1]), False)) for _ in range(k)]
    if bracket_rows:
        rows_b = np.array(bracket_rows, dtype=np.intp)
        signs = np.array(bracket_signs)
        # Brackets in |beta|, so that lo is the feasible end on both sides.
        roots = _bracket_root(lambda m: batch.worst(rows_b, signs * m)[0], np.array(lo), np.array(hi),
                              1e-13)
        for i, sign, root in zip(bracket_rows, bracket_signs, roots, strict=True):
            low, high = ends[i]
            if sign < 0:
                ends[i] = ((float(sign * root), True), high)
            else:
                ends[i] = (low, (float(sign * root), True))
    return ends


def _leg_binding(problem: LegProblem, beta: float) -> LegBinding:
    """The candidate point and margin that hold the worst margin at beta (rad)."""
    betas = np.array([beta])
    d_j, d_n = problem.candidates(betas)
    m_a, m_b = problem.margins(d_j, d_n, betas[:, None])
    g, k_float = problem.worst(betas)
    k = int(k_float[0])
    a = float(m_a[0, k])
    b = float(m_b[0, k])
    if math.isnan(a) or math.isnan(b):
        name, value = ASSEMBLY, math.nan
    elif a <= b:
        name, value = M_A, a
    else:
        name, value = M_B, b
    dj = float(d_j[0, k])
    dn = float(d_n[0, k])
    x, y = problem.point(np.array(dj), np.array(dn))
    del g
    return LegBinding(beta, float(x), float(y), dj, dn, name, value)


def beta_range(L1: float, L2: float, side: float, threshold: float = 0.2, *,
               center: tuple[float, float] = (0.0, 0.0), psi: float = ANGLE_B,
               step: float = math.radians(1.0)) -> LegResult:
    """Range of beta (rad) of leg 3 over a square of `side` m around `center` (m), j at psi (rad)
    parallel to a side: the widest [beta_min, beta_max] containing 0 with m_a > T and m_b > T
    at every point of the square. Ends exact to ~1e-13 rad (root refinement), not grid-quantised."""
    return beta_ranges([L1], [L2], side, threshold, center=center, psi=psi, step=step)[0]


def beta_ranges(L1s: Sequence[float], L2s: Sequence[float], side: float, threshold: float = 0.2, *,
                center: tuple[float, float] = (0.0, 0.0), psi: float = ANGLE_B,
                step: float = math.radians(1.0), bindings: bool = True) -> list[LegResult]:
    """`beta_range` of the designs (L1s[i], L2s[i]) (m), evaluated together (same method).

    bindings=False skips the binding points of the ends (None), for maps."""
    problems = [LegProblem(float(a), float(b), center, side, psi, threshold)
                for a, b in zip(L1s, L2s, strict=True)]
    batch = LegBatch(np.array([p.L1 for p in problems]), np.array([p.L2 for p in problems]), center,
                     side, psi, threshold)
    g0 = batch.worst(np.arange(len(problems), dtype=np.intp), np.zeros(len(problems)))[0]
    feasible = [i for i in range(len(problems)) if g0[i] > 0.0]
    results: list[LegResult | None] = [None] * len(problems)
    for i, problem in enumerate(problems):
        if g0[i] > 0.0:
            continue
        binding = _leg_binding(problem, 0.0)
        results[i] = LegResult(
            DesignStatus.EMPTY,
            f"already at beta = 0 the {binding.margin} margin is {binding.value:.4g} <= {threshold:g} "
            f"at (d_j, d_n) = ({binding.d_j:.4g}, {binding.d_n:.4g}) m",
            problem.L1, problem.L2, side, threshold, 0.0, 0.0, binding, binding)
    if feasible:
        sub = LegBatch(batch.L1s[feasible], batch.L2s[feasible], center, side, psi, threshold)
        for i, ((beta_min, found_min), (beta_max, found_max)) in zip(
                feasible, _interval_ends(sub, step, math.pi), strict=True):
            problem = problems[i]
            status = DesignStatus.OK
            reason = "ok"
            if not (found_max and found_min):
                status = DesignStatus.AT_EDGE
                reason = "the interval reaches |beta| = pi (the searched range) without a binding margin"
            results[i] = LegResult(status, reason, problem.L1, problem.L2, side, threshold, beta_min,
                                   beta_max, _leg_binding(problem, beta_min) if bindings else None,
                                   _leg_binding(problem, beta_max) if bindings else None)
    return [r for r in results if r is not None]


@dataclass(frozen=True)
class RowOptimum:
    """Best L2 (m) for one L1 (m) of a map; at_edge when it is the first or last L2 searched."""

    L1: float
    L2: float
    ratio: float
    range: float
    at_edge: bool


@dataclass(frozen=True)
class BetaMap:
    """Range of beta (rad) over a grid: ranges[i, k] for L1s[i], L2s[k] (m)."""

    L1s: FloatArray
    L2s: FloatArray
    side: float
    threshold: float
    ranges: FloatArray
    beta_min: FloatArray
    beta_max: FloatArray
    best: tuple[RowOptimum, ...] = field(default=())


def _map_rows(args: tuple[Sequence[float], Sequence[float], float, float, tuple[float, float], float,
                          float]) -> list[tuple[float, float]]:
    L1s, L2s, side, threshold, center, psi, step = args
    pairs = [(float(a), float(b)) for a in L1s for b in L2s]
    results = beta_ranges([p[0] for p in pairs], [p[1] for p in pairs], side, threshold,
                          center=center, psi=psi, step=step, bindings=False)
    return [(r.beta_min, r.beta_max) for r in results]


def beta_range_map(L1s: Sequence[float], L2s: Sequence[float], side: float, threshold: float = 0.2,
                   *, center: tuple[float, float] = (0.0, 0.0), psi: float = ANGLE_B,
                   step: float = math.radians(1.0), progress: ProgressCallback | None = None,
                   workers: int = 1) -> BetaMap:
    """The range of beta over a grid of (L1, L2) (m): the paper's Fig. 8, and the best L2 per L1.

    Each cell is one `beta_range` call (so the map and a single design agree exactly). workers > 1
    splits the rows over processes.
    """
    l1 = np.asarray(L1s, dtype=np.float64)
    l2 = np.asarray(L2s, dtype=np.float64)
    if l1.ndim != 1 or l2.ndim != 1 or not len(l1) or not len(l2):
        raise InputError("the L1 and L2 grids must be non-empty 1-D sequences")
    bmin = np.zeros((len(l1), len(l2)))
    bmax = np.zeros((len(l1), len(l2)))
    jobs = [([float(a)], [float(b) for b in l2], side, threshold, center, psi, step) for a in l1]
    if workers > 1:
        import multiprocessing

        with multiprocessing.get_context("fork").Pool(workers) as pool:
            for i, row in enumerate(pool.imap(_map_rows, jobs)):
                bmin[i] = [r[0] for r in row]
                bmax[i] = [r[1] for r in row]
                if progress is not None:
                    progress(i + 1, len(l1))
    else:
        for i, job in enumerate(jobs):
            row = _map_rows(job)
            bmin[i] = [r[0] for r in row]
            bmax[i] = [r[1] for r in row]
            if progress is not None:
                progress(i + 1, len(l1))
    ranges = bmax - bmin
    best: list[RowOptimum] = []
    for i, a in enumerate(l1):
        k = int(np.argmax(ranges[i]))
        at_edge = k in (0, len(l2) - 1) or not ranges[i, k] > 0.0
        best.append(RowOptimum(float(a), float(l2[k]), float(l2[k] / a), float(ranges[i, k]), at_edge))
    return BetaMap(l1, l2, side, threshold, ranges, bmin, bmax, tuple(best))


@dataclass(frozen=True)
class RatioResult:
    """Best L2/L1 for one L1 (m) within [ratio_low, ratio_high]: ratio, L2 (m), range (rad)."""

    status: DesignStatus
    reason: str
    L1: float
    ratio: float
    L2: float
    range: float
    ratio_low: float
    ratio_high: float
    samples: FloatArray
    ranges: FloatArray


def best_ratio(L1: float, side: float, threshold: float = 0.2, *, ratio_low: float = 1.0,
               ratio_high: float = 3.0, samples: int = 81, center: tuple[float, float] = (0.0, 0.0),
               psi: float = ANGLE_B) -> RatioResult:
    """The L2/L1 in [ratio_low, ratio_high] with the widest beta range for this L1 (m): a sweep,
    then golden-section refinement around the best sample. Says AT_EDGE when the best is at an
    end of the searched interval (a bound of the search, not an optimum)."""
    if not 0.0 < ratio_low < ratio_high:
        raise InputError(f"ratio interval [{ratio_low}, {ratio_high}]: need 0 < low < high")
    ratios = np.linspace(ratio_low, ratio_high, samples)

    def range_of(ratio: float) -> float:
        return beta_ranges([L1], [ratio * L1], side, threshold, center=center, psi=psi,
                           bindings=False)[0].range

    ranges = np.array([r.range for r in beta_ranges([L1] * samples, list(ratios * L1), side, threshold,
                                                    center=center, psi=psi, bindings=False)])
    k = int(np.argmax(ranges))
    if not ranges[k] > 0.0:
        return RatioResult(DesignStatus.EMPTY, "no ratio in the interval gives a beta range", L1,
                           math.nan, math.nan, 0.0, ratio_low, ratio_high, ratios, ranges)
    a = float(ratios[max(k - 1, 0)])
    b = float(ratios[min(k + 1, samples - 1)])
    best_r, best_range = float(ratios[k]), float(ranges[k])
    for _ in range(40):
        c = b - _GOLDEN * (b - a)
        d = a + _GOLDEN * (b - a)
        fc, fd = range_of(c), range_of(d)
        for r, f in ((c, fc), (d, fd)):
            if f > best_range:
                best_r, best_range = r, f
        if fc > fd:
            b = d
        else:
            a = c
        if b - a < 1e-6:
            break
    edge_tol = 0.5 * (ratio_high - ratio_low) / (samples - 1)
    at_edge = best_r - ratio_low < edge_tol or ratio_high - best_r < edge_tol
    if at_edge:
        end = "upper" if ratio_high - best_r < edge_tol else "lower"
        return RatioResult(DesignStatus.AT_EDGE,
                           f"the widest range is at the {end} edge of the searched range "
                           f"[{ratio_low:g}, {ratio_high:g}]: a bound, not an optimum",
                           L1, best_r, best_r * L1, best_range, ratio_low, ratio_high, ratios, ranges)
    return RatioResult(DesignStatus.OK, "ok", L1, best_r, best_r * L1, best_range, ratio_low,
                       ratio_high, ratios, ranges)


# --------------------------------------------------------------------------------------------
# The machine file: geometry, travel limits
# --------------------------------------------------------------------------------------------

TRAVEL_MARGIN_FRACTION = 0.05
"""Joint travel = the IK range over the square x beta range, widened on each side by this
fraction of the range, at least `TRAVEL_MARGIN_MIN` m."""
TRAVEL_MARGIN_MIN = 0.01
BETA_INSET = math.radians(0.5)
"""The machine's beta range is the design range moved inward by this much (rad) at each end, so
that m_a and m_b stay strictly above the threshold at the ends (the definition's '> T')."""


def joint_travel(geometry: Geometry, workspace: Workspace, beta_low: float, beta_high: float,
                 samples: int = 61) -> list[tuple[float, float]]:
    """(lower, upper) (m) of each joint over the square x [beta_low, beta_high] (rad), with the
    travel margin. Raises ConfigError if some pose of that set is unreachable."""
    half = 0.5 * workspace.side
    side_vec, normal_vec = _frame(workspace.angle)
    u = np.linspace(-half, half, samples)
    beta = np.linspace(beta_low, beta_high, samples)
    uu, vv, bb = np.meshgrid(u, u, beta, indexing="ij")
    x = workspace.center[0] + uu * side_vec[0] + vv * normal_vec[0]
    y = workspace.center[1] + uu * side_vec[1] + vv * normal_vec[1]
    plain = Geometry(L=geometry.L, L1=geometry.L1, L2=geometry.L2, psi=geometry.psi,
                     center=geometry.center, thresholds=geometry.thresholds)
    ik = inverse_kinematics_vec(plain, x, y, bb)
    travel: list[tuple[float, float]] = []
    for name, rho in zip(JOINT_NAMES, (ik.rho1, ik.rho2, ik.rho3), strict=True):
        if np.isnan(rho).any():
            raise ConfigError(f"{name}: some pose of the square x beta range is unreachable")
        lo = float(rho.min())
        hi = float(rho.max())
        margin = max(TRAVEL_MARGIN_MIN, TRAVEL_MARGIN_FRACTION * (hi - lo))
        travel.append((lo - margin, hi + margin))
    return travel


def design_geometry(L: float, square: SquareResult, L1: float, L2: float, leg: LegResult,
                    thresholds: Thresholds, *, velocity: float = 0.5, acceleration: float = 5.0,
                    effort: float = 2000.0, name: str = "designed") -> Geometry:
    """The machine of a design: psi along the square's first side, G = C - L1 n, beta range inset
    by `BETA_INSET`, joint travel from the IK over the square x beta range plus a margin, and
    the dynamic limits (m/s, m/s^2, N)."""
    if leg.status is DesignStatus.EMPTY or leg.range <= 2.0 * BETA_INSET:
        raise ConfigError(f"L1 = {L1} m, L2 = {L2} m: no usable beta range ({leg.reason})")
    beta_low = leg.beta_min + BETA_INSET
    beta_high = leg.beta_max - BETA_INSET
    workspace = square.workspace()
    base = Geometry(L=L, L1=L1, L2=L2, psi=square.angle, center=square.center, thresholds=thresholds,
                    workspace=workspace, beta_range=(beta_low, beta_high), name=name)
    travel = joint_travel(base, workspace, beta_low, beta_high)
    axes = tuple(AxisLimits(lo, hi, velocity, acceleration, effort) for lo, hi in travel)
    limits = JointLimits((axes[0], axes[1], axes[2]))
    return Geometry(L=L, L1=L1, L2=L2, psi=square.angle, center=square.center, thresholds=thresholds,
                    joint_limits=limits, workspace=workspace, beta_range=(beta_low, beta_high),
                    name=name)


__all__ = [
    "ANGLE_A",
    "ANGLE_B",
    "SQUARE_ANGLES",
    "BetaMap",
    "BindingPoint",
    "DesignStatus",
    "LegBatch",
    "LegBinding",
    "LegProblem",
    "LegResult",
    "RatioResult",
    "RowOptimum",
    "SquareCheck",
    "SquareResult",
    "Status",
    "band_margin",
    "best_ratio",
    "beta_range",
    "beta_range_map",
    "beta_ranges",
    "check_square",
    "design_geometry",
    "joint_travel",
    "largest_square",
    "useful_workspaces",
]
