"""Properties of the design method (pkm_controller.design): paper sections 3.3 and 3.4.

No expected number is copied from the implementation: each test checks a defining property of
the result against an independent evaluation of the kinematics (dense sampling), or a symmetry.
"""

from __future__ import annotations

import ast
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from pkm_controller import design
from pkm_controller.cli.main import main as pkm_main
from pkm_controller.errors import ConfigError, InputError
from pkm_controller.kinematics import (
    Thresholds,
    inverse_kinematics,
    leg3_margins_vec,
    translational_lambdas_vec,
)
from pkm_controller.machine import dump_machine, parse_machine

L = 1.0
BAND = Thresholds()
T = 0.2


@pytest.fixture(scope="module")
def squares() -> dict[str, design.SquareResult]:
    return design.useful_workspaces(L, BAND)


def _square_points(center, side, angle, n_edge=20001, n_inner=401):
    """Dense points of a square: its boundary (n_edge per side) and an interior grid (m)."""
    half = 0.5 * side
    s = np.linspace(-half, half, n_edge)
    edges_u = np.concatenate([s, s, np.full(n_edge, half), np.full(n_edge, -half)])
    edges_v = np.concatenate([np.full(n_edge, half), np.full(n_edge, -half), s, s])
    g = np.linspace(-half, half, n_inner)
    gu, gv = (a.ravel() for a in np.meshgrid(g, g))
    u = np.concatenate([edges_u, gu])
    v = np.concatenate([edges_v, gv])
    c, sn = math.cos(angle), math.sin(angle)
    return center[0] + u * c - v * sn, center[1] + u * sn + v * c


def _band_extremes(center, side, angle):
    x, y = _square_points(center, side, angle)
    lambda_1, lambda_2 = translational_lambdas_vec(L, x, y)
    return np.min(lambda_1), np.max(lambda_2), bool(np.isnan(lambda_1).any())


# ------------------------------------------------------------------------------------ 3.3

def test_lambda_is_one_at_the_isotropic_point():
    lambda_1, lambda_2 = translational_lambdas_vec(L, 0.0, 0.0)
    assert float(lambda_1) == pytest.approx(1.0, abs=1e-12)
    assert float(lambda_2) == pytest.approx(1.0, abs=1e-12)
    # The band margin at S is the distance of 1 from the nearer bound, in log scale.
    expected = min(math.log(1.0 / BAND.lambda_min), math.log(BAND.lambda_max))
    assert float(design.band_margin(L, 0.0, 0.0, BAND)) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("kind", ["a", "b"])
def test_optimal_square_is_inside_the_band_everywhere(squares, kind):
    sq = squares[kind]
    assert sq.status is design.DesignStatus.OK
    assert sq.area == pytest.approx(sq.side ** 2, rel=1e-12)
    lambda_1_min, lambda_2_max, unreachable = _band_extremes(sq.center, sq.side, sq.angle)
    assert not unreachable
    assert lambda_1_min >= BAND.lambda_min - 1e-9
    assert lambda_2_max <= BAND.lambda_max + 1e-9


@pytest.mark.parametrize("kind", ["a", "b"])
def test_binding_points_reach_the_band_edge_on_the_square_boundary(squares, kind):
    sq = squares[kind]
    assert sq.binding, "an optimal square must touch the band somewhere"
    c, s = math.cos(sq.angle), math.sin(sq.angle)
    for p in sq.binding:
        lambda_1, lambda_2 = (float(v) for v in translational_lambdas_vec(L, p.x, p.y))
        at_lower = abs(lambda_1 - BAND.lambda_min) < 1e-6
        at_upper = abs(lambda_2 - BAND.lambda_max) < 1e-6
        assert at_lower or at_upper, (p, lambda_1, lambda_2)
        if p.bound == design.LAMBDA_1_BOUND:
            assert at_lower
        if p.bound == design.LAMBDA_2_BOUND:
            assert at_upper
        # On the boundary of the square: Chebyshev norm in the square's frame = half-side.
        dx, dy = p.x - sq.center[0], p.y - sq.center[1]
        u, v = dx * c + dy * s, -dx * s + dy * c
        assert max(abs(u), abs(v)) == pytest.approx(0.5 * sq.side, abs=1e-6)


