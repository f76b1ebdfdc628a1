"""Pneumatic statics of the 24 muscles: torque map, stiffness map G_j and the leading/trailing split.

U_act = -sum p_i V_i(L_i(q)) is linear in p, so every derivative is a pressure-weighted sum:
  torque   tau_j = A_j(q) p_j,  A_j[k, m] = V'(L_m) dL_m/dq_k                       (2 x 4)
  stiffness k_j = G_j(q) p_j, G_j rows [k1, k2, kc] = -(V'' dL dL^T + V' d^2L) entries  (3 x 4)
A U-joint's muscles only see that U-joint's two angles (routing.py), so the actuator part of K_q is
exactly block-diagonal. Holding q fixes each trailing pressure as an affine function of its leading
one (torque balance, 2x2 triangular solve per U-joint), which reduces G_j to G~_j (3 x 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model import mckibben
from host.model.morphology import N_UJOINTS, Morphology
from host.model.routing import Routing

LEAD = np.array([0, 2])  # muscle slots m = 2a + 0 inside a U-joint
TRAIL = np.array([1, 3])


@dataclass(frozen=True, slots=True)
class ActuatorTerms:
    """Everything pressure-independent about the muscles at one q, per U-joint."""

    L: np.ndarray  # (6, 4) lengths
    dL: np.ndarray  # (6, 4, 2)  # noqa: N815
    A: np.ndarray  # (6, 2, 4) torque map, tau_j = A_j p_j
    G: np.ndarray  # (6, 3, 4) stiffness map, [k1, k2, kc] = G_j p_j


class Actuation:
    def __init__(self, morph: Morphology) -> None:
        self.routing = Routing(morph)
        self.B = morph.fiber_length_m.reshape(N_UJOINTS, 4)
        self.N = morph.fiber_turns.reshape(N_UJOINTS, 4)

    def volumes(self, q: np.ndarray) -> np.ndarray:
        """Muscle volumes (6, 4) in m^3."""
        return mckibben.volume(self.routing.lengths(q), self.B, self.N)

    def terms(self, q: np.ndarray) -> ActuatorTerms:
        L, dL, h00, h01 = self.routing.compact_derivatives(q)
        v1 = mckibben.dvolume_dL(L, self.B, self.N)  # (6, 4)
        v2 = mckibben.d2volume_dL2(L, self.B, self.N)
        A = (v1[:, :, None] * dL).transpose(0, 2, 1)
        d0, d1 = dL[:, :, 0], dL[:, :, 1]
        G = np.empty((N_UJOINTS, 3, 4))
        G[:, 0] = -v2 * d0 * d0
        G[:, 1] = -v2 * d1 * d1  # d^2L/dq1^2 = 0 for every muscle
        G[:, 2] = -v2 * d0 * d1
        G[:, 0, 2:] -= v1[:, 2:] * h00
        G[:, 2, 2:] -= v1[:, 2:] * h01
        return ActuatorTerms(L, dL, A, G)


def torque(terms: ActuatorTerms, p: np.ndarray) -> np.ndarray:
    """Actuator joint torques (12,) for pressures p (24,) in Pa."""
    return np.einsum("jkm,jm->jk", terms.A, p.reshape(N_UJOINTS, 4)).reshape(-1)


def stiffness_blocks(terms: ActuatorTerms, p: np.ndarray) -> np.ndarray:
    """The six 2x2 actuator stiffness blocks (6, 2, 2) from k_j = G_j p_j."""
    k = np.einsum("jrm,jm->jr", terms.G, p.reshape(N_UJOINTS, 4))
    blocks = np.empty((N_UJOINTS, 2, 2))
    blocks[:, 0, 0] = k[:, 0]
    blocks[:, 1, 1] = k[:, 1]
    blocks[:, 0, 1] = blocks[:, 1, 0] = k[:, 2]
    return blocks


def _inv2(M: np.ndarray) -> np.ndarray:
    """Batch inverse of 2x2 matrices (n, 2, 2) in closed form (cheaper than LAPACK at this size)."""
    a, b, c, d = M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1]
    det = a * d - b * c
    out = np.empty_like(M)
    out[:, 0, 0] = d / det
    out[:, 0, 1] = -b / det
    out[:, 1, 0] = -c / det
    out[:, 1, 1] = a / det
    return out


def trailing_map(terms: ActuatorTerms) -> tuple[np.ndarray, np.ndarray]:
    """(T, Ainv): trailing = T_j u_j - Ainv_j tau_other_j holds tau_act + tau_other = 0 at this q.

    A_tt is triangular with diagonal -r F/p < 0 (a trailing muscle always pulls the negative way), so it
    is invertible everywhere inside the joint limits.
    """
    A_tt = terms.A[:, :, TRAIL]
    A_tl = terms.A[:, :, LEAD]
    Ainv = _inv2(A_tt)
    return -Ainv @ A_tl, Ainv


def reduced_stiffness_map(terms: ActuatorTerms, T: np.ndarray) -> np.ndarray:
    """G~_j = G_j[:, lead] + G_j[:, trail] T_j, (6, 3, 2): how k_j moves with the two leading pressures."""
    return terms.G[:, :, LEAD] + terms.G[:, :, TRAIL] @ T
