"""``host.joint_reconstruction``: the plant's link poses come back as the plant's q.

The plant (MuJoCo, built from the morphology) is the independent source of link poses here: its body
frames are what MuJoCo's own kinematics made of q, not the model's PoE chain the reconstruction reads
its home frames from. Noise-free the round trip is exact to rounding; with the mocap emulation's noise
(``plant.mocap_emulation`` defaults: 2 mrad per pose orientation) the figures printed below are the
ones docs/deploy.md quotes; marker offsets drawn at random are recovered by the hanging-pose
calibration.
"""

from __future__ import annotations

import numpy as np
import pytest

from host.geometry import quaternion_wxyz_to_rotation, rotation_to_quaternion_wxyz
from host.joint_reconstruction import JointReconstructor, MarkerOffsets, apply_offsets, calibrate
from host.model import ArmModel
from plant.arm_plant import ArmPlant
from plant.mocap_emulation import MocapConfig, MocapEmulator

N_POSES = 40


@pytest.fixture(scope="module")
def plant(arm: ArmModel) -> ArmPlant:
    return ArmPlant(arm)


def _random_q(arm: ArmModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(arm.morph.q_min, arm.morph.q_max)


def _poses_at(plant: ArmPlant, q: np.ndarray) -> np.ndarray:
    plant.reset(q)
    return plant.link_poses()


def _random_offsets(rng: np.random.Generator) -> MarkerOffsets:
    """Marker clusters anywhere on the link (5 cm) and turned any way (uniform random rotations)."""
    quat = rng.normal(size=(7, 4))
    return MarkerOffsets(rotation=quaternion_wxyz_to_rotation(quat),
                         position_m=rng.uniform(-0.05, 0.05, (7, 3)))


def test_true_link_poses_give_back_the_plants_q_twist_free(arm: ArmModel, plant: ArmPlant) -> None:
    rec = JointReconstructor(arm)
    rng = np.random.default_rng(11)
    for _ in range(N_POSES):
        q = _random_q(arm, rng)
        r = rec.reconstruct(_poses_at(plant, q))
        assert np.abs(r.q - q).max() < 1e-9
        assert np.abs(r.twist).max() < 1e-9
        tip = plant.tip_pose()
        assert np.abs(r.tip_pose[:3] - tip[:3]).max() < 1e-9
        assert abs(abs(np.dot(r.tip_pose[3:], tip[3:])) - 1.0) < 1e-12  # same orientation (q or -q)


def test_noisy_poses_of_the_mocap_emulation_stay_within_a_few_milliradians(arm: ArmModel,
                                                                          plant: ArmPlant) -> None:
    rec = JointReconstructor(arm)
    emu = MocapEmulator(MocapConfig(dropout_prob=0.0, seed=5))
    rng = np.random.default_rng(12)
    err, twist = [], []
    for i in range(400):
        q = _random_q(arm, rng)
        links = _poses_at(plant, q)
        emu.offer(i / emu.config.rate_hz, q, plant.tip_pose(), links)
        (frame,) = emu.due(i / emu.config.rate_hz + 1.0)
        r = rec.reconstruct(frame.link_poses)
        err.append(r.q - q)
        twist.append(r.twist)
    err, twist = np.abs(np.array(err)), np.abs(np.array(twist))
    print(f"noise {emu.config.noise_rot_rad * 1e3:g} mrad per pose: q error rms "
          f"{np.sqrt((err ** 2).mean()) * 1e3:.2f} mrad, p99 {np.percentile(err, 99) * 1e3:.2f}, max "
          f"{err.max() * 1e3:.2f}; twist rms {np.sqrt((twist ** 2).mean()) * 1e3:.2f} mrad, max "
          f"{twist.max() * 1e3:.2f} mrad")
    # two independent 2 mrad orientation errors per joint: about 2.8 mrad per axis
    assert 1.5e-3 < np.sqrt((err ** 2).mean()) < 4.5e-3
    assert twist.max() < np.radians(1.0)  # the bridge's 3 deg bound never refuses nominal noise


def test_calibration_recovers_random_marker_offsets(arm: ArmModel, plant: ArmPlant) -> None:
    rng = np.random.default_rng(13)
    true = _random_offsets(rng)
    hanging = apply_offsets(_poses_at(plant, np.zeros(12)), true)
    found = calibrate(arm, hanging)
    assert np.abs(found.rotation - true.rotation).max() < 1e-9
    assert np.abs(found.position_m - true.position_m).max() < 1e-9
    rec, raw = JointReconstructor(arm, found), JointReconstructor(arm)
    for _ in range(10):
        q = _random_q(arm, rng)
        bodies = apply_offsets(_poses_at(plant, q), true)
        assert np.abs(rec.reconstruct(bodies).q - q).max() < 1e-9
        assert np.abs(raw.reconstruct(bodies).twist).max() > 0.01  # uncalibrated, the offsets show


def test_calibration_from_noisy_frames_averages_the_noise_down(arm: ArmModel, plant: ArmPlant) -> None:
    rng = np.random.default_rng(14)
    true = _random_offsets(rng)
    emu = MocapEmulator(MocapConfig(dropout_prob=0.0, seed=6))
    links0 = _poses_at(plant, np.zeros(12))
    samples = []
    for i in range(100):
        emu.offer(i / 120, np.zeros(12), plant.tip_pose(), links0)
        samples.append(apply_offsets(emu.due(i / 120 + 1.0)[0].link_poses, true))
    found = calibrate(arm, np.array(samples))
    pairs = zip(found.rotation, true.rotation, strict=True)
    angle = [np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)) for a, b in pairs]
    print(f"calibration from 100 noisy frames: offset rotation error max {max(angle) * 1e3:.3f} mrad, "
          f"position error max {np.abs(found.position_m - true.position_m).max() * 1e3:.3f} mm")
    assert max(angle) < 1e-3  # 2 mrad per frame / sqrt(100) ~ 0.2 mrad (x sqrt 3 axes)
    assert np.abs(found.position_m - true.position_m).max() < 2e-4


def test_a_slipped_marker_shows_as_twist_on_its_two_joints(arm: ArmModel, plant: ArmPlant) -> None:
    rec = JointReconstructor(arm)
    q = _random_q(arm, np.random.default_rng(15))
    links = _poses_at(plant, q)
    R = quaternion_wxyz_to_rotation(links[3:4, 3:])[0]
    c, s = np.cos(np.radians(5)), np.sin(np.radians(5))
    links[3, 3:] = rotation_to_quaternion_wxyz(R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))
    r = rec.reconstruct(links)
    assert np.degrees(np.abs(r.twist[[2, 3]])) == pytest.approx([5.0, 5.0], abs=0.5)
    assert np.abs(r.twist[[0, 1, 4, 5]]).max() < 1e-9
    assert r.worst_twist()[0] in (2, 3)