@pytest.mark.parametrize("kind", ["a", "b"])
def test_a_larger_square_fails(squares, kind):
    sq = squares[kind]
    lambda_1_min, lambda_2_max, unreachable = _band_extremes(sq.center, sq.side + 1e-4, sq.angle)
    assert unreachable or lambda_1_min < BAND.lambda_min or lambda_2_max > BAND.lambda_max
    # Nor does a square 1e-4 m larger fit anywhere near: centres around the optimum (the search
    # over the centre, checked by the independent square check).
    rng = np.random.default_rng(5)
    for offset in rng.uniform(-0.05, 0.05, size=(12, 2)):
        centre = (sq.center[0] + offset[0], sq.center[1] + offset[1])
        check = design.check_square(L, centre, sq.side + 1e-4, sq.angle, BAND, edge_samples=1500,
                                    interior_samples=61)
        assert check.min_margin < 0.0


def test_lambda_field_symmetry_and_the_optima(squares):
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.95, 0.95, size=(2, 500))
    base = translational_lambdas_vec(L, x, y)
    for mx, my in ((y, x), (-x, -y), (-y, -x)):
        mirrored = translational_lambdas_vec(L, mx, my)
        np.testing.assert_allclose(mirrored[0], base[0], rtol=1e-10)
        np.testing.assert_allclose(mirrored[1], base[1], rtol=1e-10)
    for sq in squares.values():
        # The mirror image of the optimal square about x = y (and through S) is a square of the
        # same orientation class and must also fit: it has the same side.
        for cx, cy in ((sq.center[1], sq.center[0]), (-sq.center[0], -sq.center[1])):
            check = design.check_square(L, (cx, cy), sq.side, sq.angle, BAND)
            assert check.min_margin >= -1e-9
        # The symmetric optimum: S (the centre on both symmetry lines) is as good as the centre found.
        check = design.check_square(L, (0.0, 0.0), sq.side - 1e-9, sq.angle, BAND)
        assert check.min_margin >= 0.0
    # Binding points come in symmetric sets: the point reflection of each is a binding point too.
    for sq in squares.values():
        for p in sq.binding:
            assert any(math.hypot(p.x + q.x, p.y + q.y) < 1e-5 for q in sq.binding)


def test_optima_agree_with_the_closed_forms_of_their_contacts(squares):
    # Derived by hand (not from the tool). On the diagonal x = y = t: A = [[c, t], [t, c]] with
    # c = sqrt(1 - t^2), B = c I, so lambda_2 = c / (c - t); lambda_2 = 3 gives t^2 = 4/13, and a
    # square (a) around S with corners there has side 2 t. On the axis x = 0: J = [[1, -k], [0, 1]]
    # with k = y / sqrt(1 - y^2), a shear (lambda_1 lambda_2 = 1, lambda_2 - lambda_1 = k);
    # lambda_2 = 3 gives k = 8/3, y = 8 / sqrt(73), and a 45-deg square around S with corners on
    # the axes has side sqrt(2) y. The search (which does not assume a centre) must land there.
    assert squares["a"].side == pytest.approx(2.0 * math.sqrt(4.0 / 13.0), abs=1e-6)
    assert squares["b"].side == pytest.approx(math.sqrt(2.0) * 8.0 / math.sqrt(73.0), abs=1e-6)
    for sq in squares.values():
        assert math.hypot(*sq.center) < 1e-4


def test_the_optimum_scales_with_the_leg_length(squares):
    # J is dimensionless and depends on (x / L, y / L) only: the squares scale with L.
    scaled = design.largest_square(2.0, design.ANGLE_B, BAND, kind="b")
    assert scaled.side == pytest.approx(2.0 * squares["b"].side, abs=2e-6)
    assert math.hypot(scaled.center[0] - 2.0 * squares["b"].center[0],
                      scaled.center[1] - 2.0 * squares["b"].center[1]) < 2e-4


def test_erosion_grid_and_refined_side_agree(squares):
    for sq in squares.values():
        # The grid erosion (step 2 sqrt(2) L / 200) is a coarse lower/upper estimate of the side.
        assert abs(sq.side - sq.grid_side) < 0.05


def test_check_square_sees_an_interior_violation():
    # A square around S but far too large: the check must report a negative margin.
    check = design.check_square(L, (0.0, 0.0), 1.9, 0.0, BAND)
    assert check.min_margin < 0.0


