"""Compliance targets C_x,d(t): named profiles and a switching schedule.

A profile fixes principal stiffnesses along world x, y, z (N/m). Why stiffness rather than raw C_x
entries: the paper's profiles ("x-soft/y-stiff", "all-stiff", ...) are stated per direction, and a
user can reason in N/m. A profile may leave z free (``None``): a hanging arm's tip barely moves along
z, so its z compliance is near zero and not shapeable; weighting those entries out keeps the inverse
compliance step from fighting an unreachable target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model.compliance import VEC_COLS, VEC_ROWS
from host.tasks.trajectory import min_jerk_scalar

# vec(C) order of the paper: [C00, C11, C22, C10, C20, C21]
VEC_INDEX = tuple(zip(VEC_ROWS.tolist(), VEC_COLS.tolist(), strict=True))


def vec(C: np.ndarray) -> np.ndarray:
    """vec(C_x) in the paper's order, for one (3,3) or a stack (..., 3, 3)."""
    return np.asarray(C)[..., VEC_ROWS, VEC_COLS]


def unvec(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, float)
    C = np.empty((*v.shape[:-1], 3, 3))
    for k, (r, c) in enumerate(VEC_INDEX):
        C[..., r, c] = v[..., k]
        C[..., c, r] = v[..., k]
    return C


@dataclass(frozen=True)
class Profile:
    """Principal tip stiffnesses (N/m) along world x, y, z; None = direction not controlled."""

    name: str
    stiffness_n_per_m: tuple[float | None, float | None, float | None]

    def target(self) -> tuple[np.ndarray, np.ndarray]:
        """(C_x,d (3,3) in m/N, weights (6,) on vec entries); uncontrolled directions get weight 0."""
        k = self.stiffness_n_per_m
        C = np.zeros((3, 3))
        free = [ki is None for ki in k]
        for a, ki in enumerate(k):
            if ki is not None:
                C[a, a] = 1.0 / ki
        w = np.array([0.0 if (free[r] or free[c]) else 1.0 for r, c in VEC_INDEX])
        return C, w


# The paper's named profiles (whiteboard writing, figure-8, key-and-drawer). Values are the defaults a
# task can override in its [compliance.profiles] table; they sit inside the model arm's reachable range
# around the hanging posture: the baseline arm spans about 5.7 to 10.9 N/m in x and y at q = 0 over
# 0..400 kPa (the paper's isotropic S-curve is about 12 N/m in every direction).
BUILTIN_PROFILES: dict[str, Profile] = {
    p.name: p
    for p in (
        Profile("all-stiff", (10.0, 10.0, None)),
        Profile("all-soft", (6.5, 6.5, None)),
        Profile("x-soft/y-stiff", (6.5, 10.0, None)),
        Profile("x-stiff/y-soft", (10.0, 6.5, None)),
        Profile("x-semi-stiff/y-soft", (8.5, 6.5, None)),
        Profile("isotropic", (8.5, 8.5, None)),
    )
}


@dataclass(frozen=True)
class ComplianceSchedule:
    """Piecewise-constant profile sequence with optional minimum-jerk blending at each switch.

    ``times_s[k]`` is when ``profiles[k]`` becomes the target; ``times_s[0]`` must be 0. Blending is on
    vec(C) (a convex combination of SPD matrices is SPD) and on the weights.
    """

    times_s: tuple[float, ...]
    profiles: tuple[Profile, ...]
    blend_s: float = 0.0

    def index(self, t: float) -> int:
        return max(0, int(np.searchsorted(np.asarray(self.times_s), t, side="right")) - 1)

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray, str]:
        """(C_x,d, weights, profile name) at time t."""
        k = self.index(t)
        C, w = self.profiles[k].target()
        if self.blend_s > 0.0 and k > 0 and t - self.times_s[k] < self.blend_s:
            s = min_jerk_scalar((t - self.times_s[k]) / self.blend_s)
            C0, w0 = self.profiles[k - 1].target()
            C = (1.0 - s) * C0 + s * C
            w = (1.0 - s) * w0 + s * w
        return C, w, self.profiles[k].name
