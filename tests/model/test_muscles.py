"""McKibben energy model and routing: volumes, tensions, lengths and their Jacobian."""

from __future__ import annotations

import numpy as np

from host.model import ArmModel, dvolume_dL, tension, volume


def test_volume_and_tension_follow_bruder() -> None:
    B, N, L, p = 0.16551, 0.8884, np.array([0.13, 0.15, 0.16]), 2e5
    np.testing.assert_allclose(volume(L, B, N), (B**2 - L**2) * L / (4 * np.pi * N**2))
    h = 1e-7
    dv = (volume(L + h, B, N) - volume(L - h, B, N)) / (2 * h)
    np.testing.assert_allclose(dvolume_dL(L, B, N), dv, rtol=1e-7)
    np.testing.assert_allclose(tension(L, p, B, N), -p * dv, rtol=1e-7)
    assert np.all(tension(L, p, B, N) > 0)
    # below B/sqrt(3) the braid would push: the force model clips at zero instead
    assert tension(np.array([0.05]), p, B, N)[0] == 0.0


def test_muscle_sizes_and_energy_match_the_paper(arm: ArmModel) -> None:
    q, p = arm.default_state()
    v = arm.muscle_volumes(q)
    assert np.all((v > 50e-6) & (v < 150e-6))
    # paper: 287-462 J of stored energy in operation; at the mid-pressure state it is in that range
    assert 250.0 < arm.system_energy(q, p) < 500.0
    np.testing.assert_allclose(arm.joint_energy(q, p).sum(), arm.system_energy(q, p))


def test_routing_keeps_muscles_pulling_over_the_joint_limits(arm: ArmModel) -> None:
    corners = np.array([np.where(np.arange(12) % 2 == k % 2, arm.q_min, arm.q_max) for k in range(4)]
                       + [arm.q_min, arm.q_max])
    B = arm.morph.fiber_length_m
    for q in corners:
        L = arm.muscle_lengths(q)
        assert np.all(B / np.sqrt(3) < L) and np.all(L < B)
        assert np.all(arm.muscle_tensions(q, np.full(24, 1e5)) > 0)


def test_leading_muscle_shortens_for_positive_angle(baseline: ArmModel) -> None:
    """Convention: muscle 4j + 2a + 0 pulls q[2j + a] positive, so it shortens as that angle grows."""
    dL = baseline.muscle_length_jacobian(np.zeros(12))
    for j in range(6):
        for a in range(2):
            assert dL[4 * j + 2 * a, 2 * j + a] < 0
            assert dL[4 * j + 2 * a + 1, 2 * j + a] > 0


def test_length_jacobian_matches_fd_and_is_local_to_the_ujoint(arm: ArmModel) -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform(0.9 * arm.q_min, 0.9 * arm.q_max)
    D = arm.muscle_length_jacobian(q)
    h = 1e-6
    fd = np.stack([(arm.muscle_lengths(q + h * e) - arm.muscle_lengths(q - h * e)) / (2 * h)
                   for e in np.eye(12)], axis=1)
    np.testing.assert_allclose(D, fd, atol=1e-9)
    own = np.zeros((24, 12), dtype=bool)
    for i in range(24):
        own[i, 2 * (i // 4): 2 * (i // 4) + 2] = True
    assert np.all(D[~own] == 0.0)
    assert np.all(fd[~own] == 0.0)  # lengths really do not depend on other U-joints


def test_cross_axis_term_couples_only_away_from_zero(baseline: ArmModel) -> None:
    """The axis-1 tendons depend on q0 (moment arm foreshortening), but not at q = 0."""
    D0 = baseline.muscle_length_jacobian(np.zeros(12))
    assert np.all(D0[2::4, 0::2][np.arange(6), np.arange(6)] == 0.0)
    q = np.zeros(12)
    q[0], q[1] = 0.5, 0.4
    D = baseline.muscle_length_jacobian(q)
    assert abs(D[2, 0]) > 1e-4 and abs(D[3, 0]) > 1e-4
