"""The reconfiguration study (paper Fig. 8): the same segments, stacked straight (baseline) or folded
into the S-curve, compared at the resting pose q = 0.

Pressures sit at a gravity-free equilibrium (actuator-only stiffness, trailing pressures from the
gravity-free torque balance) so that q = 0 stays an equilibrium, as in the paper. The most isotropic
leading pressures come from ``host.model.isotropy.most_isotropic_leading``. Isotropy is smallest /
largest principal compliance; the straight stack cannot translate its tip along its own axis at q = 0,
so one principal compliance is zero (an infinite principal stiffness, reported as ``None``).

The workspace cross-sections are sampled: joints drawn uniformly in +-40 deg (within the joint
limits), tip positions kept when they lie within a thin slab around the front (x-z) or side (y-z)
plane through the resting tip. Like the paper's, they ignore self-collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model import ArmModel
from host.model.isotropy import most_isotropic_leading

SWEEP_RAD = np.deg2rad(40.0)
SINGULAR = 1e-9  # a principal compliance below this fraction of the largest counts as zero


@dataclass(frozen=True)
class IsotropyStudy:
    arm: str
    p: np.ndarray  # (24,) Pa at the gravity-free equilibrium q = 0
    C_x: np.ndarray  # (3, 3) m/N, actuator-only stiffness
    isotropy: float
    principal_compliance: np.ndarray  # (3,) m/N ascending
    principal_directions: np.ndarray  # (3, 3) columns
    energy_J: float  # noqa: N815
    residual_Nm: float  # noqa: N815  max |net torque| at q = 0, gravity off (0: q = 0 is an equilibrium)

    @property
    def principal_stiffness(self) -> list[float | None]:
        """N/m, descending (stiffest first, the paper's order); None where the compliance is zero."""
        c = self.principal_compliance
        return [None if ci <= SINGULAR * c[-1] else float(1.0 / ci) for ci in c]


@dataclass(frozen=True)
class Workspace:
    tips: np.ndarray  # (n, 3) sampled tip positions, m
    center: np.ndarray  # (3,) resting tip: the section planes pass through it
    half_width_m: float

    def section(self, plane: str) -> np.ndarray:
        """(m, 2) in-plane coordinates of the samples within the slab: plane 'xz' (front) or 'yz' (side)."""
        normal, keep = {"xz": (1, [0, 2]), "yz": (0, [1, 2])}[plane]
        near = np.abs(self.tips[:, normal] - self.center[normal]) <= self.half_width_m
        return self.tips[near][:, keep]


def isotropy_study(arm: ArmModel, seed: int = 0) -> IsotropyStudy:
    q = np.zeros(12)
    best = most_isotropic_leading(arm, q, gravity=False, seed=seed)
    st = best.state
    residual = float(np.max(np.abs(arm.torque_residual(q, st.p, gravity=False))))
    return IsotropyStudy(arm.morph.name, st.p, st.C_x, float(st.isotropy), st.principal_compliance,
                         st.principal_directions, float(st.energy_J), residual)


def sample_workspace(arm: ArmModel, n: int, rng: np.random.Generator,
                     half_width_m: float = 0.025) -> Workspace:
    """n random postures with every joint in +-40 deg (clipped to the limits) -> tip positions."""
    lo = np.maximum(arm.q_min, -SWEEP_RAD)
    hi = np.minimum(arm.q_max, SWEEP_RAD)
    Q = rng.uniform(lo, hi, size=(n, 12))
    # the extreme corners draw the boundary that uniform sampling of a 12-D box almost never reaches
    corners = _corner_samples(lo, hi, n // 4, rng)
    tips = np.array([arm.tip_position(q) for q in np.vstack([Q, corners])])
    return Workspace(tips, arm.tip_position(np.zeros(12)), half_width_m)


def _corner_samples(lo: np.ndarray, hi: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Postures with every joint at -40 deg, 0 or +40 deg (the fully bent shapes bound the sections)."""
    pick = rng.integers(0, 3, size=(n, lo.size))
    return np.choose(pick, [lo, np.zeros_like(lo), hi])
