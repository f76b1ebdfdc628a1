"""Gravity torque and the analytic gravity Hessian K_g from the PoE axes.

U_g = -sum_k m_k g . c_k(q). For revolute axes (omega_i, r_i) the CoM derivatives are
dc/dq_l = omega_l x (c - r_l) and, for i <= l, d^2c/dq_i dq_l = omega_i x (omega_l x (c - r_l)). Summing
over the links distal to axis l collapses to one moment vector w_l = sum m_k (c_k - r_l), so the whole
12x12 Hessian is one outer product: K_g[i, l] = -omega_i . ((omega_l x w_l) x g) for i <= l. It couples
U-joints (it is not block-sparse) but does not depend on pressure, so dK/du stays block-sparse.
"""

from __future__ import annotations

import numpy as np

from host.model.kinematics import Pose, cross_rows
from host.model.morphology import N_AXES, N_LINKS, Morphology


class Gravity:
    def __init__(self, morph: Morphology) -> None:
        masses = np.array([lk.mass_kg for lk in morph.links])
        # Axis i moves links k >= i // 2 + 1 (link 0 is bolted to the base).
        moved = np.arange(N_LINKS)[None, :] >= (np.arange(N_AXES)[:, None] // 2 + 1)
        self.mass_sel = moved * masses[None, :]  # (12, 7)
        self.mass_distal = self.mass_sel.sum(axis=1)  # (12,)
        self.g = np.asarray(morph.gravity_m_s2, dtype=float)
        self.masses = masses
        self._lower = np.tril_indices(N_AXES, -1)
        # [g]x, so that omega_i . (v_l x g) = -(omega @ [g]x @ v^T)[i, l] needs no second cross product
        gx, gy, gz = self.g
        self._g_cross = np.array([[0.0, -gz, gy], [gz, 0.0, -gx], [-gy, gx, 0.0]])

    def moments(self, pose: Pose) -> np.ndarray:
        """w_l = sum over distal links of m_k (c_k - r_l), (12, 3)."""
        return self.mass_sel @ pose.com - self.mass_distal[:, None] * pose.pivot

    def energy(self, pose: Pose) -> float:
        return float(-(self.masses @ pose.com) @ self.g)

    def torque(self, pose: Pose) -> np.ndarray:
        """Generalised gravity torque -dU_g/dq (12,)."""
        return cross_rows(pose.axis, self.moments(pose)) @ self.g

    def hessian(self, pose: Pose) -> np.ndarray:
        """K_g = d^2 U_g / dq^2 (12, 12), symmetric."""
        v = cross_rows(pose.axis, self.moments(pose))
        A = pose.axis @ self._g_cross @ v.T  # A[i, l] = -omega_i . (v_l x g), valid for i <= l
        A[self._lower] = A.T[self._lower]
        return A
