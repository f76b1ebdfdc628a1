"""The controller core: one call per cycle, measured (q, p) in, 24 bounded pressure targets out.

Bus-free and clock-free on purpose: the deployable host, the lock-step tests and the benchmarks
(static IC, figure-8) all drive this same object, so what is tested is what runs on the arm.

Per cycle (the paper's Algorithm 1):
 1. reference state: q_d (IK integrator), u_d (IC integrator, 12 leading pressures), trailing pressures
    from the model's torque balance at q_d -> p_d; one model evaluation at (q_d, p_d) gives x, J, C_x, J_c;
 2. one IK step toward x_d(t) (DLS, joint-limit barrier, posture relief weighted by joint energy);
 3. one IC step toward C_x,d(t) (bounded DLS + null-space energy descent) -> u_d;
 4. desired joint energies E_d = p_d+ V+ + p_d- V- at q_d; feedforward = p_d (equilibrium pressures);
 5. dual-loop PID per pair on the measured q and p; start-up ramp, slew limit and pressure bounds.

Why the IK and IC iterate on the reference state rather than on the measurement (mode "umarm", the
default): the measured state lags the commands by the pneumatic dynamics, so stepping from it would
re-apply the same correction every cycle (integrator windup through the plant). The measurement closes
the loop in the PIDs, where the integral terms remove the model mismatch. Mode "paper" is Algorithm 1 as
the paper prints it, kept so the difference can be measured rather than argued: every cycle the model is
evaluated at the measured q and the measured leading pressures (trailing from the model's torque
balance: the IC's decision variables are the 12 leading pressures), and the IK and IC take one step from
there; no feedforward and the actuator-only K_q (``config.paper_mode``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.controller import compiled
from host.controller.config import ComplianceUpdate, ControllerConfig
from host.controller.dual_loop import DualLoop
from host.controller.ic import IcStep, ic_step
from host.controller.ik import ik_step
from host.controller.reference_model import ReferenceState, evaluate_reference
from host.model.arm import LEADING_MUSCLES, ArmModel
from host.tasks.compliance import vec
from host.tasks.spec import Task
from host.tasks.trajectory import min_jerk_scalar
from umarm_errors import UmarmError

SINGULAR_SEED_RAD = 2e-3


class ControllerFaultError(UmarmError):
    """The controller produced or received something it must not act on (NaN, inf); triggers a safe stop."""


@dataclass(frozen=True)
class Measurement:
    q: np.ndarray  # (12,) rad, from the pose stream
    p: np.ndarray  # (24,) Pa gauge, from the node status frames


@dataclass
class StepOutput:
    """Targets plus everything the logs and the benchmarks want from one cycle."""

    p_cmd: np.ndarray  # (24,) Pa, bounded
    t: float
    q_d: np.ndarray
    p_d: np.ndarray  # reference (equilibrium) pressures at q_d
    x_d: np.ndarray  # task target tip (3,)
    x_ref: np.ndarray  # tip at q_d
    x: np.ndarray | None  # measured tip (3,), filled by diagnose()
    C_d: np.ndarray  # (3, 3)
    C_ref: np.ndarray  # model C_x at the reference state
    C_meas: np.ndarray | None  # model C_x at the measured (q, p), filled by diagnose() every n cycles
    weights: np.ndarray  # (6,)
    profile: str
    e_d: np.ndarray  # desired joint energies (12,)
    e_meas: np.ndarray  # measured joint energies (12,)
    energy_j: float  # measured system energy Σ p V
    ramp: float  # start-up blend 0..1


def compliance_error(C: np.ndarray, C_d: np.ndarray, weights: np.ndarray) -> float:
    """Weighted relative error |W vec(C − C_d)| / |W vec(C_d)|, the figure reported in summaries."""
    d = weights * (vec(C) - vec(C_d))
    n = float(np.linalg.norm(weights * vec(C_d)))
    return float(np.linalg.norm(d)) / n if n > 0 else 0.0


class Controller:
    def __init__(self, arm: ArmModel, task: Task, cfg: ControllerConfig, rate_hz: float) -> None:
        self.arm = arm
        self.task = task
        self.cfg = cfg
        self.dt = 1.0 / rate_hz
        self.p_lo = np.maximum(arm.p_min, cfg.p_min_kpa * 1e3)
        self.p_hi = np.minimum(arm.p_max, cfg.p_max_kpa * 1e3)
        if np.any(self.p_hi <= self.p_lo):
            raise UmarmError(
                f"controller pressure limits [{cfg.p_min_kpa:g}, {cfg.p_max_kpa:g}] kPa do not overlap the "
                f"arm's limits of {arm.morph.source}"
            )
        self.slew_step = cfg.slew_kpa_per_s * 1e3 * self.dt
        self.p_safe = np.clip(np.full(24, cfg.safe_kpa * 1e3), self.p_lo, self.p_hi)
        self.loops = DualLoop(cfg.loops, 12, self.p_lo, self.p_hi)
        self.q_neutral = np.clip(np.asarray(cfg.ik.q_neutral, float), arm.q_min, arm.q_max)
        self.p_mid = 0.5 * (self.p_lo + self.p_hi)
        self.ref = evaluate_reference(arm, np.zeros(12), self.p_mid[LEADING_MUSCLES], cfg.gravity)
        self.origin = np.zeros(3)
        self.p_start = np.zeros(24)
        self.p_prev = np.zeros(24)
        self.posture_weight = np.zeros(12)
        self.cycle = 0
        self.compliance_updates = 0  # cycles that changed the leading pressures (IC step or strategy)
        self.compliance: ComplianceUpdate = cfg.compliance_update or IcStep(cfg.ic)
        self.started = False
        self._warm_up()

    def _warm_up(self) -> None:
        """Run each compiled kernel once, with arrays of the kinds a cycle passes (host.controller.kernels,
        host.model.kernels): on a cold numba cache they compile here, at start-up (seconds), instead of
        in the first control cycle. A warm cache makes this a few hundred microseconds; without numba
        it is skipped."""
        if compiled.kernels() is None:
            return
        arm, cfg, ref = self.arm, self.cfg, self.ref
        ik_step(ref, ref.tip.copy(), arm.q_min, arm.q_max, cfg.ik, self.q_neutral,
                self.posture_weight * cfg.posture_energy_gain)
        ic_step(ref, ref.c_vec.copy(), np.ones(6), self.p_lo, self.p_hi, cfg.ic)
        loops = DualLoop(cfg.loops, 12, self.p_lo, self.p_hi)  # a throwaway: the real one keeps its state
        e = ref.joint_energy
        ff = np.stack((e, e), axis=1)  # step passes the feedforward as column views (strided arrays):
        for integrate in (True, False):  # another numba signature than contiguous ones; the second call
            loops.step(ref.q, ref.q.copy(), e, e.copy(), np.ones(12), ff[:, 0], ff[:, 1], self.dt,
                       integrate=integrate)  # has a previous measurement
        arm.fused.volumes(ref.q.copy())
        arm.tip_and_compliance(ref.q.copy(), ref.p.copy(), cfg.gravity)
        arm.tip_and_compliance(ref.q.copy(), None, cfg.gravity)

    # ---------------------------------------------------------------------------------------------
    def reset(self, meas: Measurement) -> None:
        """Anchor the task at the measured state: the tip where the arm is, pressures where they are."""
        self._check(meas)
        margin = self.cfg.ik.limit_margin_rad
        q_d = np.clip(meas.q, self.arm.q_min + margin, self.arm.q_max - margin)
        if np.max(np.abs(q_d)) < SINGULAR_SEED_RAD:
            # Hanging straight is the fully stretched, singular chain: no joint moves the tip up to
            # first order, so a DLS step toward any lifted target is zero. A tiny S-bend (alternating
            # axis-0 angles, tip stays on the axis) gives the IK a gradient to follow.
            q_d = q_d + SINGULAR_SEED_RAD * np.where(
                np.arange(12) % 2 == 0, (-1.0) ** (np.arange(12) // 2), 0.0
            )
        self.ref = evaluate_reference(self.arm, q_d, self._leading_in_band(meas.p), self.cfg.gravity)
        self.origin = self.arm.tip_position(meas.q)
        self.p_start = np.clip(meas.p, self.p_lo, self.p_hi)
        self.p_prev = self.p_start.copy()
        self.loops.reset()
        self.posture_weight = np.zeros(12)
        self.cycle = 0
        self.started = True

    def _leading_in_band(self, p: np.ndarray) -> np.ndarray:
        """Leading pressures kept 5 % of the range inside the limits: a vented muscle (the start, a
        stop) has no stiffness, and the model's K_q at zero pressure is singular."""
        span = self.p_hi - self.p_lo
        lo = (self.p_lo + 0.05 * span)[LEADING_MUSCLES]
        hi = (self.p_hi - 0.05 * span)[LEADING_MUSCLES]
        return np.minimum(np.maximum(p[LEADING_MUSCLES], lo), hi)

    def _measured_state(self, meas: Measurement) -> ReferenceState:
        """The model at the measured q (inside the IK's limit margin) and measured leading pressures
        (inside the band of ``_leading_in_band``), as Algorithm 1 reads them each cycle."""
        margin = self.cfg.ik.limit_margin_rad
        q = np.minimum(np.maximum(meas.q, self.arm.q_min + margin), self.arm.q_max - margin)
        return evaluate_reference(self.arm, q, self._leading_in_band(meas.p), self.cfg.gravity)

    @staticmethod
    def _check(meas: Measurement) -> None:
        if meas.q.shape != (12,) or meas.p.shape != (24,):
            raise ControllerFaultError(
                f"measurement shapes q {meas.q.shape}, p {meas.p.shape}; expected (12,), (24,)"
            )
        if not (np.all(np.isfinite(meas.q)) and np.all(np.isfinite(meas.p))):
            raise ControllerFaultError("non-finite measurement (NaN/inf in q or p)")

    # ---------------------------------------------------------------------------------------------
    def step(self, meas: Measurement, t: float) -> StepOutput:
        if not self.started:
            self.reset(meas)
        self._check(meas)
        arm, cfg = self.arm, self.cfg
        # the state the IK and IC step from: the reference left by the previous cycle (or reset), or in
        # the paper's mode the model at the measured state
        ref = self._measured_state(meas) if cfg.mode == "paper" else self.ref

        # IK and IC steps on the reference state
        x_d = self.task.x_d(t, self.origin)
        ik = ik_step(ref, x_d, arm.q_min, arm.q_max, cfg.ik, self.q_neutral,
                     self.posture_weight * cfg.posture_energy_gain)
        C_d, w, profile = self.task.c_d(t)
        u_new = self.compliance(ref, C_d, w, self.p_lo, self.p_hi)  # IcStep, or an experiment's strategy
        u_next = ref.u if u_new is None else np.asarray(u_new, float)
        self.compliance_updates += u_new is not None
        ref = evaluate_reference(arm, ref.q + ik.dq, u_next, cfg.gravity)
        self.ref = ref

        # desired joint energies and feedforward at the new reference
        p_lo, p_hi = self.p_lo, self.p_hi
        p_d = np.minimum(np.maximum(ref.p, p_lo), p_hi)
        e_d = (p_d * ref.volumes).reshape(12, 2).sum(axis=1)
        self.posture_weight = np.minimum(np.maximum(e_d / max(float(e_d.mean()), 1e-12) - 1.0, 0.0), 5.0)

        # dual loop on the measurement
        V = arm.fused.volumes(meas.q)  # ArmModel.muscle_volumes, compiled where numba is
        pv = (meas.p * V).reshape(12, 2)
        e_meas = pv.sum(axis=1)
        v_pair = V.reshape(12, 2).sum(axis=1)
        ff = (p_d if cfg.feedforward else self.p_mid).reshape(12, 2)
        ramp = min_jerk_scalar(t / cfg.ramp_s) if cfg.ramp_s > 0 else 1.0
        cmd = self.loops.step(
            ref.q, meas.q, e_d, e_meas, v_pair, ff[:, 0], ff[:, 1], self.dt, integrate=ramp >= 1.0
        )
        p = np.stack((cmd.p_plus, cmd.p_minus), axis=1).reshape(24)  # muscle 2r leading, 2r+1 trailing

        if ramp < 1.0:
            p = self.p_start + ramp * (p - self.p_start)
        p = np.minimum(np.maximum(p, self.p_prev - self.slew_step), self.p_prev + self.slew_step)
        p = np.minimum(np.maximum(p, p_lo), p_hi)
        if not (np.isfinite(p.sum()) and np.isfinite(ref.p.sum()) and np.isfinite(ref.C_x.sum())):
            raise ControllerFaultError(f"non-finite controller state at t = {t:.3f} s (cycle {self.cycle})")
        self.p_prev = p
        self.cycle += 1
        return StepOutput(
            p_cmd=p,
            t=t,
            q_d=ref.q,
            p_d=p_d,
            x_d=x_d,
            x_ref=ref.tip,
            x=None,
            C_d=C_d,
            C_ref=ref.C_x,
            C_meas=None,
            weights=w,
            profile=profile,
            e_d=e_d,
            e_meas=e_meas,
            energy_j=float(e_meas.sum()),
            ramp=ramp,
        )

    def diagnose(self, out: StepOutput, meas: Measurement) -> StepOutput:
        """Fill the measured-state figures (tip, and every n cycles C_x) after the targets went out:
        they are for logs and metrics, so they stay off the time-critical path."""
        arm = self.arm
        q = np.minimum(np.maximum(meas.q, arm.q_min), arm.q_max)
        every = self.cfg.measured_compliance_every
        p = None
        if every and (self.cycle - 1) % every == 0:
            p = np.minimum(np.maximum(meas.p, arm.p_min), arm.p_max)
        try:
            with np.errstate(invalid="ignore"):  # the compiled inverse's NaN, answered by the fallback
                out.x, C_meas = arm.tip_and_compliance(q, p, self.cfg.gravity)  # one pass for both
        except np.linalg.LinAlgError:
            # actuator-only K_q (the paper's mode) of a vented arm (the start, a stop) is singular: there
            # is no compliance to report this cycle, only the tip
            out.x, C_meas = arm.tip_position(q), None
        if C_meas is not None:
            out.C_meas = C_meas
        return out

    def step_and_diagnose(self, meas: Measurement, t: float) -> StepOutput:
        return self.diagnose(self.step(meas, t), meas)

    def commanded(self, p_cmd: np.ndarray) -> None:
        """The targets the host actually sent when it overrode this cycle's output (a lost pair held or
        vented, host.stop_sequence): the slew limit must continue from what the nodes were told."""
        self.p_prev = np.minimum(np.maximum(np.asarray(p_cmd, float), self.p_lo), self.p_hi)

    def safe_targets(self) -> np.ndarray:
        return self.p_safe.copy()
