"""The two static inverse-compliance pipelines of the paper's Table I, as thin adapters.

Iterative (the paper's method): each step is exactly one host-controller cycle without the PIDs:
``evaluate_reference`` at (q, u), one ``ik_step`` toward x*, one ``ic_step`` toward C_x* (bounded DLS
with log barrier + stored-energy null space). Nothing is re-implemented here; the benchmark only picks
static-setting gains (a full step per iteration instead of the real-time rate limits) and a stopping
rule.

Global baseline: weighted-least-norm IK from the initial pose (the same ``ik_step``, iterated to
convergence), then ``scipy.optimize.differential_evolution`` over the 12 leading pressures at the
reached posture, trailing pressures from the torque balance there, feasibility as a linear constraint
(the trailing map is affine in u). DE's effort is capped (``maxiter``, ``popsize``) so that 200
transitions finish in minutes; the caps are reported with the results.

Both are scored the same way (``score``): the final pressures paired with their gravity-equilibrium
configuration ``equilibrium_q``, compliance error ||vec(C_x - C_x*)|| / ||vec(C_x*)|| over the six
independent entries (off-diagonals counted once: the vector both solvers work on), tip error, Σ pV.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import LinearConstraint, differential_evolution

from experiments.batch_compliance import affine_compliance, relative_errors
from experiments.sampling import pressure_band
from host.controller import compliance_error
from host.controller.ic import IcConfig, ic_step
from host.controller.ik import IkConfig, JointTip, ik_step
from host.controller.reference_model import evaluate_reference
from host.model import ArmModel, vec_sym3
from host.model.kinematics import tip_jacobian
from host.model.model_errors import EquilibriumError

UNIT_WEIGHTS = np.ones(6)


@dataclass(frozen=True)
class SolverConfig:
    """Static-benchmark settings. The real-time defaults limit each cycle's step (slew at 150 Hz); a
    static solve takes larger steps (0.2 rad, 10 % of the pressure range) and stops when nothing moves any
    more: 0.5 %-pt of compliance error per step over a 2-step window costs ~0.2 %-pt of final error
    against 0.1 %-pt over 3 steps and saves ~5 of ~17 iterations (40 baseline transitions)."""

    ik: IkConfig = field(default_factory=lambda: IkConfig(
        gain=1.0, damping=0.01, max_step_rad=0.2, limit_margin_rad=0.02, barrier_gain=1e-4, posture_gain=0.0))
    ic: IcConfig = field(default_factory=lambda: IcConfig(
        damping=0.05, barrier_weight=1e-4, energy_gain=0.05, max_step=0.1, boundary_fraction=0.9, margin=0.1))
    max_steps: int = 250  # the paper's cap
    tol_x_m: float = 1e-4  # tip converged below this (0.1 mm)
    tol_c: float = 5e-3  # stop once the compliance error improves by less than this per step (0.5 %-pt)
    tol_e: float = 5e-3  # ... and the stored energy by less than this fraction per step
    stall_window: int = 2  # the two above are per-step rates averaged over this many steps
    backtrack_below_m: float = 1e-3  # step-halving safeguard active once the tip is this close
    min_alpha: float = 0.1  # ... down to this step fraction
    ik_max_steps: int = 250  # global baseline's IK
    de_maxiter: int = 60
    de_popsize: int = 8  # DE population = popsize x 12
    de_tol: float = 1e-3


@dataclass(frozen=True)
class Target:
    x: np.ndarray  # (3,) tip, m
    C: np.ndarray  # (3, 3) task compliance, m/N


@dataclass
class Solution:
    q: np.ndarray  # (12,) posture the solver ended at
    u: np.ndarray  # (12,) leading pressures, Pa
    solve_time_s: float
    steps: int  # IK + IC steps taken (iterative) or DE generations (global)
    trace: np.ndarray  # (n, 3) per step: tip error m, compliance error, energy J (iterative only)


@dataclass(frozen=True)
class Score:
    q: np.ndarray  # gravity-equilibrium configuration of p
    p: np.ndarray  # (24,) Pa
    compliance_error: float  # fraction
    position_error_m: float
    energy_J: float  # noqa: N815
    feasible: bool  # every pressure within the arm's limits
    stable: bool  # K_q (with gravity) positive definite there: the arm would stay


def iterative_solve(arm: ArmModel, q0: np.ndarray, u0: np.ndarray, target: Target,
                    cfg: SolverConfig) -> Solution:
    """Up to ``max_steps`` (IK step + IC step) from (q0, u0); the host controller's own steps.

    One addition for the static setting: once the tip has converged, a step that raises the
    compliance error (the linearisation overshoots where K_q is soft, e.g. the S-curve near its
    buckling mode) is retried from the same state at half length; a later good step doubles it back.
    Every trial is one model evaluation and counts as an iteration.
    """
    c_t = vec_sym3(target.C)
    q_n = np.zeros(12)
    q, u = np.array(q0, float), np.array(u0, float)
    trace: list[tuple[float, float, float]] = []
    t0 = time.perf_counter()
    w = cfg.stall_window
    alpha = 1.0
    base = None  # (state, IK step, IC step) of the last accepted iterate
    for n in range(cfg.max_steps + 1):  # evaluate after every step, the last one included
        ref = evaluate_reference(arm, q, u, True)
        e_x = float(np.linalg.norm(target.x - ref.tip))
        e_c = compliance_error(ref.C_x, target.C, UNIT_WEIGHTS)
        energy = float(ref.p @ ref.volumes)
        if (base is not None and n < cfg.max_steps and base[3] < cfg.backtrack_below_m
                and e_c > base[4] + cfg.tol_c and alpha > cfg.min_alpha):
            alpha *= 0.5  # reject: retry from the accepted state with a shorter step
            prev, ik, ic = base[:3]
            trace.append(trace[-1])
            q, u = prev.q + alpha * ik.dq, prev.u + alpha * ic.du
            continue
        trace.append((e_x, e_c, energy))
        inside = bool(np.all(ref.p >= arm.p_min) and np.all(ref.p <= arm.p_max))
        if e_x < cfg.tol_x_m and inside and n >= w:
            # stalled: over the last w steps the error and the energy moved less than the tolerances
            # (a window, not one step: the energy descent and the barrier can alternate by ~0.3 %)
            old_c, old_e = trace[n - w][1], trace[n - w][2]
            if old_c - e_c < w * cfg.tol_c and abs(old_e - energy) < w * cfg.tol_e * energy:
                break
        if n == cfg.max_steps:
            break
        ik = ik_step(ref, target.x, arm.q_min, arm.q_max, cfg.ik, q_n)
        ic = ic_step(ref, c_t, UNIT_WEIGHTS, arm.p_min, arm.p_max, cfg.ic)
        base = (ref, ik, ic, e_x, e_c)
        alpha = min(1.0, 2.0 * alpha) if n else 1.0
        q, u = ref.q + alpha * ik.dq, ref.u + alpha * ic.du
    elapsed = time.perf_counter() - t0
    return Solution(ref.q, ref.u, elapsed, len(trace) - 1, np.array(trace))


def ik_to(arm: ArmModel, q0: np.ndarray, x: np.ndarray, cfg: SolverConfig) -> np.ndarray:
    """Weighted-least-norm IK (``ik_step`` iterated) from q0 until the tip is within tol_x_m of x."""
    q = np.array(q0, float)
    q_n = np.zeros(12)
    for _ in range(cfg.ik_max_steps):
        pose = arm.chain.pose(q)
        if np.linalg.norm(x - pose.tip) < 0.1 * cfg.tol_x_m:
            break
        q = q + ik_step(JointTip(q, pose.tip, tip_jacobian(pose)), x, arm.q_min, arm.q_max, cfg.ik, q_n).dq
    return q


def de_leading_pressures(arm: ArmModel, q: np.ndarray, C_target: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                         cfg: SolverConfig, seed: int, weights: np.ndarray | None = None,
                         gravity: bool = True) -> tuple[np.ndarray, int]:
    """(u, generations): differential evolution over the 12 leading pressures at fixed posture q so that
    C_x matches C_target (weighted relative vec error). Every member keeps all 24 pressures in [lo, hi]
    (24,): leading pressures by the bounds, trailing ones by a linear constraint. Reusable by a dynamic
    global baseline (figure-8) that re-solves at each new posture."""
    aff = affine_compliance(arm, q, gravity)
    trailing = aff.dP[1::2]  # rows of the trailing muscles, (12, 12)
    feasible = LinearConstraint(trailing, lo[1::2] - aff.P0[1::2], hi[1::2] - aff.P0[1::2])

    def cost(U: np.ndarray) -> np.ndarray:  # U (12, S): scipy's vectorized layout
        return relative_errors(aff.compliance(U.T), C_target, weights)

    res = differential_evolution(
        cost, list(zip(lo[0::2], hi[0::2], strict=True)), constraints=feasible, vectorized=True,
        updating="deferred", maxiter=cfg.de_maxiter, popsize=cfg.de_popsize, tol=cfg.de_tol,
        polish=False, seed=seed,
    )
    return np.asarray(res.x, float), int(res.nit)


def global_solve(arm: ArmModel, q0: np.ndarray, target: Target, cfg: SolverConfig, seed: int) -> Solution:
    """IK to x*, then DE over the 12 leading pressures at the reached posture (feasible band enforced)."""
    t0 = time.perf_counter()
    q = ik_to(arm, q0, target.x, cfg)
    lo, hi = pressure_band(arm, cfg.ic.margin)  # the same feasible box the iterative solver keeps
    u, generations = de_leading_pressures(arm, q, target.C, lo, hi, cfg, seed)
    elapsed = time.perf_counter() - t0
    return Solution(q, u, elapsed, generations, np.zeros((0, 3)))


def score(arm: ArmModel, sol: Solution, target: Target) -> Score:
    """Pair the final pressures with their gravity-equilibrium configuration and measure the result."""
    p = arm.trailing_pressures(sol.q, sol.u, gravity=True)
    try:
        q = arm.equilibrium_q(p, q0=sol.q, gravity=True)
    except EquilibriumError:
        q = sol.q  # the trailing pressures balance gravity at sol.q by construction
    st = arm.evaluate(q, p, gravity=True)
    return Score(
        q=q,
        p=p,
        compliance_error=compliance_error(st.C_x, target.C, UNIT_WEIGHTS),
        position_error_m=float(np.linalg.norm(st.tip - target.x)),
        energy_J=st.energy_J,
        feasible=bool(np.all(p >= arm.p_min) and np.all(p <= arm.p_max)),
        stable=bool(np.linalg.eigvalsh(st.K_q)[0] > 0.0),
    )