def test_invalid_configuration_raises():
    with pytest.raises(ConfigError):
        design.largest_square(-1.0, 0.0)
    with pytest.raises(InputError):
        design.beta_range(1.0, -1.8, 1.0)


# ------------------------------------------------------------------------------------ 3.4

def _dense_worst(L1, L2, side, beta, psi=design.ANGLE_B, n=161):
    """min over a dense grid of the square (centre S) of min(m_a, m_b), from the kinematics."""
    u = np.linspace(-0.5 * side, 0.5 * side, n)
    dj, dn = (a.ravel() for a in np.meshgrid(u, u))
    c, s = math.cos(psi), math.sin(psi)
    x = dj * c - dn * s
    y = dj * s + dn * c
    m_a, m_b = leg3_margins_vec(L1, L2, psi, (0.0, 0.0), x, y, beta)
    worst = np.minimum(m_a, m_b)
    return -np.inf if np.isnan(worst).any() else float(worst.min())


def test_candidate_points_hold_the_minimum_over_the_square():
    rng = np.random.default_rng(7)
    for _ in range(60):
        L1 = float(rng.uniform(0.2, 2.0))
        L2 = float(rng.uniform(0.8, 4.0))
        side = float(rng.uniform(0.3, 1.4))
        beta = float(rng.uniform(-math.pi, math.pi))
        problem = design.LegProblem(L1, L2, (0.0, 0.0), side, design.ANGLE_B, T)
        worst = float(problem.worst(np.array([beta]))[0][0]) + T
        dense = _dense_worst(L1, L2, side, beta)
        if dense == -np.inf:
            assert worst == -np.inf
            continue
        # No point of the dense grid is worse than the candidates' minimum, and the candidates
        # are points of the square (so not much better than the grid).
        assert worst <= dense + 1e-12
        assert worst >= dense - 2e-2


@pytest.mark.parametrize("L1,L2,kind", [(1.0, 1.8, "b"), (0.7, 2.5, "b"), (1.0, 1.8, "a")])
def test_beta_interval_ends_where_a_margin_equals_the_threshold(squares, L1, L2, kind):
    sq = squares[kind]
    result = design.beta_range(L1, L2, sq.side, T, center=sq.center, psi=sq.angle)
    assert result.status is design.DesignStatus.OK
    assert result.beta_min < 0.0 < result.beta_max
    for end, outward, binding in ((result.beta_max, 1.0, result.binding_max),
                                  (result.beta_min, -1.0, result.binding_min)):
        # At the end every point of the square is at or above the threshold...
        assert _dense_worst(L1, L2, sq.side, end, sq.angle) >= T - 1e-9
        # ...and the named margin equals T at the named point (from the kinematics directly).
        m_a, m_b = leg3_margins_vec(L1, L2, sq.angle, sq.center, binding.x, binding.y, end)
        value = float(m_a) if binding.margin == design.M_A else float(m_b)
        assert value == pytest.approx(T, abs=1e-9)
        # Just outside the end, that point is below the threshold; just inside, above.
        m_a, m_b = leg3_margins_vec(L1, L2, sq.angle, sq.center, binding.x, binding.y,
                                    end + outward * 1e-5)
        assert min(float(m_a), float(m_b)) < T
    # Inside the interval every sampled point of the square is above the threshold.
    for beta in np.linspace(result.beta_min, result.beta_max, 25)[1:-1]:
        assert _dense_worst(L1, L2, sq.side, float(beta), sq.angle, n=61) > T


def test_no_range_when_beta_zero_already_fails():
    # L2 shorter than the half-diagonal of the square: leg 3 cannot even reach the corners.
    result = design.beta_range(1.0, 0.5, 1.3, T)
    assert result.status is design.DesignStatus.EMPTY
    assert result.range == 0.0
    assert _dense_worst(1.0, 0.5, 1.3, 0.0) <= T


def test_map_and_single_design_agree(squares):
    sq = squares["b"]
    l1s = [0.5, 1.0, 1.7]
    l2s = [0.6, 1.5, 1.8, 3.2]
    beta_map = design.beta_range_map(l1s, l2s, sq.side, T, center=sq.center, psi=sq.angle)
    for i, a in enumerate(l1s):
        for k, b in enumerate(l2s):
            single = design.beta_range(a, b, sq.side, T, center=sq.center, psi=sq.angle)
            assert beta_map.ranges[i, k] == pytest.approx(single.range, abs=1e-9)
            assert beta_map.beta_min[i, k] == pytest.approx(single.beta_min, abs=1e-9)
        best = beta_map.best[i]
        assert best.range == pytest.approx(float(np.max(beta_map.ranges[i])), abs=1e-12)
        assert best.at_edge == (best.L2 in (l2s[0], l2s[-1]) or best.range <= 0.0)


