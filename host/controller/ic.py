"""One inverse-compliance step per cycle on the 12 leading pressures u (the paper's Eq. 13 + null space).

    (ĴᵀĴ + λ²I + μH_B) Δ = Ĵᵀê − μ∇B                           primary (bounded DLS)
    Δ += N_c z,   N_c = I − Ĵ⁺Ĵ,   z = −k_E ∇E/|∇E| − μ∇B        stored-energy descent in the null space

Everything is solved in normalised units: pressures divided by their bound width, compliance entries by
the target's size, with per-entry weights (an uncontrolled direction gets 0). Why: raw J_c entries are
~1e-7 m/N per Pa, so λ and μ would otherwise depend on the arm's size and on the profile.

The barrier covers the leading pressures (as in the paper) and, through the affine trailing map
t = T u + b, the trailing ones too: a leading pressure inside its box is useless if its partner is pushed
outside. A fraction-to-boundary rule (interior-point practice) keeps every pressure strictly inside.
Stored energy E = Σ p_i V_i is linear in u at fixed q, so its gradient is V_lead + Tᵀ V_trail.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from host.controller import compiled
from host.tasks.compliance import vec

if TYPE_CHECKING:
    from host.controller.reference_model import ReferenceState


@dataclass(frozen=True)
class IcConfig:
    damping: float = 0.05  # λ (normalised)
    barrier_weight: float = 1e-4  # μ (bias on the compliance solution ∝ μ; the margin gives PID headroom)
    energy_gain: float = 0.02  # k_E, normalised step per cycle along −∇E in the null space
    max_step: float = 0.02  # max |Δũ| per cycle (fraction of the pressure range)
    boundary_fraction: float = 0.9  # fraction-to-boundary τ
    margin: float = (
        0.1  # reference pressures stay this fraction of the range inside the limits (PID headroom)
    )


@dataclass
class IcResult:
    du: np.ndarray  # (12,) Pa
    error: np.ndarray  # weighted, normalised compliance error ê (6,)
    energy_grad: np.ndarray  # ∇_u E (12,) J/Pa


def _barrier(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gradient and Hessian diagonal of −Σ[ln x + ln(1 − x)] on normalised x ∈ (0, 1); distances floored
    so an iterate that starts outside (the trailing map moved with q) is pushed back instead of NaN."""
    a = np.maximum(x, 1e-4)
    b = np.maximum(1.0 - x, 1e-4)
    return 1.0 / b - 1.0 / a, 1.0 / (a * a) + 1.0 / (b * b)


def _max_feasible(x: np.ndarray, d: np.ndarray, tau: float) -> np.ndarray:
    """Per U-joint step fraction α_j ≤ 1 keeping (1 − τ) of the distance to 0 and 1 for its 4 pressures.

    ``x``, ``d``: [ũ (12), t̃ (12)] in pair order 2j + a. Per joint and not global: a trailing map couples
    only the two pairs of one U-joint, so one joint resting on a bound must not freeze the other five
    (a global α does exactly that after a profile switch). Entries already outside are left to the barrier.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(d < 0.0, x / -d, (1.0 - x) / d)
    room = np.where((x > 0.0) & (x < 1.0) & (d != 0.0), room, np.inf)
    per_joint = room.reshape(2, 6, 2).min(axis=(0, 2))
    return np.minimum(1.0, tau * per_joint)


def ic_step(
    ref: ReferenceState,
    c_target: np.ndarray,
    weights: np.ndarray,
    p_min: np.ndarray,
    p_max: np.ndarray,
    cfg: IcConfig,
    use_kernel: bool = True,
) -> IcResult:
    """One step of the leading pressures ``ref.u`` toward the compliance ``c_target`` (6,) with
    ``weights`` (6,), inside [p_min, p_max] (24,) Pa in muscle order; the rest (compliance vector, its
    Jacobian, trailing map and offset, volumes) is read from ``ref``. The compiled kernel where numba
    is, else (or with ``use_kernel`` False: the reference the kernel is tested against) the numpy body
    below."""
    k = compiled.kernels() if use_kernel else None
    u, c_vec, J_c, T_pairs = ref.u, ref.c_vec, ref.J_c, ref.T_pairs
    t_offset, volumes = ref.t_offset, ref.volumes
    if (k is not None and u.shape == t_offset.shape == (12,) and c_vec.shape == c_target.shape
            == weights.shape == (6,) and J_c.shape == (6, 12) and T_pairs.shape == (12, 12)
            and volumes.shape == p_min.shape == p_max.shape == (24,)):
        du, e, gE, ok = k.ic_step(
            u, c_vec, c_target, weights, J_c, T_pairs, t_offset, volumes, p_min, p_max, float(cfg.damping),
            float(cfg.barrier_weight), float(cfg.energy_gain), float(cfg.max_step),
            float(cfg.boundary_fraction), float(cfg.margin),
        )
        if ok:
            return IcResult(du=du, error=e, energy_grad=gE)
    inset = cfg.margin * (p_max - p_min)
    lo = p_min + inset
    span = (p_max - inset) - lo
    lo_u, lo_t = lo[0::2], lo[1::2]
    s_u, s_t = span[0::2], span[1::2]
    scale_c = max(float(np.max(np.abs(c_target * weights))), 1e-12)
    wc = weights / scale_c
    e = wc * (c_target - c_vec)
    Jh = (wc[:, None] * J_c) * s_u  # Ĵ = W J_c S_u (6, 12)
    Th = (T_pairs * s_u) / s_t[:, None]  # trailing map in normalised units

    x = np.concatenate(((u - lo_u) / s_u, (T_pairs @ u + t_offset - lo_t) / s_t))  # [ũ, t̃]
    g, h = _barrier(x)
    gB = g[:12] + Th.T @ g[12:]
    mu = cfg.barrier_weight
    A = Jh.T @ Jh + mu * ((Th.T * h[12:]) @ Th)
    A[np.diag_indices(12)] += mu * h[:12] + cfg.damping**2
    d = np.linalg.solve(A, Jh.T @ e - mu * gB)

    # Null-space secondary: descend stored energy, stay off the bounds.
    gE = volumes[0::2] + T_pairs.T @ volumes[1::2]  # dE/du, J/Pa
    gEh = gE * s_u
    z = -mu * gB - cfg.energy_gain * gEh / max(float(np.linalg.norm(gEh)), 1e-300)
    G = Jh @ Jh.T
    G[np.diag_indices(6)] += 1e-9 + 1e-3 * cfg.damping**2
    d += z - Jh.T @ np.linalg.solve(G, Jh @ z)

    peak = float(np.max(np.abs(d)))
    if peak > cfg.max_step:
        d *= cfg.max_step / peak
    alpha = _max_feasible(x, np.concatenate((d, Th @ d)), cfg.boundary_fraction)
    return IcResult(du=np.repeat(alpha, 2) * d * s_u, error=e, energy_grad=gE)


@dataclass(frozen=True)
class IcStep:
    """The controller's default ``ComplianceUpdate``: one iterative IC step per cycle from the reference
    state (the paper's Algorithm 1, line 6), always an update."""

    cfg: IcConfig

    def __call__(self, ref: ReferenceState, C_d: np.ndarray, weights: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray) -> np.ndarray:
        return ref.u + ic_step(ref, vec(C_d), weights, lo, hi, self.cfg).du
