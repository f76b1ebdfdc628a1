"""McKibben muscle energy model (Bruder et al. 2018), vectorised over muscles.

The braid is inextensible, so the chamber is a cylinder of length L wound by fibers of length B with N
turns: V(L) = (B^2 - L^2) L / (4 pi N^2). Gas at gauge pressure p does work p dV, so the muscle pulls
with F = -p dV/dL = p (3 L^2 - B^2) / (4 pi N^2), positive for L > B/sqrt(3). Everything the model
needs (torques, stiffness) is p times a derivative of V, which is why stiffness is linear in pressure.
"""

from __future__ import annotations

import numpy as np

FOUR_PI = 4.0 * np.pi


def volume(L: np.ndarray, B: np.ndarray, N: np.ndarray) -> np.ndarray:
    """Chamber volume in m^3."""
    return (B * B - L * L) * L / (FOUR_PI * N * N)


def dvolume_dL(L: np.ndarray, B: np.ndarray, N: np.ndarray) -> np.ndarray:
    """dV/dL in m^2; negative where the muscle pulls."""
    return (B * B - 3.0 * L * L) / (FOUR_PI * N * N)


def d2volume_dL2(L: np.ndarray, B: np.ndarray, N: np.ndarray) -> np.ndarray:
    """d^2V/dL^2 in m; always negative, so -p V'' dL dL^T is a positive stiffness."""
    return -6.0 * L / (FOUR_PI * N * N)


def tension(L: np.ndarray, p: np.ndarray, B: np.ndarray, N: np.ndarray) -> np.ndarray:
    """Pulling force in N, clipped at 0: a braid shorter than B/sqrt(3) goes slack instead of pushing.

    Inside the joint limits the loader guarantees L > B/sqrt(3), where this equals -p dV/dL exactly.
    """
    return np.maximum(-np.asarray(p) * dvolume_dL(L, B, N), 0.0)
