"""PoE forward kinematics and the tip Jacobian, for the straight and the reconfigured morphology."""

from __future__ import annotations

import numpy as np

from host.model import ArmModel
from host.model.kinematics import rodrigues


def random_posture(arm: ArmModel, rng: np.random.Generator, fraction: float = 0.9) -> np.ndarray:
    return rng.uniform(fraction * arm.q_min, fraction * arm.q_max)


def _link_direction(frames: np.ndarray, k: int) -> np.ndarray:
    return -frames[k, :3, 2]  # each link extends along its local -z


def test_baseline_hangs_straight_down_at_zero(baseline: ArmModel) -> None:
    frames, tip = baseline.fk(np.zeros(12))
    np.testing.assert_allclose(tip, [0.0, 0.0, -baseline.morph.total_length_m], atol=1e-12)
    for k in range(7):
        np.testing.assert_allclose(_link_direction(frames, k), [0, 0, -1], atol=1e-12)


def test_s_curve_fk_at_zero_reflects_connector_pitches(s_curve: ArmModel) -> None:
    """Connector 2 points +90 deg about world x (horizontal, +y), connector 3 -70 deg (back and down)."""
    frames, tip = s_curve.fk(np.zeros(12))
    links = s_curve.morph.links
    down = np.array([0.0, 0.0, -1.0])
    pitched_90 = np.array([0.0, 1.0, 0.0])
    pitched_m70 = np.array([0.0, -np.sin(np.radians(70)), -np.cos(np.radians(70))])
    expected_dirs = [down, down, pitched_90, pitched_90, pitched_m70, pitched_m70, pitched_m70]
    for k, d in enumerate(expected_dirs):
        np.testing.assert_allclose(_link_direction(frames, k), d, atol=1e-12)
    expected_tip = sum(link.length_m * d for link, d in zip(links, expected_dirs, strict=True))
    np.testing.assert_allclose(tip, expected_tip, atol=1e-12)
    assert abs(tip[0]) < 1e-12 and tip[2] < 0  # the S stays in the y-z plane, below the mount


def test_link_frames_are_rigid_transforms(arm: ArmModel) -> None:
    rng = np.random.default_rng(1)
    frames, _ = arm.fk(random_posture(arm, rng))
    R = frames[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(frames[:, 3], np.broadcast_to([0, 0, 0, 1], (7, 4)))


def test_links_stay_connected_at_their_joints(arm: ArmModel) -> None:
    """The distal end of link k is the origin of link k+1 at any q (lengths are rigid)."""
    rng = np.random.default_rng(2)
    q = random_posture(arm, rng)
    frames, _ = arm.fk(q)
    jf = arm.joint_frames(q)
    for k, link in enumerate(arm.morph.links[:-1]):
        end = frames[k, :3, 3] - frames[k, :3, 2] * link.length_m
        np.testing.assert_allclose(end, frames[k + 1, :3, 3], atol=1e-12)
        np.testing.assert_allclose(jf.origin[2 * k], end, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(jf.axis, axis=1), 1.0, atol=1e-12)
    # the two axes of a U-joint are perpendicular at every posture
    np.testing.assert_allclose(np.einsum("ji,ji->j", jf.axis[0::2], jf.axis[1::2]), 0.0, atol=1e-12)


def test_exponentials_match_rodrigues(arm: ArmModel) -> None:
    q = np.random.default_rng(3).uniform(-1, 1, 12)
    E = arm.chain.exponentials(q)
    R = rodrigues(arm.chain.axis0, q)
    np.testing.assert_allclose(E[:, :3, :3], R, atol=1e-14)
    np.testing.assert_allclose(E[:, :3, 3], arm.chain.pivot0 - np.einsum("nij,nj->ni", R, arm.chain.pivot0),
                               atol=1e-14)


def test_pose_matches_sequential_prefix_products(arm: ArmModel) -> None:
    q = random_posture(arm, np.random.default_rng(4))
    P = arm.chain.prefix_products(q)
    pose = arm.pose(q)
    axes = np.einsum("nij,nj->ni", P[:12, :3, :3], arm.chain.axis0)
    np.testing.assert_allclose(pose.axis, axes, atol=1e-13)
    np.testing.assert_allclose(pose.tip, P[12, :3, :3] @ arm.chain.tip0 + P[12, :3, 3], atol=1e-13)


def test_tip_jacobian_matches_finite_differences(arm: ArmModel) -> None:
    rng = np.random.default_rng(5)
    h = 1e-6
    for q in (np.zeros(12), random_posture(arm, rng), random_posture(arm, rng)):
        J = arm.tip_jacobian(q)
        fd = np.stack([(arm.tip_position(q + h * e) - arm.tip_position(q - h * e)) / (2 * h)
                       for e in np.eye(12)], axis=1)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8)


def test_baseline_tip_cannot_move_along_its_axis_at_rest(baseline: ArmModel) -> None:
    J = baseline.tip_jacobian(np.zeros(12))
    np.testing.assert_allclose(J[2], 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(J) == 2
