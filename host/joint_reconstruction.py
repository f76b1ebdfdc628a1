"""Joint angles from the 7 link poses a motion-capture system measures: the pose bridge's maths, no I/O.

Why from relative rotations: a U-joint's two angles are fixed by how link ``j + 1`` is turned against
link ``j``, whatever the rest of the chain does, so each joint is read from its own two links and an error
in one body stays in one joint. In the morphology's conventions (docs/CONVENTIONS.md, host/model/
kinematics.py) link ``k``'s world rotation is ``R_k = P_k Rh_k`` (``Rh_k`` its home frame at q = 0, ``P_k``
the product of the first 2k axis rotations), and U-joint ``j`` turns about link ``j``'s own x and then the
turned y, so

    R_j^T R_{j+1} = Rx(q[2j]) Ry(q[2j+1]) Rh_j^T Rh_{j+1}.

``M_j = R_j^T R_{j+1} (Rh_j^T Rh_{j+1})^T`` decomposes exactly (intrinsic x-y-z Euler angles) into
``Rx(a) Ry(b) Rz(c)``: ``a, b`` are the joint's angles and ``c`` the twist about the link axis (the joint
frame's z) that a U-joint cannot make. A real arm shows only measurement noise there; a slipped marker
cluster or two bodies assigned to the wrong links shows as a large twist, which is why the bridge
refuses to send q when any twist exceeds its bound.

Marker offsets: a mocap rigid body's frame is wherever its markers put it, ``R_body = R_link O``,
``p_body = p_link + R_link o``. At the hanging pose (q = 0) the link frames are the morphology's home
frames, so one recording gives ``O`` and ``o`` per body (:func:`calibrate`). The mocap's world frame is
taken to be the arm's (z up, origin and axes as the morphology's base): register the mocap system's
origin to the arm's base mount, as its set-up software does for a ground plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.geometry import quaternion_wxyz_to_rotation, rotation_to_quaternion_wxyz
from host.model import N_AXES, N_LINKS, ArmModel
from umarm_errors import UmarmError


@dataclass(frozen=True)
class MarkerOffsets:
    """Each body's frame in its link's frame: ``rotation`` (7, 3, 3) = O, ``position_m`` (7, 3) = o."""

    rotation: np.ndarray
    position_m: np.ndarray

    @staticmethod
    def identity() -> MarkerOffsets:
        return MarkerOffsets(np.repeat(np.eye(3)[None], N_LINKS, axis=0), np.zeros((N_LINKS, 3)))


@dataclass(frozen=True)
class Reconstruction:
    """One sample: q (12,) rad, twist (6,) rad per U-joint (signed), the links' poses (7, 7: x y z qw qx
    qy qz, markers removed) and the tip pose (7,) (the distal end of link 6 with its orientation)."""

    q: np.ndarray
    twist: np.ndarray
    link_poses: np.ndarray
    tip_pose: np.ndarray

    def worst_twist(self) -> tuple[int, float]:
        """(U-joint, |twist| rad) of the largest twist."""
        j = int(np.argmax(np.abs(self.twist)))
        return j, float(abs(self.twist[j]))


def _poses(poses: np.ndarray, what: str) -> np.ndarray:
    p = np.asarray(poses, dtype=float)
    if p.shape != (N_LINKS, 7):
        raise UmarmError(f"{what}: expected {N_LINKS} poses of 7 numbers (x y z qw qx qy qz), got shape "
                         f"{p.shape}")
    if not np.all(np.isfinite(p)):
        bad = sorted({int(k) for k in np.nonzero(~np.isfinite(p))[0]})
        raise UmarmError(f"{what}: link(s) {bad} not tracked (non-finite pose)")
    return p


class JointReconstructor:
    """Link poses -> q, twist and tip pose for one morphology (its home frames, link 6's length)."""

    def __init__(self, arm: ArmModel, offsets: MarkerOffsets | None = None) -> None:
        home = arm.chain.home_frames
        self.home_rotation = home[:, :3, :3].copy()
        self.home_position = home[:, :3, 3].copy()
        # (Rh_j^T Rh_{j+1})^T for each U-joint, so M_j = R_j^T R_{j+1} C_j
        self._connector_t = np.einsum("jab,jac->jbc", self.home_rotation[1:], self.home_rotation[:-1])
        self._tip_offset = np.array([0.0, 0.0, -arm.morph.links[-1].length_m])
        self.offsets = offsets or MarkerOffsets.identity()

    def link_frames(self, body_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (7, 3, 3), p (7, 3)) of the links from the bodies' poses, the marker offsets removed."""
        p = _poses(body_poses, "link poses")
        Rb = quaternion_wxyz_to_rotation(p[:, 3:])
        R = Rb @ self.offsets.rotation.transpose(0, 2, 1)
        pos = p[:, :3] - np.einsum("kij,kj->ki", R, self.offsets.position_m)
        return R, pos

    def reconstruct(self, body_poses: np.ndarray) -> Reconstruction:
        R, pos = self.link_frames(body_poses)
        M = R[:-1].transpose(0, 2, 1) @ R[1:] @ self._connector_t
        a = np.arctan2(-M[:, 1, 2], M[:, 2, 2])
        b = np.arctan2(M[:, 0, 2], np.hypot(M[:, 0, 0], M[:, 0, 1]))
        c = np.arctan2(-M[:, 0, 1], M[:, 0, 0])
        q = np.empty(N_AXES)
        q[0::2], q[1::2] = a, b
        quats = np.array([rotation_to_quaternion_wxyz(Rk) for Rk in R])
        links = np.hstack([pos, quats])
        tip = np.concatenate([pos[-1] + R[-1] @ self._tip_offset, quats[-1]])
        return Reconstruction(q=q, twist=c, link_poses=links, tip_pose=tip)


def calibrate(arm: ArmModel, body_poses: np.ndarray) -> MarkerOffsets:
    """Marker offsets from bodies recorded at the hanging pose, (n, 7, 7) samples (or one (7, 7)).

    Rotations are averaged as sign-aligned quaternions (the chordal mean, exact for one sample and
    unbiased for small noise), positions arithmetically: noise averages down as 1/sqrt(n)."""
    samples = np.asarray(body_poses, dtype=float)
    if samples.ndim == 2:
        samples = samples[None]
    for k, s in enumerate(samples):
        _poses(s, f"calibration sample {k}")
    quat = samples[:, :, 3:] / np.linalg.norm(samples[:, :, 3:], axis=2, keepdims=True)
    sign = np.sign(np.einsum("nki,ki->nk", quat, quat[0]))
    sign[sign == 0] = 1.0
    mean_q = (quat * sign[:, :, None]).mean(axis=0)
    Rb = quaternion_wxyz_to_rotation(mean_q)
    pb = samples[:, :, :3].mean(axis=0)
    home = arm.chain.home_frames
    Rh, ph = home[:, :3, :3], home[:, :3, 3]
    rot = Rh.transpose(0, 2, 1) @ Rb
    pos = np.einsum("kji,kj->ki", Rh, pb - ph)
    return MarkerOffsets(rotation=rot, position_m=pos)


def offsets_from_parts(position_m: np.ndarray, rotation_wxyz: np.ndarray) -> MarkerOffsets:
    """MarkerOffsets from (7, 3) positions and (7, 4) quaternions (what the calibration file holds)."""
    return MarkerOffsets(rotation=quaternion_wxyz_to_rotation(np.asarray(rotation_wxyz, dtype=float)),
                         position_m=np.asarray(position_m, dtype=float).reshape(N_LINKS, 3))


def offsets_as_parts(offsets: MarkerOffsets) -> tuple[np.ndarray, np.ndarray]:
    """(positions (7, 3), quaternions w x y z (7, 4)) of the offsets, for the calibration file."""
    return offsets.position_m.copy(), np.array([rotation_to_quaternion_wxyz(r) for r in offsets.rotation])


def apply_offsets(link_poses: np.ndarray, offsets: MarkerOffsets) -> np.ndarray:
    """The bodies' poses a mocap system reports for links at ``link_poses`` with these markers (the
    inverse of the reconstruction's first step; the mock backend and the tests put markers on this way)."""
    p = _poses(link_poses, "link poses")
    R = quaternion_wxyz_to_rotation(p[:, 3:])
    Rb = R @ offsets.rotation
    pb = p[:, :3] + np.einsum("kij,kj->ki", R, offsets.position_m)
    return np.hstack([pb, np.array([rotation_to_quaternion_wxyz(X) for X in Rb])])

