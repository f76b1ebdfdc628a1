"""C_x for a whole population of leading-pressure vectors at one fixed posture (the global baseline's
objective).

At fixed q the pressures that hold q are affine in the leading pressures u and K_q is linear in the
pressures, so K_q(u) = K_0 + sum_i u_i dK_i exactly. The affine map is read off the model itself
(``ArmModel.trailing_pressures`` and ``ArmModel.stiffness`` at u = 0 and the 12 unit vectors), not
re-derived, and then a differential-evolution generation costs one batched 12x12 solve instead of one
model call per member. Why it matters: the benchmark compares solve times, and a global baseline slowed
by Python call overhead would flatter the iterative solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model import ArmModel
from host.tasks.compliance import vec


@dataclass(frozen=True)
class AffineCompliance:
    J: np.ndarray  # (3, 12) tip Jacobian at q
    K0: np.ndarray  # (12, 12) K_q at u = 0 (trailing pressures still balance gravity)
    dK: np.ndarray  # noqa: N815  (12, 12, 12) dK_q/du_i, Nm/rad per Pa
    P0: np.ndarray  # (24,) pressures at u = 0
    dP: np.ndarray  # noqa: N815  (24, 12) d p / d u

    def pressures(self, U: np.ndarray) -> np.ndarray:
        """(S, 24) pressures holding q for leading pressures U (S, 12)."""
        return self.P0 + U @ self.dP.T

    def compliance(self, U: np.ndarray) -> np.ndarray:
        """(S, 3, 3) task compliance for leading pressures U (S, 12)."""
        K = self.K0 + np.einsum("si,ijk->sjk", U, self.dK)
        X = np.linalg.solve(K, np.broadcast_to(self.J.T, (U.shape[0], 12, 3)))
        C = self.J @ X
        return 0.5 * (C + C.transpose(0, 2, 1))


def affine_compliance(arm: ArmModel, q: np.ndarray, gravity: bool = True) -> AffineCompliance:
    q = np.asarray(q, dtype=float)
    step = 1e5  # Pa; any size is exact (the map is affine), 100 kPa keeps the differences well above rounding
    E = np.vstack([np.zeros(12), step * np.eye(12)])
    P = np.stack([arm.trailing_pressures(q, e, gravity) for e in E])  # (13, 24)
    K = np.stack([arm.stiffness(q, p, gravity) for p in P])  # (13, 12, 12)
    return AffineCompliance(J=arm.tip_jacobian(q), K0=K[0], dK=(K[1:] - K[0]) / step, P0=P[0],
                            dP=(P[1:] - P[0]).T / step)


def relative_errors(C: np.ndarray, C_target: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """(S,) ||W vec(C - C*)|| / ||W vec(C*)|| for a stack C (S, 3, 3): the batched form of
    ``host.controller.compliance_error`` (unit weights by default; checked equal in the tests)."""
    w = np.ones(6) if weights is None else np.asarray(weights, float)
    c_t = w * vec(C_target)
    return np.linalg.norm(w * vec(C) - c_t, axis=-1) / np.linalg.norm(c_t)
