"""Tendon routing: muscle lengths of each U-joint as a function of that U-joint's two angles only.

The paper routes every tendon over bearings, which act as pulleys: a pulley of radius r turns length
into angle linearly, L = L0 - sigma r q, with no tension-dependent negative stiffness (a straight
tendon across the pivot would add about -F h per muscle and can make K_q indefinite). The axis-1 pulley
rides on the cross that axis 0 turns, so its tendons leave the parent-side bearings tilted by q0 and
see the foreshortened moment arm r1 c(q0), c = 1 - kappa (1 - cos q0). That in-joint cross-axis term is
the only source of k_c, zero at q = 0 and growing with the joint angles, as the paper reports ("mild
coupling at large joint angles, local to the U-joint").

Per U-joint the muscles are ordered m = 2 a + s (axis a, s = 0 leading "+", s = 1 trailing "-"), so a
(6, 4) array flattens to the global muscle index 4 j + 2 a + s.
"""

from __future__ import annotations

import numpy as np

from host.model.morphology import N_UJOINTS, Morphology

SIGMA = np.array([1.0, -1.0, 1.0, -1.0])  # +1 leading, -1 trailing, per muscle slot m = 2a + s


class Routing:
    """Per-U-joint pulley constants, precomputed as (6, 1) columns for broadcasting."""

    def __init__(self, morph: Morphology, rest_length_m: np.ndarray | None = None) -> None:
        # rest_length_m (24,): per-muscle installed lengths of an arm built to tolerance (the plant's
        # mismatch); the model itself always takes the morphology's one length per muscle type.
        L0 = morph.nominal_length_m if rest_length_m is None else np.asarray(rest_length_m, dtype=float)
        self.L0 = L0.reshape(N_UJOINTS, 4)
        r = morph.pulley_radius.reshape(N_UJOINTS, 2)
        self.r0 = r[:, :1]
        self.r1 = r[:, 1:]
        self.kappa = np.array([u.cross_axis_coupling for u in morph.ujoints]).reshape(N_UJOINTS, 1)
        self._s01 = SIGMA[None, :2]
        self._s23 = SIGMA[None, 2:]
        self._a1 = self._s23 * self.r1  # sigma r1 for the axis-1 muscles, (6, 2)
        self._ka1 = self.kappa * self._a1
        self._lin0 = np.zeros((N_UJOINTS, 4))
        self._lin0[:, :2] = self._s01 * self.r0  # axis-0 length slope, zero for the axis-1 muscles
        self._dL_template = np.zeros((N_UJOINTS, 4, 2))
        self._dL_template[:, :2, 0] = -self._s01 * self.r0

    def constants(self) -> tuple[np.ndarray, ...]:
        """(L0, axis-0 slope, sigma r1, kappa sigma r1, kappa, axis-0 dL/dq0): what
        ``compact_derivatives`` evaluates from, for a compiled copy of it (``plant.kernel.geometry``)."""
        return (self.L0, self._lin0, self._a1, self._ka1, self.kappa,
                np.ascontiguousarray(self._dL_template[:, :2, 0]))

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """Muscle lengths (6, 4) in m."""
        qj = q.reshape(N_UJOINTS, 2)
        q0, q1 = qj[:, :1], qj[:, 1:]
        c = 1.0 - self.kappa * (1.0 - np.cos(q0))
        L = np.empty((N_UJOINTS, 4))
        L[:, :2] = self.L0[:, :2] - self._s01 * self.r0 * q0
        L[:, 2:] = self.L0[:, 2:] - self._s23 * self.r1 * c * q1
        return L

    def compact_derivatives(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(L (6, 4), dL (6, 4, 2), H00, H01 (6, 2) of the axis-1 muscles): the only non-zero second
        derivatives (axis-0 muscles are linear in q0; every muscle is linear in q1)."""
        q0 = q[0::2, None]
        q1 = q[1::2, None]
        cq, sq = np.cos(q0), np.sin(q0)
        c = 1.0 - self.kappa * (1.0 - cq)
        ka1 = self._ka1  # kappa sigma r1, (6, 2)
        L = self.L0 - self._lin0 * q0
        L[:, 2:] -= self._a1 * c * q1
        dL = self._dL_template.copy()
        dL[:, 2:, 0] = ka1 * sq * q1
        dL[:, 2:, 1] = -self._a1 * c
        return L, dL, ka1 * cq * q1, ka1 * sq

    def derivatives(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lengths (6, 4), dL/dq_j (6, 4, 2) and d^2L/dq_j^2 (6, 4, 2, 2) w.r.t. the U-joint's own angles."""
        L, dL, h00, h01 = self.compact_derivatives(q)
        H = np.zeros((N_UJOINTS, 4, 2, 2))
        H[:, 2:, 0, 0] = h00
        H[:, 2:, 0, 1] = H[:, 2:, 1, 0] = h01
        return L, dL, H
