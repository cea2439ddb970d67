"""Properties over dense grids and hypothesis-generated poses: FK(IK(X)) = X, IK(FK(q)) = q to
1e-12 in the well-conditioned reachable set, and the scalar and vectorised paths agree to 1e-12
everywhere (statuses included, NaN where the scalar path has no value)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pkm_controller import kinematics as kin
from pkm_controller.kinematics import MARGIN_NAMES, Geometry, Status

GEOMETRIES = {
    "paper": Geometry.paper_default(),  # with joint limits: OUT_OF_LIMITS appears on the grids
    "odd": Geometry(L=1.3, L1=0.7, L2=1.5, psi=0.3, center=(0.1, -0.15), name="odd"),
}
# Round trips hold to 1e-12 where the problem is well conditioned: every singularity measure
# at least this far from zero (the error of DK grows like eps / margin near a singularity).
CONDITIONING = 0.05


def well_conditioned(m: kin.Margins | None) -> bool:
    return m is not None and min(m.det_a, m.serial_1, m.serial_2, m.m_a, m.m_b) > CONDITIONING


def roundtrip_pose(g: Geometry, pose: tuple[float, float, float]) -> None:
    ik = kin.inverse_kinematics(g, *pose)
    if not well_conditioned(ik.margins):
        return
    assert ik.joints is not None
    fk = kin.direct_kinematics(g, *ik.joints)
    assert fk.pose is not None, fk.reason
    assert fk.status is ik.status, (fk.reason, ik.reason)
    assert max(abs(a - b) for a, b in zip(fk.pose, pose, strict=True)) <= 1e-12, (pose, fk.pose)


@pytest.mark.parametrize("name", GEOMETRIES)
def test_fk_of_ik_on_a_dense_grid(name):
    g = GEOMETRIES[name]
    checked = 0
    for x in np.linspace(-0.95, 0.95, 21) * g.L:
        for y in np.linspace(-0.95, 0.95, 21) * g.L:
            for beta in np.linspace(-1.4, 1.4, 9):
                roundtrip_pose(g, (float(x), float(y), float(beta)))
                checked += well_conditioned(kin.margins(g, float(x), float(y), float(beta)))
    assert checked > 1500  # the grid really covers the reachable set


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(name=st.sampled_from(sorted(GEOMETRIES)),
       u=st.floats(-0.99, 0.99), v=st.floats(-0.99, 0.99), beta=st.floats(-math.pi, math.pi))
def test_fk_of_ik_hypothesis(name, u, v, beta):
    g = GEOMETRIES[name]
    pose = (u * g.L, v * g.L, beta)
    assume(well_conditioned(kin.margins(g, *pose)))
    roundtrip_pose(g, pose)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(name=st.sampled_from(sorted(GEOMETRIES)),
       r1=st.floats(-2.0, 0.0), r2=st.floats(-2.0, 0.0), r3=st.floats(-3.0, 0.5))
def test_ik_of_fk_hypothesis(name, r1, r2, r3):
    g = GEOMETRIES[name]
    q = (r1 * g.L, r2 * g.L, r3 * g.L2 / 1.8)
    fk = kin.direct_kinematics(g, *q)
    assume(fk.pose is not None and well_conditioned(fk.margins))
    assert fk.pose is not None
    ik = kin.inverse_kinematics(g, *fk.pose)
    assert ik.joints is not None
    assert max(abs(a - b) for a, b in zip(ik.joints, q, strict=True)) <= 1e-12, (q, ik.joints)


def assert_scalar_matches_vector(g: Geometry, xs: np.ndarray, ys: np.ndarray, bs: np.ndarray) -> set[Status]:
    vec = kin.inverse_kinematics_vec(g, xs, ys, bs)
    seen = set()
    for i in range(xs.size):
        scalar = kin.inverse_kinematics(g, float(xs[i]), float(ys[i]), float(bs[i]))
        seen.add(scalar.status)
        assert Status.from_code(int(vec.status[i])) is scalar.status, (xs[i], ys[i], bs[i], scalar.reason)
        joints_v = (vec.rho1[i], vec.rho2[i], vec.rho3[i])
        if scalar.joints is None:
            assert all(math.isnan(v) for v in joints_v)
            assert all(math.isnan(getattr(vec.margins, n)[i]) for n in MARGIN_NAMES)
            continue
        np.testing.assert_allclose(joints_v, scalar.joints, rtol=0, atol=1e-12)
        assert scalar.margins is not None
        for n in MARGIN_NAMES:
            a = getattr(scalar.margins, n)
            b = getattr(vec.margins, n)[i]
            assert a == b or abs(a - b) <= 1e-12 * max(1.0, abs(a)), (n, a, b)
    return seen


@pytest.mark.parametrize("name", GEOMETRIES)
def test_scalar_and_vector_paths_agree_on_a_grid_beyond_the_reach(name):
    g = GEOMETRIES[name]
    grid = np.meshgrid(np.linspace(-1.1, 1.1, 23) * g.L, np.linspace(-1.1, 1.1, 23) * g.L,
                       np.linspace(-2.5, 2.5, 7), indexing="ij")
    xs, ys, bs = (a.ravel() for a in grid)
    seen = assert_scalar_matches_vector(g, xs, ys, bs)
    assert Status.UNREACHABLE in seen and Status.OK in seen and Status.SINGULAR in seen
    if g.joint_limits is not None:
        assert Status.OUT_OF_LIMITS in seen


@settings(max_examples=150, deadline=None)
@given(name=st.sampled_from(sorted(GEOMETRIES)),
       poses=st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-4.0, 4.0)),
                      min_size=1, max_size=8))
def test_scalar_and_vector_paths_agree_hypothesis(name, poses):
    g = GEOMETRIES[name]
    arr = np.array(poses, dtype=float)
    assert_scalar_matches_vector(g, arr[:, 0] * g.L, arr[:, 1] * g.L, arr[:, 2])


def test_vector_helpers_agree_with_margins_vec():
    g = GEOMETRIES["odd"]
    xs, ys, bs = np.random.default_rng(7).uniform(-1.0, 1.0, (3, 500))
    m = kin.margins_vec(g, xs, ys, bs)
    l1, l2 = kin.translational_lambdas_vec(g.L, xs, ys)
    m_a, m_b = kin.leg3_margins_vec(g.L1, g.L2, g.psi, g.center, xs, ys, bs)
    reachable = ~np.isnan(m.m_a)  # margins_vec is NaN wherever the whole pose is unreachable
    assert 100 < reachable.sum() < 500
    for full, part in ((m.lambda_1, l1), (m.lambda_2, l2), (m.m_a, m_a), (m.m_b, m_b)):
        np.testing.assert_array_equal(full[reachable], part[reachable])
    # The helpers are NaN only where their own leg cannot reach.
    np.testing.assert_array_equal(np.isnan(l1), (np.abs(xs) >= g.L) | (np.abs(ys) >= g.L))


def test_vectorised_blocks_give_the_same_result_as_one_pass():
    # Over 32768 poses the vectorised IK works block by block; the result must not depend on it.
    g = GEOMETRIES["paper"]
    rng = np.random.default_rng(3)
    xs, ys, bs = rng.uniform(-1.05, 1.05, (3, 300, 250))
    big = kin.inverse_kinematics_vec(g, xs, ys, bs)
    assert big.status.shape == big.rho3.shape == big.margins.m_b.shape == (300, 250)
    for rows in (slice(0, 100), slice(100, 200), slice(200, 300)):  # 25000 poses: one pass each
        small = kin.inverse_kinematics_vec(g, xs[rows], ys[rows], bs[rows])
        np.testing.assert_array_equal(big.status[rows], small.status)
        for name in ("rho1", "rho2", "rho3"):
            np.testing.assert_array_equal(getattr(big, name)[rows], getattr(small, name))
        for name in MARGIN_NAMES:
            np.testing.assert_array_equal(getattr(big.margins, name)[rows], getattr(small.margins, name))
    assert len(set(big.status.ravel().tolist())) >= 3
    # Broadcasting a scalar beta against large x, y arrays also works blockwise.
    one_beta = kin.inverse_kinematics_vec(g, xs, ys, 0.25)
    assert one_beta.rho1.shape == (300, 250)
    reached = one_beta.status != Status.UNREACHABLE.code
    assert 10_000 < reached.sum() < xs.size
    expected_rho1 = xs - np.sqrt(np.clip(1.0 - ys**2, 0.0, None))  # spec: x - sqrt(L^2 - y^2)
    np.testing.assert_allclose(one_beta.rho1[reached], expected_rho1[reached], rtol=0, atol=1e-15)
