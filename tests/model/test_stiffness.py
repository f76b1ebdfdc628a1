"""Statics and joint stiffness: torques, the actuator Hessian's structure, gravity Hessian, K_q > 0."""

from __future__ import annotations

import numpy as np
import pytest

from host.model import ArmModel


def _posture(arm: ArmModel, rng: np.random.Generator, fraction: float = 0.9) -> np.ndarray:
    return rng.uniform(fraction * arm.q_min, fraction * arm.q_max)


def _fd_hessian(f, q: np.ndarray, h: float = 1e-4) -> np.ndarray:
    H = np.empty((12, 12))
    E = np.eye(12) * h
    for i in range(12):
        for k in range(i, 12):
            H[i, k] = H[k, i] = (f(q + E[i] + E[k]) - f(q + E[i] - E[k]) - f(q - E[i] + E[k])
                                 + f(q - E[i] - E[k])) / (4 * h * h)
    return H


def test_torque_is_minus_energy_gradient(arm: ArmModel) -> None:
    rng = np.random.default_rng(10)
    q, p = _posture(arm, rng), rng.uniform(5e4, 3.5e5, 24)
    h = 1e-6
    for gravity in (False, True):
        U = arm.potential_energy
        grad = np.array([(U(q + h * e, p, gravity) - U(q - h * e, p, gravity)) / (2 * h) for e in np.eye(12)])
        tau = arm.torque_residual(q, p, gravity)
        np.testing.assert_allclose(tau, -grad, atol=1e-6 * np.abs(tau).max())


def test_actuator_stiffness_equals_fd_hessian_of_actuator_energy(arm: ArmModel) -> None:
    rng = np.random.default_rng(11)
    for q in (np.zeros(12), _posture(arm, rng)):
        p = rng.uniform(5e4, 3.5e5, 24)
        K = arm.stiffness(q, p, gravity=False)
        H = _fd_hessian(lambda x, p=p: -arm.system_energy(x, p), q)
        assert np.abs(K - H).max() <= 1e-5 * np.abs(K).max()


def test_gravity_stiffness_equals_fd_hessian_of_gravity_energy(arm: ArmModel) -> None:
    q = _posture(arm, np.random.default_rng(12))
    Kg = arm.gravity_stiffness(q)
    H = _fd_hessian(lambda x: arm.grav.energy(arm.pose(x)), q)
    assert np.abs(Kg - H).max() <= 1e-5 * np.abs(Kg).max()
    assert np.abs(Kg[0:2, 2:]).max() > 1e-3  # gravity couples U-joints (not block-sparse)


def test_actuator_stiffness_is_exactly_block_diagonal(arm: ArmModel) -> None:
    rng = np.random.default_rng(13)
    q, p = _posture(arm, rng), rng.uniform(5e4, 3.5e5, 24)
    K = arm.stiffness(q, p, gravity=False)
    mask = np.kron(np.eye(6), np.ones((2, 2))).astype(bool)
    assert np.all(K[~mask] == 0.0)
    assert np.all(np.abs(np.diag(K)) > 0)
    assert abs(K[0, 1]) > 0  # k_c is present away from q = 0 (the in-joint cross-axis term)


