"""Leading pressures that make the tip compliance as isotropic as possible at a fixed posture.

Used to check that a morphology can reach a round compliance ellipsoid (the paper's S-curve reaches
0.88 at q = 0 with gravity-free pressures). The gradient comes from J_c: an eigenvalue of C_x moves by
e^T dC e, so d(lambda_k)/du = w_k^T J_c with w_k = [e0^2, e1^2, e2^2, 2 e1 e0, 2 e2 e0, 2 e2 e1]. The
trailing pressures are affine in u at fixed q, so keeping them inside the limits is a linear constraint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from host.model.arm import ArmModel, ModelState


@dataclass(frozen=True)
class IsotropyResult:
    u: np.ndarray  # (12,) leading pressures, Pa
    state: ModelState  # the model evaluated there (state.isotropy, state.principal_compliance)


def _eig_weights(V: np.ndarray) -> np.ndarray:
    """Rows k: the vec-order weights that turn a J_c column into d(lambda_k)."""
    e0, e1, e2 = V[0], V[1], V[2]
    return np.stack([e0 * e0, e1 * e1, e2 * e2, 2 * e1 * e0, 2 * e2 * e0, 2 * e2 * e1], axis=1)


def most_isotropic_leading(arm: ArmModel, q: np.ndarray, gravity: bool = False, starts: int = 4,
                           floor_fraction: float = 0.05, seed: int = 0) -> IsotropyResult:
    """Maximise smallest/largest principal compliance over the 12 leading pressures at posture q.

    Every pressure (leading and the trailing ones that hold q) stays within the morphology's limits,
    and above ``floor_fraction`` of p_max so that no joint loses its stiffness entirely.
    """
    q = np.asarray(q, dtype=float)
    scale = 1e5  # optimise in units of 100 kPa for conditioning
    lo = np.maximum(arm.p_min, floor_fraction * arm.p_max)
    hi = arm.p_max
    T, t = arm.trailing_map(q, gravity)
    # trailing = M u + t (block-diagonal M), as linear inequality constraints on x = u / scale
    M = arm.block_diagonal(T)
    t = t.reshape(-1)
    lo_t, hi_t = lo[1::2], hi[1::2]
    constraints = [
        {"type": "ineq", "fun": lambda x: M @ (x * scale) + t - lo_t, "jac": lambda x: M * scale},
        {"type": "ineq", "fun": lambda x: hi_t - M @ (x * scale) - t, "jac": lambda x: -M * scale},
    ]

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        st = arm.evaluate_leading(q, x * scale, gravity)
        w = st.principal_compliance
        if w[0] <= 1e-12 * w[2]:  # singular (e.g. the straight arm at rest): nothing to improve
            return 1e3, np.zeros(12)
        dlam = _eig_weights(st.principal_directions) @ st.J_c  # (3, 12)
        grad = (dlam[2] / w[2] - dlam[0] / w[0]) * scale
        return float(np.log(w[2] / w[0])), grad

    rng = np.random.default_rng(seed)
    bounds = list(zip(lo[0::2] / scale, hi[0::2] / scale, strict=True))
    best: tuple[float, np.ndarray] | None = None
    for k in range(starts):
        frac = 0.5 if k == 0 else rng.uniform(0.2, 0.8, 12)
        x0 = (lo[0::2] + frac * (hi[0::2] - lo[0::2])) / scale
        res = minimize(objective, x0, jac=True, method="SLSQP", bounds=bounds, constraints=constraints,
                       options={"maxiter": 300, "ftol": 1e-10})
        p = arm.trailing_pressures(q, res.x * scale, gravity)
        feasible = np.all(p >= lo - 1.0) and np.all(p <= hi + 1.0)
        if feasible and (best is None or res.fun < best[0]):
            best = (float(res.fun), res.x * scale)
    if best is None:
        raise ValueError("no feasible leading pressures found at this posture")
    u = np.clip(best[1], lo[0::2], hi[0::2])
    return IsotropyResult(u, arm.evaluate_leading(q, u, gravity))
