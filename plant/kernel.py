"""The plant's per-step muscle arithmetic compiled with numba: geometry (L, dL/dq, V) and torques.

Why compiled: ``MuscleDrive.geometry`` and ``torques_from`` are ~25 numpy calls on arrays of 6-24 entries,
1-3 us each whatever they compute, so the Python side of one 2 ms plant step cost ~20x MuJoCo's own
``mj_step`` (about 10 us for this 12-hinge chain): 220 us per step, three or four steps per host cycle
in a virtual-time run. The arithmetic is a few hundred flops.

Same operations in the same order as ``host.model.routing.Routing.compact_derivatives``,
``host.model.mckibben.volume``/``tension`` and ``MuscleDrive.torques_from``, so the two paths agree to the
last bit (tests/plant/test_plant_kernel.py holds them to each other; numpy's SIMD ``maximum`` returns the
second operand for equal values, as ``_max`` does). ``cos``/``sin`` are libm's on both paths on this
machine (no AVX-512, where numpy would use its own). Imported on first use only (``host.model.jit``);
``UMARM_NO_JIT=1`` or no numba keeps the numpy path.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from host.model.mckibben import FOUR_PI


@njit(cache=True, inline="always")
def _max(a, b):  # pragma: no cover - compiled
    """numpy's ``maximum`` on contiguous float64 arrays (AVX2 ``max_pd``: NaN in a kept, ties -> b)."""
    return a if (a > b or a != a) else b


@njit(cache=True, error_model="numpy")
def geometry(q, L0, lin0, a1, ka1, kappa, dl_axis0, B6, N6, floor, dead, L, dL, V):  # pragma: no cover
    """Muscle lengths L (6, 4), dL/dq_j (6, 4, 2) and chamber volumes V (24,) at q, into the outputs."""
    for j in range(L0.shape[0]):
        q0 = q[2 * j]
        q1 = q[2 * j + 1]
        cq = np.cos(q0)
        sq = np.sin(q0)
        c = 1.0 - kappa[j, 0] * (1.0 - cq)
        for m in range(4):
            L[j, m] = L0[j, m] - lin0[j, m] * q0
        for m in range(2):
            L[j, 2 + m] -= a1[j, m] * c * q1
            dL[j, m, 0] = dl_axis0[j, m]
            dL[j, m, 1] = 0.0
            dL[j, 2 + m, 0] = ka1[j, m] * sq * q1
            dL[j, 2 + m, 1] = -a1[j, m] * c
        for m in range(4):
            b, n, x = B6[j, m], N6[j, m], L[j, m]
            i = 4 * j + m
            V[i] = _max((b * b - x * x) * x / (FOUR_PI * n * n), floor[i]) + dead[i]


@njit(cache=True, error_model="numpy")
def torques(L, dL, p, B6, N6, tau, F):  # pragma: no cover - compiled
    """Joint torques tau (12,) = -(dL/dq)^T F and tensions F (24,) from the chamber gauge pressures p."""
    for j in range(L.shape[0]):
        for m in range(4):
            b, n, x = B6[j, m], N6[j, m], L[j, m]
            F[4 * j + m] = _max(-p[4 * j + m] * ((b * b - 3.0 * x * x) / (FOUR_PI * n * n)), 0.0)
        for k in range(2):
            s = dL[j, 0, k] * F[4 * j]
            for m in range(1, 4):
                s += dL[j, m, k] * F[4 * j + m]
            tau[2 * j + k] = -s
