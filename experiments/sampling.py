"""Random gravity-equilibrium states for the static benchmark (paper Sec. "Static Pose-to-Pose Reaching").

A state is a set of pressures at which the arm rests under gravity. Drawing 24 pressures blindly
almost never gives a rest posture inside the joint limits, so a draw is: a posture proposal q~ and 12
random leading pressures u, the 12 trailing pressures from the gravity torque balance at q~
(``ArmModel.trailing_pressures``); accepted when all 24 pressures lie in the band and the rest posture
is stable (K_q positive definite, so the arm would actually stay there). ``ArmModel.equilibrium_q`` of
the accepted pressures, started at q~, then gives the configuration, which is what the solvers'
evaluation uses too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model import ArmModel
from host.model.model_errors import EquilibriumError
from umarm_errors import UmarmError


@dataclass(frozen=True)
class EquilibriumSample:
    q: np.ndarray  # (12,) rest posture under gravity, rad
    p: np.ndarray  # (24,) Pa, trailing pressures balance gravity at q
    draws: int  # proposals it took (acceptance diagnostics)


def pressure_band(arm: ArmModel, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per muscle: the pressure limits inset by ``margin`` of the range on both sides."""
    inset = margin * (arm.p_max - arm.p_min)
    return arm.p_min + inset, arm.p_max - inset


def sample_equilibrium(arm: ArmModel, rng: np.random.Generator, margin: float = 0.1,
                       posture_fraction: float = 0.4, max_draws: int = 10_000) -> EquilibriumSample:
    """One random stable gravity-equilibrium state with every pressure inside the inset band.

    ``posture_fraction`` scales the joint-limit box the proposals come from: the IK keeps a margin
    from the limits, so targets right at a limit would only measure that margin.
    """
    lo, hi = pressure_band(arm, margin)
    for draw in range(1, max_draws + 1):
        q_prop = rng.uniform(posture_fraction * arm.q_min, posture_fraction * arm.q_max)
        u = rng.uniform(lo[0::2], hi[0::2])
        p = arm.trailing_pressures(q_prop, u, gravity=True)
        if np.any(p < lo) or np.any(p > hi):
            continue
        try:
            q = arm.equilibrium_q(p, q0=q_prop, gravity=True)
        except EquilibriumError:
            continue
        if np.any(q < arm.q_min) or np.any(q > arm.q_max):
            continue
        if np.linalg.eigvalsh(arm.stiffness(q, p, gravity=True))[0] <= 0.0:
            continue
        return EquilibriumSample(q, p, draw)
    raise UmarmError(f"{arm.morph.name}: no stable equilibrium in {max_draws} draws (margin {margin})")
