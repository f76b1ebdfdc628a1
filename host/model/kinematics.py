"""Product-of-exponentials kinematics of the 12-axis chain, for any link lengths and connector rotations.

All revolute axes are fixed at load time as space-frame screws (unit axis omega_i through point
r_i at q = 0). One call to :meth:`Chain.pose` evaluates the chain once and returns everything the
statics need (world axes and pivots, link CoMs, link frames, tip), so the per-cycle model makes one
pass over the 12 exponentials.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model.morphology import N_AXES, N_LINKS, Morphology


@dataclass(frozen=True, slots=True)
class Pose:
    """The chain evaluated at one q (world frame)."""

    axis: np.ndarray  # (12, 3) unit revolute axes
    pivot: np.ndarray  # (12, 3) a point on each axis (the U-joint centre)
    link_frames: np.ndarray  # (7, 4, 4)
    com: np.ndarray  # (7, 3) link centres of mass
    tip: np.ndarray  # (3,)


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (b may be (3,)); ~5x cheaper than np.cross at n = 12."""
    if b.ndim == 1:
        return np.einsum("ijk,nj,k->ni", _LEVI_CIVITA, a, b)
    return np.einsum("ijk,nj,nk->ni", _LEVI_CIVITA, a, b)


def rodrigues(axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Batch rotation matrices exp([w] theta) for unit axes (n, 3)."""
    wx, wy, wz = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = np.cos(theta), np.sin(theta)
    v = 1.0 - c
    R = np.empty((axis.shape[0], 3, 3))
    R[:, 0, 0] = c + wx * wx * v
    R[:, 0, 1] = wx * wy * v - wz * s
    R[:, 0, 2] = wx * wz * v + wy * s
    R[:, 1, 0] = wy * wx * v + wz * s
    R[:, 1, 1] = c + wy * wy * v
    R[:, 1, 2] = wy * wz * v - wx * s
    R[:, 2, 0] = wz * wx * v - wy * s
    R[:, 2, 1] = wz * wy * v + wx * s
    R[:, 2, 2] = c + wz * wz * v
    return R


class Chain:
    """Home configuration and screw axes of a morphology, precomputed once."""

    def __init__(self, morph: Morphology) -> None:
        frames = np.empty((N_LINKS, 4, 4))
        axes = np.empty((N_AXES, 3))
        pivots = np.empty((N_AXES, 3))
        T = np.eye(4)
        T[:3, :3] = morph.base_rotation
        T[:3, 3] = morph.base_position_m
        for k, link in enumerate(morph.links):
            F = T.copy()
            F[:3, :3] = T[:3, :3] @ link.connector
            frames[k] = F
            if k == N_LINKS - 1:
                break
            joint_point = F[:3, 3] - F[:3, 2] * link.length_m
            # At q = 0 the U-joint's axis 0 is the link's x and axis 1 its y (axis 1 then turns with q0).
            axes[2 * k] = F[:3, 0]
            axes[2 * k + 1] = F[:3, 1]
            pivots[2 * k] = pivots[2 * k + 1] = joint_point
            T = np.eye(4)
            T[:3, :3] = F[:3, :3]
            T[:3, 3] = joint_point
        self.home_frames = frames
        self.axis0 = axes
        self.pivot0 = pivots
        self.com0 = np.einsum("kij,kj->ki", frames[:, :3, :3], np.array([lk.com_m for lk in morph.links])) \
            + frames[:, :3, 3]
        last = morph.links[-1]
        self.tip0 = frames[-1, :3, 3] - frames[-1, :3, 2] * last.length_m
        # Homogeneous coordinates of the points moved by the chain.
        self._pivot0_h = np.hstack([pivots, np.ones((N_AXES, 1))])
        self._com0_h = np.hstack([self.com0, np.ones((N_LINKS, 1))])
        self._tip0_h = np.append(self.tip0, 1.0)
        self._eye4 = np.eye(4)
        # Twist matrices of the revolute screws: [S] = [[w^, -w^ r], [0, 0]] and its square.
        W = np.einsum("ijk,nj->nik", _LEVI_CIVITA, axes)  # W[n] @ x = axes[n] x x
        self._S1 = np.zeros((N_AXES, 4, 4))
        self._S1[:, :3, :3] = W
        self._S1[:, :3, 3] = -np.einsum("nij,nj->ni", W, pivots)
        self._S2 = self._S1 @ self._S1
        # Columns per link k: 0 pivot of U-joint k, 1 CoM, 2 axis 2k, 3 axis 2k+1 (filled per call),
        # 4 tip (link 6 only), 5-8 the home frame.
        V = np.zeros((N_LINKS, 4, 9))
        V[:-1, :, 0] = self._pivot0_h[0::2]
        V[:, :, 1] = self._com0_h
        V[:-1, :3, 2] = axes[0::2]
        V[-1, :, 4] = self._tip0_h
        V[:, :, 5:9] = frames
        self._V = V
        w, v = axes[0::2], axes[1::2]
        self._ax1 = v
        self._ax1_cross = cross_rows(w, v)
        self._ax1_par = w * np.einsum("ij,ij->i", w, v)[:, None]

    def exponentials(self, q: np.ndarray) -> np.ndarray:
        """exp([S_i] q_i) for all 12 axes as (12, 4, 4), Rodrigues form I + sin q [S] + (1 - cos q) [S]^2.

        [S] and [S]^2 are 4x4 constants per axis (built at load), so this is three broadcast operations.
        """
        s = np.sin(q)[:, None, None]
        v = (1.0 - np.cos(q))[:, None, None]
        return self._eye4 + s * self._S1 + v * self._S2

    def prefix_products(self, q: np.ndarray) -> np.ndarray:
        """P[i] = exp(S_0 q_0) ... exp(S_{i-1} q_{i-1}) for i = 0..12 as (13, 4, 4) (for reference/tests)."""
        E = self.exponentials(q)
        P = np.empty((N_AXES + 1, 4, 4))
        P[0] = np.eye(4)
        for i in range(N_AXES):
            P[i + 1] = P[i] @ E[i]
        return P

    def pose(self, q: np.ndarray) -> Pose:
        """One chain pass. The two exponentials of each U-joint are multiplied in one batched call, so
        only six products are sequential. Everything carried by link k (its home frame, CoM, the pivot and
        axes of U-joint k, the tip) is one column block of a constant (7, 4, 9) matrix, so a single
        batched product Pe @ V maps it all to the world. Axis 1 of a U-joint turns with axis 0 first:
        Rodrigues on the home vector, with its constant parts precomputed."""
        E = self.exponentials(q)
        U = E[0::2] @ E[1::2]
        Pe = np.empty((N_LINKS, 4, 4))  # Pe[k] = prefix of the first 2k axes, what link k moves with
        Pe[0] = self._eye4
        for j in range(N_LINKS - 1):
            Pe[j + 1] = Pe[j] @ U[j]
        c = np.cos(q[0::2])[:, None]
        s = np.sin(q[0::2])[:, None]
        V = self._V.copy()
        V[:-1, :3, 3] = self._ax1 * c + self._ax1_cross * s + self._ax1_par * (1.0 - c)
        W = Pe @ V
        axis = W[:-1, :3, 2:4].transpose(0, 2, 1).reshape(N_AXES, 3)
        pivot = np.repeat(W[:-1, :3, 0], 2, axis=0)
        return Pose(axis, pivot, W[:, :, 5:9], W[:, :3, 1], W[-1, :3, 4])


def tip_jacobian(pose: Pose) -> np.ndarray:
    """Translational tip Jacobian (3, 12): column i is omega_i x (tip - r_i)."""
    return cross_rows(pose.axis, pose.tip - pose.pivot).T
