"""One inverse-kinematics step per cycle: damped least squares on the tip position, joint-limit barrier,
null-space posture relief.

    dq = W⁻¹Jᵀ(J W⁻¹ Jᵀ + λ²I)⁻¹ (k e)  +  N z,      N = I − J⁺J
    z  = −k_B ∇B_q(q) − k_P w ⊙ (q − q_n)

W is a joint-limit weighting (weighted least norm: a joint near its limit gets expensive to move, so the
primary task uses the others first); B_q is a log barrier on the joint range, its gradient repels the
joints from the limits through the null space without disturbing the tip. ``w`` is the per-pair
joint-energy posture signal from the inverse-compliance step: joints that need high co-contraction energy
are relaxed toward the neutral posture q_n, which has the larger feasible stiffness range.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from host.controller import compiled


class TipState(Protocol):
    """What an IK step reads of a state: the joint angles q (12,), the tip position there (3,) and its
    Jacobian J (3, 12). A ``ReferenceState`` is one; ``JointTip`` makes one from a plain pose."""

    @property
    def q(self) -> np.ndarray: ...

    @property
    def tip(self) -> np.ndarray: ...

    @property
    def J(self) -> np.ndarray: ...


@dataclass(frozen=True)
class JointTip:
    q: np.ndarray
    tip: np.ndarray
    J: np.ndarray


@dataclass(frozen=True)
class IkConfig:
    gain: float = 0.6  # fraction of the tip error removed per step
    damping: float = 0.02  # λ, metres (DLS damping in task units)
    max_step_rad: float = 0.02  # per joint per cycle (≈ 3 rad/s at 150 Hz)
    limit_margin_rad: float = 0.02  # q_d is kept this far inside the joint limits
    barrier_gain: float = 1e-4
    posture_gain: float = 0.01  # fraction of (q - q_n) relieved per step at unit posture weight
    q_neutral: tuple[float, ...] = (0.0,) * 12


@dataclass
class IkResult:
    dq: np.ndarray
    error: np.ndarray  # e = x_d − x before the step (3,)


def limit_barrier_grad(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """∇ of −Σ[ln(q − q_min) + ln(q_max − q)], scaled by the range² so it is O(1) at the centre quarter."""
    rng = q_max - q_min
    lo = np.maximum(q - q_min, 1e-6 * rng)
    hi = np.maximum(q_max - q, 1e-6 * rng)
    return (-1.0 / lo + 1.0 / hi) * (rng * rng) * 0.0625


def ik_step(
    state: TipState,
    x_d: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    cfg: IkConfig,
    q_neutral: np.ndarray,
    posture_weight: np.ndarray | None = None,
    use_kernel: bool = True,
) -> IkResult:
    """One step from ``state`` toward the tip target ``x_d`` (3,), inside [q_min, q_max]: the compiled
    kernel where numba is, else (or with ``use_kernel`` False: the reference the kernel is tested
    against) the numpy body below."""
    k = compiled.kernels() if use_kernel else None
    q, x, J = state.q, state.tip, state.J
    n = q.shape[0]
    if k is not None and q.ndim == 1 and J.shape == (3, n) and x.shape == x_d.shape == (3,):
        use_posture = posture_weight is not None and cfg.posture_gain > 0.0
        dq, e, ok = k.ik_step(
            q, x, J, x_d, q_min, q_max, float(cfg.gain), float(cfg.damping), float(cfg.max_step_rad),
            float(cfg.limit_margin_rad), float(cfg.barrier_gain), float(cfg.posture_gain), q_neutral,
            posture_weight if use_posture else q, use_posture,
        )
        if ok:
            return IkResult(dq=dq, error=e)
    e = x_d - x
    # Weighted least norm: weight grows like the barrier's second derivative near a limit.
    rng = q_max - q_min
    s = np.clip(np.minimum(q - q_min, q_max - q) / (0.25 * rng), 1e-3, 1.0)
    w_inv = s * s  # W⁻¹: 1 in the central half of the range, → 0 at a limit
    JW = J * w_inv  # J W⁻¹ (3, 12)
    A = JW @ J.T
    A[np.diag_indices(3)] += cfg.damping**2
    Jp = JW.T @ np.linalg.inv(A)  # weighted damped pseudo-inverse (12, 3)
    dq = Jp @ (cfg.gain * e)

    z = -cfg.barrier_gain * limit_barrier_grad(q, q_min, q_max)
    if posture_weight is not None and cfg.posture_gain > 0.0:
        z -= cfg.posture_gain * posture_weight * (q - q_neutral)
    dq += z - Jp @ (J @ z)  # N z

    peak = np.max(np.abs(dq))
    if peak > cfg.max_step_rad:
        dq *= cfg.max_step_rad / peak
    q_new = np.clip(q + dq, q_min + cfg.limit_margin_rad, q_max - cfg.limit_margin_rad)
    return IkResult(dq=q_new - q, error=e)