def test_each_block_is_linear_in_its_own_four_pressures(arm: ArmModel) -> None:
    rng = np.random.default_rng(14)
    q = _posture(arm, rng)
    p1, p2 = rng.uniform(0, 4e5, 24), rng.uniform(0, 4e5, 24)
    b1, b2 = arm.actuator_stiffness_blocks(q, p1), arm.actuator_stiffness_blocks(q, p2)
    np.testing.assert_allclose(arm.actuator_stiffness_blocks(q, 0.3 * p1 + 1.7 * p2), 0.3 * b1 + 1.7 * b2,
                               rtol=1e-12, atol=1e-12)
    G = arm.stiffness_maps(q)
    for j in range(6):
        k = G[j] @ p1[4 * j: 4 * j + 4]
        np.testing.assert_allclose(b1[j], [[k[0], k[2]], [k[2], k[1]]], rtol=1e-12)
        p3 = p1.copy()
        p3[np.arange(24) // 4 != j] = rng.uniform(0, 4e5, 20)  # other U-joints' pressures: no effect
        np.testing.assert_array_equal(arm.actuator_stiffness_blocks(q, p3)[j], b1[j])


def test_trailing_pressures_hold_the_posture(arm: ArmModel) -> None:
    rng = np.random.default_rng(15)
    for gravity in (True, False):
        q = _posture(arm, rng, 0.5)
        u = rng.uniform(1.5e5, 3e5, 12)
        p = arm.trailing_pressures(q, u, gravity)
        np.testing.assert_array_equal(arm.leading(p), u)
        assert np.abs(arm.torque_residual(q, p, gravity)).max() < 1e-9
        # affine in u: the map is T u + t with T, t fixed at q
        T, t = arm.trailing_map(q, gravity)
        np.testing.assert_allclose(p[1::2], (np.einsum("jab,jb->ja", T, u.reshape(6, 2)) + t).reshape(-1))


def _feasible_equilibria(arm: ArmModel, fraction: float, n: int, lead_kpa: tuple[float, float], seed: int):
    """Postures on a grid within the joint limits (all corners of each U-joint's box over random
    samples), with leading pressures in lead_kpa and trailing pressures that hold the posture under
    gravity, kept when all 24 pressures are inside the limits."""
    rng = np.random.default_rng(seed)
    levels = np.array([-1.0, 0.0, 1.0]) * fraction
    found = 0
    for _ in range(n):
        q = np.where(rng.random(12) < 0.5, rng.choice(levels, 12), rng.uniform(-fraction, fraction, 12))
        q = np.where(q >= 0, q * arm.q_max, -q * arm.q_min)
        p = arm.trailing_pressures(q, rng.uniform(*lead_kpa, 12) * 1e3, gravity=True)
        if np.all(p >= arm.p_min) and np.all(p <= arm.p_max):
            found += 1
            yield q, p
    assert found >= n // 8, f"only {found} of {n} sampled postures had feasible pressures"


def test_actuator_stiffness_positive_definite_over_the_workspace(arm: ArmModel) -> None:
    for q, p in _feasible_equilibria(arm, 1.0, 300, (50.0, 350.0), seed=16):
        assert np.linalg.eigvalsh(arm.stiffness(q, p, gravity=False))[0] > 0


@pytest.mark.parametrize(("name", "fraction"), [("baseline", 1.0), ("s_curve", 0.5)])
def test_full_stiffness_positive_definite_with_gravity(name: str, fraction: float, baseline: ArmModel,
                                                       s_curve: ArmModel) -> None:
    """With gravity and at least 150 kPa co-contraction, K_q > 0 over the baseline's whole joint-limit
    box. The s_curve's long middle segment, raised above horizontal at large angles, can out-weigh
    its muscles (an inverted-pendulum buckling mode), so it is checked over half the box."""
    arm = baseline if name == "baseline" else s_curve
    for q, p in _feasible_equilibria(arm, fraction, 300, (150.0, 350.0), seed=17):
        assert np.linalg.eigvalsh(arm.stiffness(q, p, gravity=True))[0] > 0


def test_equilibrium_solver_finds_the_rest_posture(arm: ArmModel) -> None:
    _, p0 = arm.default_state()
    np.testing.assert_allclose(arm.equilibrium_q(p0), 0.0, atol=1e-9)
    p = p0.copy()
    p[0] += 40e3  # pull U-joint 0 axis 0 positive
    p[6] += 30e3  # and U-joint 1 axis 1
    q = arm.equilibrium_q(p)
    assert np.abs(arm.torque_residual(q, p)).max() < 1e-9
    assert q[0] > 0.02 and q[3] > 0.01
    # and the reverse direction of the map: the trailing relation at that q reproduces p
    np.testing.assert_allclose(arm.trailing_pressures(q, arm.leading(p)), p, rtol=1e-6)