def test_best_ratio_says_when_it_is_on_the_edge(squares):
    sq = squares["b"]
    # On an interval where the range increases monotonically the best is the upper end: the tool
    # must call it a bound, not an optimum.
    ratios = np.linspace(1.0, 1.3, 7)
    ranges = [design.beta_range(1.0, r, sq.side, T, center=sq.center, psi=sq.angle).range for r in ratios]
    assert all(b > a for a, b in itertools.pairwise(ranges))
    result = design.best_ratio(1.0, sq.side, T, ratio_low=1.0, ratio_high=1.3, samples=7,
                               center=sq.center, psi=sq.angle)
    assert result.status is design.DesignStatus.AT_EDGE
    assert result.ratio == pytest.approx(1.3, abs=0.03)
    assert result.range >= max(ranges) - 1e-12


# ------------------------------------------------------------------------ machine file, CLI

def test_exported_geometry_round_trips_and_covers_the_workspace(squares):
    sq = squares["b"]
    leg = design.beta_range(1.0, 1.8, sq.side, T, center=sq.center, psi=sq.angle)
    geometry = design.design_geometry(L, sq, 1.0, 1.8, leg, BAND, name="test")
    assert parse_machine(dump_machine(geometry)) == geometry
    assert geometry.psi == pytest.approx(sq.angle)
    low, high = geometry.beta_range
    assert leg.beta_min < low < 0.0 < high < leg.beta_max
    # Every corner of the square at both ends of beta is reachable and inside the joint travel.
    for x, y in geometry.workspace.corners():
        for beta in (low, 0.0, high):
            ik = inverse_kinematics(geometry, x, y, beta)
            assert ik.joints is not None
            for value, axis in zip(ik.joints, geometry.joint_limits.axes, strict=True):
                assert axis.lower < value < axis.upper


def test_cli_json_outputs(capsys, tmp_path: Path):
    assert pkm_main(["design", "workspace", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for kind in ("a", "b"):
        assert set(out[kind]) >= {"side", "area", "center"}
        assert out[kind]["area"] == pytest.approx(out[kind]["side"] ** 2)
        assert out[kind]["verified_inside"] and out[kind]["larger_side_fails"]
    assert pkm_main(["design", "leg", "--square", "1.0", "--json"]) == 0
    leg = json.loads(capsys.readouterr().out)
    assert leg["range_deg"] == pytest.approx(leg["beta_max"] - leg["beta_min"])
    assert leg["beta_min"] < 0.0 < leg["beta_max"]
    # A design with no range is an outcome, exit 1, not an error.
    assert pkm_main(["design", "leg", "--square", "1.3", "--l2", "0.5", "--json"]) == 1
    capsys.readouterr()
    target = tmp_path / "machine.yaml"
    assert pkm_main(["design", "export", "--square", "b", "--l1", "1", "--l2", "1.8",
                     "--output", str(target)]) == 0
    text = target.read_text()
    assert "./pkm design export --square b --l1 1 --l2 1.8" in text
    geometry = parse_machine(text)
    assert geometry.L2 == 1.8 and geometry.workspace is not None
    # Bad input is an input error (exit 4), not a crash.
    assert pkm_main(["design", "leg", "--l1-grid", "2", "1", "5", "--map"]) == 4


def test_design_core_imports_only_numpy_and_the_standard_library():
    source = Path(design.__file__).read_text()
    allowed = {"numpy", "pkm_controller"}
    for node in ast.walk(ast.parse(source)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            top = name.split(".")[0]
            assert top in allowed or top in sys.stdlib_module_names or top == "__future__", name


def test_design_plot_writes_pngs(tmp_path: Path, capsys):
    assert pkm_main(["design", "plot", "--output-dir", str(tmp_path), "--map-size", "4",
                     "--workers", "1"]) == 0
    capsys.readouterr()
    for name in ("workspace.png", "beta_map.png", "leg3_margins.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
