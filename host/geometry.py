"""Small pure geometry helpers: quaternion <-> rotation matrix, and the ellipsoid axes of a compliance matrix
(the visual logs). The pose bridge's joint reconstruction and the logs share these conversions."""

from __future__ import annotations

import numpy as np


def rotation_to_quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a proper rotation matrix (Shepperd's method, branch on the trace)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def quaternion_wxyz_to_rotation(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of quaternions (n, 4) given as (w, x, y, z), the mocap datagram's and
    MuJoCo's order. Normalised first: a mocap SDK's float32 quaternions are unit only to ~1e-7."""
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotation_to_quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of one rotation matrix, w >= 0 (the datagram's order; one sign for one rotation)."""
    x, y, z, w = rotation_to_quaternion_xyzw(R)
    q = np.array([w, x, y, z])
    return -q if w < 0 else q


def compliance_ellipsoid(C: np.ndarray, metres_per_unit: float) -> tuple[np.ndarray, np.ndarray]:
    """(half sizes (3,), quaternion xyzw (4,)) of the ellipsoid whose semi-axes are the principal
    compliances (m/N) times ``metres_per_unit``: the tip deflection under a unit force in each direction."""
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    return np.maximum(w, 0.0) * metres_per_unit, rotation_to_quaternion_xyzw(V)
