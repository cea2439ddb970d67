"""Behaviour of the kinematics core against an independent oracle built from the spec's points.

The oracle below builds the spec's points (A1, A2, P, B3, A3, G) as 3-d vectors and takes the
margins and Jacobians from their definitions (dot products, numpy SVD, finite differences), not
from the closed forms the module uses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pkm_controller import kinematics as kin
from pkm_controller.errors import ConfigError
from pkm_controller.kinematics import (
    AxisLimits,
    Geometry,
    JointLimits,
    Status,
    Thresholds,
    Workspace,
)

PAPER = Geometry.paper_default()
# Off-centre, asymmetric machine so that C, psi and L enter every formula non-trivially.
ODD = Geometry(L=1.3, L1=0.7, L2=1.5, psi=0.3, center=(0.1, -0.15), name="odd")
E3 = np.array([0.0, 0.0, 1.0])


def spec_points(g: Geometry, x: float, y: float, beta: float, rho: tuple[float, float, float]):
    """P, A1, A2, B3, A3 of the spec for pose and joints (3-d vectors)."""
    j = np.array([math.cos(g.psi), math.sin(g.psi), 0.0])
    n = np.cross(E3, j)
    p = np.array([x, y, 0.0])
    c = np.array([g.center[0], g.center[1], 0.0])
    b3 = p - g.L1 * (math.cos(beta) * n + math.sin(beta) * E3)
    a3 = c - g.L1 * n + rho[2] * E3
    a1 = np.array([rho[0], 0.0, 0.0])
    a2 = np.array([0.0, rho[1], 0.0])
    return p, a1, a2, b3, a3, j


def oracle_margins(g: Geometry, x: float, y: float, beta: float, rho: tuple[float, float, float]):
    p, a1, a2, b3, a3, j = spec_points(g, x, y, beta, rho)
    A = np.array([(p - a1)[:2], (p - a2)[:2]])
    B = np.diag([(p - a1)[0], (p - a2)[1]])
    sv = np.linalg.svd(np.linalg.solve(A, B), compute_uv=False)
    w3 = b3 - a3
    return {
        "lambda_1": sv.min(), "lambda_2": sv.max(),
        "det_a": np.linalg.det(A) / g.L**2,
        "serial_1": (p - a1)[0] / g.L, "serial_2": (p - a2)[1] / g.L,
        "m_a": w3 @ E3 / np.linalg.norm(w3),
        "m_b": w3 @ np.cross(j, p - b3) / (np.linalg.norm(w3) * np.linalg.norm(p - b3)),
    }


POSES = [(0.0, 0.0, 0.0), (0.2, -0.1, 0.5), (-0.3, 0.25, -0.7), (0.1, 0.35, 0.2), (-0.4, -0.45, 0.9)]


# ------------------------------------------------------------------------ urgent vectorised API

def test_translational_lambdas_vec_match_svd_of_spec_jacobian():
    xs = np.array([0.0, 0.3, -0.5, 0.6, -0.8])
    ys = np.array([0.0, -0.2, 0.4, 0.5, -0.7])
    l1, l2 = kin.translational_lambdas_vec(1.0, xs, ys)
    for i, (x, y) in enumerate(zip(xs, ys, strict=True)):
        rho = kin.inverse_kinematics(Geometry(L2=3.0), x, y, 0.0).joints
        ref = oracle_margins(Geometry(L2=3.0), x, y, 0.0, rho)
        assert l1[i] == pytest.approx(ref["lambda_1"], rel=1e-12)
        assert l2[i] == pytest.approx(ref["lambda_2"], rel=1e-12)
        assert l1[i] <= l2[i]


def test_translational_lambdas_vec_broadcasts_and_marks_unreachable_nan():
    l1, l2 = kin.translational_lambdas_vec(2.0, np.linspace(-2.5, 2.5, 11)[:, None], np.array([0.0, 1.9]))
    assert l1.shape == l2.shape == (11, 2)
    outside = np.abs(np.linspace(-2.5, 2.5, 11)) >= 2.0
    assert np.isnan(l1[outside]).all() and np.isnan(l2[outside]).all()
    assert np.isfinite(l1[~outside]).all()
    # |y| = L exactly is unreachable too.
    assert np.isnan(kin.translational_lambdas_vec(1.0, 0.0, 1.0)[0])


def test_lambda_2_is_inf_on_the_parallel_singularity_and_lambda_1_finite():
    # det A = 0 on x^2 + y^2 = L^2 with x y > 0: legs 1 and 2 colinear.
    x = y = math.sqrt(0.5)
    l1, l2 = kin.translational_lambdas_vec(1.0, x, y)
    assert l2 > 1e12 and np.isfinite(l1)


def test_leg3_margins_vec_match_the_spec_definitions():
    g = ODD
    xs = np.array([0.1, 0.3, -0.2, 0.0])
    ys = np.array([-0.15, 0.1, -0.4, 0.2])
    betas = np.array([0.0, 0.6, -0.9, 1.2])
    m_a, m_b = kin.leg3_margins_vec(g.L1, g.L2, g.psi, g.center, xs, ys, betas)
    for i in range(len(xs)):
        result = kin.inverse_kinematics(g, xs[i], ys[i], betas[i])
        assert result.joints is not None
        ref = oracle_margins(g, xs[i], ys[i], betas[i], result.joints)
        assert m_a[i] == pytest.approx(ref["m_a"], abs=1e-12)
        assert m_b[i] == pytest.approx(ref["m_b"], abs=1e-12)


def test_leg3_margins_vec_nan_where_leg3_does_not_assemble():
    # |d_j| > L2: P is further than L2 from the guide line along j.
    m_a, m_b = kin.leg3_margins_vec(1.0, 1.8, 0.0, (0.0, 0.0), np.array([0.0, 2.0]), 0.0, 0.0)
    assert m_a[0] == pytest.approx(1.0) and m_b[0] == pytest.approx(1.0)
    assert np.isnan(m_a[1]) and np.isnan(m_b[1])


def test_placement_rule_at_center_beta_zero():
    # Spec: at P = C and beta = 0, B3 = G and rho3 = -L2, m_a = m_b = 1.
    result = kin.inverse_kinematics(ODD, ODD.center[0], ODD.center[1], 0.0)
    assert result.status is Status.OK
    assert result.joints is not None and result.margins is not None
    assert result.joints[2] == pytest.approx(-ODD.L2, abs=1e-15)
    assert result.margins.m_a == pytest.approx(1.0) and result.margins.m_b == pytest.approx(1.0)


# ------------------------------------------------------------------------ configuration types

def test_thresholds_defaults_are_the_papers_and_bad_orders_raise():
    t = Thresholds()
    assert (t.lambda_min, t.lambda_max, t.leg3_min, t.singular_tolerance) == (1 / 3, 3.0, 0.2, 1e-6)
    for bad in (dict(lambda_min=3.0, lambda_max=1 / 3), dict(lambda_min=-1.0),
                dict(leg3_min=1e-9), dict(singular_tolerance=math.nan)):
        with pytest.raises(ConfigError):
            Thresholds(**bad)


def test_geometry_rejects_invalid_configuration():
    for bad in (dict(L=0.0), dict(L1=-1.0), dict(L2=math.inf), dict(psi=math.nan),
                dict(beta_range=(0.1, 0.5)), dict(center=(0.0, math.nan))):
        with pytest.raises(ConfigError):
            Geometry(**bad)
    with pytest.raises(ConfigError):
        AxisLimits(-0.3, -1.5, 0.5, 5.0, 2000.0)
    with pytest.raises(ConfigError):
        AxisLimits(-1.5, -0.3, 0.0, 5.0, 2000.0)


def test_paper_default_is_the_papers_machine_and_its_limits_hold_the_square():
    g = Geometry.paper_default()
    assert (g.L, g.L1, g.L2, g.psi) == (1.0, 1.0, 1.8, math.pi / 4)
    assert g.workspace is not None and g.joint_limits is not None
    # Every corner and the centre of the square over the beta range is OK (inside the limits).
    for cx, cy in (*g.workspace.corners(), g.workspace.center):
        for beta in (g.beta_range[0], 0.0, g.beta_range[1]):
            assert kin.inverse_kinematics(g, cx, cy, beta).status is Status.OK, (cx, cy, beta)


def test_workspace_contains_the_rotated_square():
    w = Workspace((0.1, -0.2), 0.4, math.pi / 4)
    assert w.contains(0.1, -0.2)
    for cx, cy in w.corners():
        assert w.contains(cx, cy)
    # Half-diagonal along e1 is 0.2 sqrt 2 = 0.283 at 45 deg: inside at 0.27, outside at 0.3.
    assert w.contains(0.1 + 0.27, -0.2) and not w.contains(0.1 + 0.3, -0.2)
    assert not w.contains(0.1 + 0.2, -0.2 + 0.2)


# ------------------------------------------------------------------------ scalar IK / DK

@pytest.mark.parametrize("g", [PAPER, ODD], ids=["paper", "odd"])
@pytest.mark.parametrize("pose", POSES)
def test_ik_satisfies_the_leg_length_constraints(g, pose):
    result = kin.inverse_kinematics(g, *pose)
    assert result.status is Status.OK, result.reason
    assert result.joints is not None
    p, a1, a2, b3, a3, _j = spec_points(g, *pose, result.joints)
    assert np.linalg.norm(p - a1) == pytest.approx(g.L, abs=1e-14)
    assert np.linalg.norm(p - a2) == pytest.approx(g.L, abs=1e-14)
    assert np.linalg.norm(b3 - a3) == pytest.approx(g.L2, abs=1e-14)
    # Working mode / branch of the spec.
    assert (p - a1)[0] > 0 and (p - a2)[1] > 0 and (b3 - a3)[2] > 0


@pytest.mark.parametrize("g", [PAPER, ODD], ids=["paper", "odd"])
@pytest.mark.parametrize("pose", POSES)
def test_margins_match_the_oracle(g, pose):
    result = kin.inverse_kinematics(g, *pose)
    assert result.joints is not None and result.margins is not None
    ref = oracle_margins(g, *pose, result.joints)
    for name, value in ref.items():
        assert getattr(result.margins, name) == pytest.approx(value, rel=1e-10, abs=1e-12), name
    assert kin.margins(g, *pose) == result.margins


@pytest.mark.parametrize("g", [PAPER, ODD], ids=["paper", "odd"])
@pytest.mark.parametrize("pose", POSES)
def test_fk_inverts_ik(g, pose):
    ik = kin.inverse_kinematics(g, *pose)
    assert ik.joints is not None
    fk = kin.direct_kinematics(g, *ik.joints)
    assert fk.status is Status.OK, fk.reason
    assert fk.pose is not None
    np.testing.assert_allclose(fk.pose, pose, rtol=0, atol=1e-12)
    assert fk.margins is not None and ik.margins is not None
    np.testing.assert_allclose(list(fk.margins.as_dict().values()), list(ik.margins.as_dict().values()),
                               rtol=1e-10, atol=1e-12)


def test_isotropic_point():
    ik = kin.inverse_kinematics(PAPER, 0.0, 0.0, 0.0)
    assert ik.joints == (-1.0, -1.0, -1.8)
    assert ik.margins is not None
    assert (ik.margins.lambda_1, ik.margins.lambda_2) == (1.0, 1.0)
    jac = kin.jacobians_translational(1.0, 0.0, 0.0)
    assert jac is not None
    np.testing.assert_array_equal(jac.J, np.eye(2))


def fd_jacobian_of_ik(g: Geometry, pose: tuple[float, float, float], step: float = 1e-6) -> np.ndarray:
    """d rho / d X by central differences of the IK; J is its inverse."""
    cols = []
    for k in range(3):
        plus = list(pose)
        minus = list(pose)
        plus[k] += step
        minus[k] -= step
        jp = kin.inverse_kinematics(g, *plus).joints
        jm = kin.inverse_kinematics(g, *minus).joints
        assert jp is not None and jm is not None
        cols.append((np.array(jp) - np.array(jm)) / (2 * step))
    return np.array(cols).T


@pytest.mark.parametrize("g", [PAPER, ODD], ids=["paper", "odd"])
@pytest.mark.parametrize("pose", POSES)
def test_analytic_jacobians_match_finite_differences(g, pose):
    jac = kin.jacobians(g, *pose)
    assert jac is not None
    drho_dx = fd_jacobian_of_ik(g, pose)
    J_fd = np.linalg.inv(drho_dx)
    assert np.linalg.norm(jac.J - J_fd) <= 1e-6 * np.linalg.norm(J_fd)
    # A and B themselves: A X_dot = B rho_dot along the finite-difference columns.
    assert np.linalg.norm(jac.A @ J_fd - jac.B) <= 1e-6 * np.linalg.norm(jac.B)
    trans = kin.jacobians_translational(g.L, pose[0], pose[1])
    assert trans is not None
    np.testing.assert_allclose(trans.J, jac.J[:2, :2], rtol=1e-14, atol=1e-15)


# ------------------------------------------------------------------------ failure is data

def test_unreachable_poses_return_status_not_nan():
    for pose in ((1.0, 0.0, 0.0), (0.0, -1.2, 0.0), (5.0, 5.0, 0.0)):
        r = kin.inverse_kinematics(PAPER, *pose)
        assert r.status is Status.UNREACHABLE and r.joints is None and r.margins is None
        assert "reach" in r.reason
    g = Geometry(L2=0.5)  # leg 3 too short to reach far from C
    r = kin.inverse_kinematics(g, 0.6, -0.6, 0.0)
    assert r.status is Status.UNREACHABLE and "leg 3" in r.reason
    assert kin.margins(g, 0.6, -0.6, 0.0) is None


def test_non_finite_inputs():
    for pose in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf)):
        assert kin.inverse_kinematics(PAPER, *pose).status is Status.NON_FINITE
        assert kin.direct_kinematics(PAPER, *pose).status is Status.NON_FINITE
    status = kin.inverse_kinematics_vec(PAPER, [math.nan, 0.0], [0.0, 0.0], [0.0, math.inf]).status
    assert list(status) == [Status.NON_FINITE.code, Status.NON_FINITE.code]


def test_fk_unreachable_when_legs_cannot_meet():
    r = kin.direct_kinematics(PAPER, -1.5, -1.5, -1.8)  # |A2 - A1| = 2.12 > 2 L
    assert r.status is Status.UNREACHABLE and r.pose is None and "cannot meet" in r.reason
    r = kin.direct_kinematics(PAPER, -1.0, -1.0, -5.0)  # A3 far below: leg 3 too short
    assert r.status is Status.UNREACHABLE and "leg 3" in r.reason


def test_parallel_singularity_of_translational_stage_detected():
    # On x^2 + y^2 = L^2 (x y > 0) the legs are colinear; approach it along the diagonal.
    g = Geometry(L2=3.0)
    r0 = math.sqrt(0.5)
    near = kin.inverse_kinematics(g, r0 - 1e-9, r0 - 1e-9, 0.0)
    assert near.status is Status.SINGULAR and "parallel singularity of the translational" in near.reason
    assert near.margins is not None and abs(near.margins.det_a) < 1e-6
    assert near.joints is not None and all(math.isfinite(v) for v in near.joints)
    farther = kin.inverse_kinematics(g, r0 - 1e-3, r0 - 1e-3, 0.0)
    assert farther.status is Status.OK
    # DK near tangent circles (|A2 - A1| -> 2 L): det A = half-chord * |A2 - A1| -> 0.
    rho3 = kin.inverse_kinematics(g, -0.6, -0.8, 0.0).joints[2]
    fk = kin.direct_kinematics(g, -1.2 * (1 - 1e-13), -1.6 * (1 - 1e-13), rho3)
    assert fk.status is Status.SINGULAR and "parallel singularity of the translational" in fk.reason
    assert fk.pose is not None
    np.testing.assert_allclose(fk.pose, (-0.6, -0.8, 0.0), atol=1e-5)
    assert kin.direct_kinematics(g, -1.2 * (1 - 1e-3), -1.6 * (1 - 1e-3), rho3).status is Status.OK


def test_fk_refuses_the_assembly_outside_the_working_mode():
    # A1 = (0.5, 0), A2 = (0, 0.5): the det A > 0 intersection has (p - a1).e1 < 0.
    r = kin.direct_kinematics(PAPER, 0.5, 0.5, -1.8)
    assert r.status is Status.UNREACHABLE and "working mode" in r.reason and r.pose is None


def test_serial_singularities_detected_per_leg():
    g = Geometry(L2=3.0)
    y = 1.0 - 1e-14  # (p - a1).e1 = sqrt(L^2 - y^2) ~ 1.4e-7 L
    r = kin.inverse_kinematics(g, 0.0, y, 0.0)
    assert r.status is Status.SINGULAR and "serial singularity of leg 1" in r.reason
    assert "leg 2" not in r.reason
    r = kin.inverse_kinematics(g, -y, 0.0, 0.0)
    assert r.status is Status.SINGULAR and "serial singularity of leg 2" in r.reason
    assert "leg 1" not in r.reason


def test_leg3_singularities_detected():
    g = Geometry(psi=0.0)  # j = e1, n = e2
    # Serial of leg 3: h -> 0, i.e. |d_j| -> L2 (A3B3 horizontal along j).
    r = kin.inverse_kinematics(g, 0.0, 0.0, 0.0)
    assert r.margins is not None and r.margins.m_a == 1.0
    g_short = Geometry(L2=0.5, psi=0.0)
    r = kin.inverse_kinematics(g_short, 0.5 - 1e-13, 0.0, 0.0)
    assert r.status is Status.SINGULAR and "serial singularity of leg 3" in r.reason
    # Parallel of leg 3: m_b = (h cos b - q sin b) / L2 -> 0; at d = 0, q = L1 (1 - cos b) and
    # h = sqrt(L2^2 - q^2): find beta with m_b = 0 by bisection on the oracle.
    lo, hi = 0.5, 3.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        res = kin.inverse_kinematics(g, 0.0, 0.0, mid)
        if res.margins is not None and res.margins.m_b > 0:
            lo = mid
        else:
            hi = mid
    r = kin.inverse_kinematics(g, 0.0, 0.0, lo)
    assert r.status is Status.SINGULAR and "parallel singularity of leg 3" in r.reason
    beyond = kin.inverse_kinematics(g, 0.0, 0.0, lo + 0.1)
    assert beyond.status is Status.SINGULAR and "beyond" in beyond.reason
    assert kin.inverse_kinematics(g, 0.0, 0.0, lo - 0.1).status is Status.OK
    # DK there: the two roots of a cos + b sin = c merge; the result is reported singular.
    assert r.joints is not None
    fk = kin.direct_kinematics(g, *r.joints)
    assert fk.status is Status.SINGULAR and "parallel singularity of leg 3" in fk.reason
    # Beyond it, DK returns the root with m_b > 0 (not the commanded pose): the other mode.
    assert beyond.joints is not None
    fk = kin.direct_kinematics(g, *beyond.joints)
    assert fk.status is Status.OK and fk.margins is not None and fk.margins.m_b > 0
    assert fk.pose is not None and fk.pose[2] < lo


def test_joint_limits_checked_only_when_present():
    limits = JointLimits((AxisLimits(-1.1, -0.9, 0.5, 5.0, 2000.0),) * 3)
    g = Geometry(joint_limits=limits)
    r = kin.inverse_kinematics(g, 0.0, 0.0, 0.0)
    assert r.status is Status.OUT_OF_LIMITS and "rho3 = -1.8" in r.reason and "rho1" not in r.reason
    assert r.joints == (-1.0, -1.0, -1.8)
    assert kin.inverse_kinematics(Geometry(), 0.0, 0.0, 0.0).status is Status.OK
    fk = kin.direct_kinematics(g, -1.0, -1.0, -1.8)
    assert fk.status is Status.OUT_OF_LIMITS and "rho3" in fk.reason
    vec = kin.inverse_kinematics_vec(g, [0.0, 5.0], 0.0, 0.0).status
    assert list(vec) == [Status.OUT_OF_LIMITS.code, Status.UNREACHABLE.code]


def test_status_codes_roundtrip_and_json_values():
    for status in Status:
        assert Status.from_code(status.code) is status
    assert [s.value for s in Status] == ["ok", "unreachable", "singular", "out_of_limits",
                                         "outside_workspace", "non_finite"]


def test_margin_info_covers_every_margin():
    assert kin.MARGIN_NAMES == ("lambda_1", "lambda_2", "det_a", "serial_1", "serial_2", "m_a", "m_b")
    for info in kin.MARGIN_INFO:
        assert info.unit == "1" and info.description and info.limit
        lower, upper = kin.margin_bounds(info.name, Thresholds())
        assert lower < upper
    assert kin.margin_bounds("m_b", Thresholds(leg3_min=0.3)) == (0.3, 1.0)
