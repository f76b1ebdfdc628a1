"""Task compliance, principal compliances and the compliance Jacobian (paper Eqs. 9-12)."""

from __future__ import annotations

import numpy as np
import pytest

from host.model import ArmModel, vec_sym3
from host.model.isotropy import most_isotropic_leading


def _state(arm: ArmModel, seed: int, fraction: float = 0.4):
    rng = np.random.default_rng(seed)
    q = rng.uniform(fraction * arm.q_min, fraction * arm.q_max)
    u = rng.uniform(1.5e5, 3e5, 12)
    return q, u


def test_task_compliance_is_j_cq_jt(arm: ArmModel) -> None:
    q, u = _state(arm, 20)
    st = arm.evaluate_leading(q, u)
    np.testing.assert_allclose(st.C_q @ st.K_q, np.eye(12), atol=1e-9)
    np.testing.assert_allclose(st.C_x, st.J @ np.linalg.solve(st.K_q, st.J.T), rtol=1e-10, atol=1e-14)
    np.testing.assert_array_equal(st.vec_C_x, [st.C_x[0, 0], st.C_x[1, 1], st.C_x[2, 2],
                                               st.C_x[1, 0], st.C_x[2, 0], st.C_x[2, 1]])
    w = np.linalg.eigvalsh(st.C_x)
    np.testing.assert_allclose(st.principal_compliance, w)
    assert st.isotropy == pytest.approx(w[0] / w[-1])


@pytest.mark.parametrize("gravity", [True, False])
def test_compliance_jacobian_equals_finite_differences(arm: ArmModel, gravity: bool) -> None:
    """Column i: central difference of vec(C_x) in leading pressure i, trailing re-solved at fixed q."""
    for seed in (21, 22):
        q, u = _state(arm, seed, 0.6)
        J_c = arm.compliance_jacobian(q, u, gravity)
        h = 20.0  # Pa; vec(C_x) is smooth in u (a ratio of polynomials)
        fd = np.empty((6, 12))
        for i in range(12):
            e = np.zeros(12)
            e[i] = h
            fd[:, i] = (arm.evaluate_leading(q, u + e, gravity).vec_C_x
                        - arm.evaluate_leading(q, u - e, gravity).vec_C_x) / (2 * h)
        assert np.abs(J_c - fd).max() <= 1e-4 * np.abs(fd).max()
        assert np.abs(J_c).max() > 0


def test_compliance_predicts_the_deflection_under_a_small_tip_force(arm: ArmModel) -> None:
    """The physical meaning of C_x: the equilibrium posture under a tip force f moves the tip by C_x f."""
    q0, p0 = arm.default_state()
    st = arm.evaluate(q0, p0)
    for f in ([0.02, 0.0, 0.0], [0.0, 0.015, -0.01], [0.0, 0.0, -0.02]):
        f = np.asarray(f)
        q = arm.equilibrium_q(p0, q0, tip_force=f)
        dx = arm.tip_position(q) - st.tip
        np.testing.assert_allclose(dx, st.C_x @ f, atol=2e-3 * np.linalg.norm(st.C_x @ f) + 1e-7)


def test_baseline_rest_pose_is_singular_along_the_arm(baseline: ArmModel) -> None:
    q0, p0 = baseline.default_state()
    for gravity in (True, False):
        st = baseline.evaluate(q0, p0, gravity)
        c = st.principal_compliance
        assert c[0] / c[-1] < 1e-6
        assert abs(st.principal_directions[2, 0]) == pytest.approx(1.0)  # the stiff axis is the arm axis z
        assert 0.05 <= c[-1] <= 0.5  # the order of the paper's S-curve compliances (0.078-0.089 m/N)


def test_s_curve_rest_pose_has_three_finite_positive_compliances(s_curve: ArmModel) -> None:
    q0, p0 = s_curve.default_state()
    for gravity in (True, False):
        c = s_curve.evaluate(q0, p0, gravity).principal_compliance
        assert np.all(np.isfinite(c)) and np.all(c > 0)
        assert c[0] / c[-1] > 0.05  # no collapsed axis at rest


def test_s_curve_can_be_made_isotropic_at_rest(s_curve: ArmModel) -> None:
    """The paper reaches isotropy 0.88 at q = 0 with gravity-free optimised pressures; the
    J_c-gradient optimiser must find at least that within the pressure limits."""
    res = most_isotropic_leading(s_curve, np.zeros(12), gravity=False, starts=2)
    assert res.state.isotropy > 0.88
    assert np.all(res.state.p >= s_curve.p_min) and np.all(res.state.p <= s_curve.p_max)
    assert np.abs(s_curve.torque_residual(np.zeros(12), res.state.p, gravity=False)).max() < 1e-9


def test_baseline_cannot_be_made_isotropic_at_rest(baseline: ArmModel) -> None:
    """At the straight rest pose no pressure choice removes the singular axis (paper: isotropy ~0)."""
    res = most_isotropic_leading(baseline, np.zeros(12), gravity=False, starts=1)
    assert res.state.isotropy < 1e-6


def test_joint_energy_is_per_antagonistic_pair(arm: ArmModel) -> None:
    q, u = _state(arm, 23)
    st = arm.evaluate_leading(q, u)
    pv = st.p * arm.muscle_volumes(q)
    np.testing.assert_allclose(st.joint_energy_J, pv[0::2] + pv[1::2])
    assert st.energy_J == pytest.approx(pv.sum())
    np.testing.assert_allclose(vec_sym3(st.C_x), st.vec_C_x)
