"""Task compliance C_x = J C_q J^T and the compliance Jacobian J_c (paper Eqs. 9-12).

dK_q/du only touches the 2x2 block of the U-joint that owns u (gravity stiffness does not depend on
pressure), so column i of J_c needs only the two columns of J C_q belonging to that block:
dC_x/du_i = -(J C_q)[:, blk] dK_blk/du_i (C_q J^T)[blk, :]. That is 12 rank-2 updates instead of 12
full 12x12 products, which is what keeps the host's iterative inverse compliance cheap.
"""

from __future__ import annotations

import numpy as np

from host.model.morphology import N_UJOINTS

# vec(C_x) = [C00, C11, C22, C10, C20, C21]
VEC_ROWS = np.array([0, 1, 2, 1, 2, 2])
VEC_COLS = np.array([0, 1, 2, 0, 0, 1])


def vec_sym3(C: np.ndarray) -> np.ndarray:
    """The six independent entries of a symmetric 3x3 matrix, in the paper's order."""
    return C[VEC_ROWS, VEC_COLS]


def task_compliance(J: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C_q, J C_q, C_x). K must be invertible; a singular K means some joint has no stiffness."""
    C_q = np.linalg.inv(K)
    JC = J @ C_q
    C_x = JC @ J.T
    C_x = 0.5 * (C_x + C_x.T)
    return C_q, JC, C_x


def compliance_jacobian(JC: np.ndarray, G_tilde: np.ndarray) -> np.ndarray:
    """J_c (6, 12): column 2j + a is vec(dC_x/du) for the leading pressure of axis a of U-joint j.

    ``JC`` is J C_q (3, 12); ``G_tilde`` (6, 3, 2) holds the reduced stiffness maps G~_j.
    """
    P = JC.reshape(3, N_UJOINTS, 2)
    Px, Py = P[VEC_ROWS], P[VEC_COLS]  # (6 entries, 6 joints, 2)
    W = np.empty((6, N_UJOINTS, 3))
    W[:, :, 0] = Px[:, :, 0] * Py[:, :, 0]
    W[:, :, 1] = Px[:, :, 1] * Py[:, :, 1]
    W[:, :, 2] = Px[:, :, 0] * Py[:, :, 1] + Px[:, :, 1] * Py[:, :, 0]
    return -np.einsum("ejr,jra->eja", W, G_tilde).reshape(6, 2 * N_UJOINTS)


def principal(C_x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(compliances ascending (3,), directions as columns (3, 3), isotropy = smallest / largest)."""
    w, V = np.linalg.eigh(C_x)
    iso = float(w[0] / w[-1]) if w[-1] > 0 else 0.0
    return w, V, iso
