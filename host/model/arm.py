"""ArmModel: the one object the host, the plant and the tools call for kinematics, statics and compliance.

Constants (screw axes, masses, pulley radii, McKibben parameters) are laid out at load time so a call
costs a handful of small vectorised numpy operations; the host evaluates K_q, C_x and J_c every cycle.
Units: SI inside (rad, m, Pa, N, J). Pressures are gauge. Index conventions: docs/CONVENTIONS.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host.model import actuation
from host.model.actuation import Actuation, ActuatorTerms
from host.model.fused import BLOCK_FLAT, FusedModel
from host.model.gravity import Gravity
from host.model.kinematics import Chain, Pose, tip_jacobian
from host.model.mckibben import tension
from host.model.model_errors import EquilibriumError, ModelInputError
from host.model.morphology import N_AXES, N_MUSCLES, N_UJOINTS, Morphology
from host.model.morphology_file import load_morphology

LEADING_MUSCLES = (4 * np.arange(N_UJOINTS)[:, None] + 2 * np.arange(2)[None, :]).reshape(-1)  # (12,)
TRAILING_MUSCLES = LEADING_MUSCLES + 1
_BLOCK_FLAT = BLOCK_FLAT  # flat indices of the six 2x2 diagonal blocks of a 12x12 matrix, (j, row, col)


@dataclass(frozen=True, slots=True)
class JointFrames:
    """Where each revolute axis is in the world at some q (what the plant's MJCF needs)."""

    origin: np.ndarray  # (12, 3) U-joint centre the axis passes through
    axis: np.ndarray  # (12, 3) unit axis direction


@dataclass(frozen=True, slots=True)
class ModelState:
    """Everything the compliance controller needs at one (q, p), computed together from one FK pass."""

    q: np.ndarray  # (12,) rad
    p: np.ndarray  # (24,) Pa
    gravity: bool  # whether K_q includes the gravity Hessian
    tip: np.ndarray  # (3,) m
    J: np.ndarray  # (3, 12) tip Jacobian
    K_q: np.ndarray  # (12, 12) N m/rad
    C_q: np.ndarray  # (12, 12)
    C_x: np.ndarray  # (3, 3) m/N
    vec_C_x: np.ndarray  # noqa: N815 - (6,) [C00, C11, C22, C10, C20, C21]
    J_c: np.ndarray  # (6, 12) d vec(C_x) / d u, m/N per Pa
    G_tilde: np.ndarray  # (6, 3, 2)
    principal_compliance: np.ndarray  # (3,) ascending, m/N
    principal_directions: np.ndarray  # (3, 3) columns match principal_compliance
    isotropy: float  # smallest / largest principal compliance
    energy_J: float  # noqa: N815 - system energy sum p V
    joint_energy_J: np.ndarray  # noqa: N815 - (12,) p+ V+ + p- V- per antagonistic pair


class ArmModel:
    """The arm model of one morphology. Build with :func:`load_arm`."""

    def __init__(self, morph: Morphology) -> None:
        self.morph = morph
        self.chain = Chain(morph)
        self.act = Actuation(morph)
        self.grav = Gravity(morph)
        self.fused = FusedModel(self.chain, self.act.routing, self.act.B, self.act.N, self.grav)
        self.q_min = morph.q_min
        self.q_max = morph.q_max
        self.p_min = morph.p_min_pa
        self.p_max = morph.p_max_pa
        self.p_mid = 0.5 * (self.p_min + self.p_max)

    def __repr__(self) -> str:
        m = self.morph
        return f"ArmModel({m.name!r}, {m.total_length_m:.3f} m, {m.total_mass_kg:.2f} kg)"

    # --------------------------------------------------------------------------------- input checks
    @staticmethod
    def _vector(x: object, n: int, what: str) -> np.ndarray:
        a = np.asarray(x, dtype=float)
        if a.shape != (n,):
            raise ModelInputError(f"{what}: expected {n} values, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ModelInputError(f"{what}: expected finite values, got {a.tolist()}")
        return a

    def check_q(self, q: object) -> np.ndarray:
        """q as a (12,) array, raising ModelInputError naming the first axis outside the joint limits."""
        a = self._vector(q, N_AXES, "q")
        bad = np.flatnonzero((a < self.q_min - 1e-12) | (a > self.q_max + 1e-12))
        if bad.size:
            i = int(bad[0])
            raise ModelInputError(f"q[{i}] = {a[i]:.6g} rad: expected within the joint limits "
                                  f"[{self.q_min[i]:.6g}, {self.q_max[i]:.6g}] of {self.morph.source}")
        return a

    def check_p(self, p: object) -> np.ndarray:
        """p as a (24,) array in Pa, raising ModelInputError naming the first muscle outside its limits."""
        a = self._vector(p, N_MUSCLES, "p")
        bad = np.flatnonzero((a < self.p_min - 1e-9) | (a > self.p_max + 1e-9))
        if bad.size:
            i = int(bad[0])
            lo, hi = self.p_min[i] / 1e3, self.p_max[i] / 1e3
            raise ModelInputError(f"p[{i}] = {a[i] / 1e3:.6g} kPa: expected within the pressure limits "
                                  f"[{lo:.6g}, {hi:.6g}] kPa of {self.morph.source}")
        return a

    # ----------------------------------------------------------------------------------- kinematics
    def pose(self, q: np.ndarray) -> Pose:
        return self.chain.pose(np.asarray(q, dtype=float))

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(link frames (7, 4, 4), tip position (3,)) in the world frame."""
        pose = self.pose(q)
        return pose.link_frames, pose.tip

    def tip_position(self, q: np.ndarray) -> np.ndarray:
        return self.pose(q).tip

    def joint_frames(self, q: np.ndarray | None = None) -> JointFrames:
        pose = self.pose(np.zeros(N_AXES) if q is None else q)
        return JointFrames(pose.pivot, pose.axis)

    def tip_jacobian(self, q: np.ndarray) -> np.ndarray:
        """d tip / d q, (3, 12)."""
        return tip_jacobian(self.pose(q))

    # ------------------------------------------------------------------------------------- muscles
    def muscle_lengths(self, q: np.ndarray) -> np.ndarray:
        """(24,) m."""
        return self.act.routing.lengths(np.asarray(q, dtype=float)).reshape(-1)

    def muscle_length_jacobian(self, q: np.ndarray) -> np.ndarray:
        """dL/dq (24, 12); row i is non-zero only in the two columns of muscle i's own U-joint."""
        _, dL, _ = self.act.routing.derivatives(np.asarray(q, dtype=float))
        out = np.zeros((N_UJOINTS, 4, N_UJOINTS, 2))
        j = np.arange(N_UJOINTS)
        out[j, :, j, :] = dL
        return out.reshape(N_MUSCLES, N_AXES)

    def muscle_volumes(self, q: np.ndarray) -> np.ndarray:
        """(24,) m^3."""
        return self.act.volumes(np.asarray(q, dtype=float)).reshape(-1)

    def muscle_tensions(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(24,) N, clipped at 0 (a braid never pushes)."""
        L = self.act.routing.lengths(np.asarray(q, dtype=float))
        pj = np.asarray(p, dtype=float).reshape(N_UJOINTS, 4)
        return tension(L, pj, self.act.B, self.act.N).reshape(-1)

    def actuator_terms(self, q: np.ndarray) -> ActuatorTerms:
        return self.act.terms(np.asarray(q, dtype=float))

    # ------------------------------------------------------------------------------------- statics
    def actuator_torque(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """tau_act = -dU_act/dq (12,) N m."""
        return actuation.torque(self.actuator_terms(q), np.asarray(p, dtype=float))

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """tau_g = -dU_g/dq (12,) N m."""
        return self.grav.torque(self.pose(q))

    def external_torque(self, q: np.ndarray, tip_force: np.ndarray) -> np.ndarray:
        """J^T f: joint torques of a force applied at the tip (N, world frame)."""
        return self.tip_jacobian(q).T @ np.asarray(tip_force, dtype=float)

    def torque_residual(self, q: np.ndarray, p: np.ndarray, gravity: bool = True,
                        tip_force: np.ndarray | None = None) -> np.ndarray:
        """Net joint torque (12,); zero at a static equilibrium."""
        pose = self.pose(q)
        tau = actuation.torque(self.actuator_terms(q), np.asarray(p, dtype=float))
        if gravity:
            tau = tau + self.grav.torque(pose)
        if tip_force is not None:
            tau = tau + tip_jacobian(pose).T @ np.asarray(tip_force, dtype=float)
        return tau

    def trailing_map(self, q: np.ndarray, gravity: bool = True,
                     tip_force: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(T (6, 2, 2), t (6, 2)): trailing_j = T_j u_j + t_j holds the torque balance at q."""
        q = np.asarray(q, dtype=float)
        terms = self.actuator_terms(q)
        T, Ainv = actuation.trailing_map(terms)
        other = np.zeros(N_AXES)
        if gravity or tip_force is not None:
            pose = self.pose(q)
            if gravity:
                other += self.grav.torque(pose)
            if tip_force is not None:
                other += tip_jacobian(pose).T @ np.asarray(tip_force, dtype=float)
        t = -np.einsum("jab,jb->ja", Ainv, other.reshape(N_UJOINTS, 2))
        return T, t

    def trailing_pressures(self, q: np.ndarray, u: np.ndarray, gravity: bool = True,
                           tip_force: np.ndarray | None = None) -> np.ndarray:
        """Full pressures (24,) Pa from 12 leading pressures u (Pa) so that q is a static equilibrium.

        The result may fall outside the pressure limits (the caller decides what infeasible means).
        """
        u = self._vector(u, N_AXES, "u")
        T, t = self.trailing_map(q, gravity, tip_force)
        trail = np.einsum("jab,jb->ja", T, u.reshape(N_UJOINTS, 2)) + t
        return self.assemble_pressures(u, trail.reshape(-1))

    @staticmethod
    def assemble_pressures(u: np.ndarray, trailing: np.ndarray) -> np.ndarray:
        p = np.empty(N_MUSCLES)
        p[LEADING_MUSCLES] = u
        p[TRAILING_MUSCLES] = trailing
        return p

    @staticmethod
    def leading(p: np.ndarray) -> np.ndarray:
        """The 12 leading pressures (muscles 4j + 2a) of a 24-pressure vector."""
        return np.asarray(p, dtype=float)[LEADING_MUSCLES]

    # ------------------------------------------------------------------------------------ energies
    def system_energy(self, q: np.ndarray, p: np.ndarray) -> float:
        """sum p_i V_i in J: the paper's 'system energy'."""
        return float(np.asarray(p, dtype=float) @ self.muscle_volumes(q))

    def joint_energy(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(12,) J: p+ V+ + p- V- of each antagonistic pair, axis index 2j + a (the energy loop's signal)."""
        pv = (np.asarray(p, dtype=float) * self.muscle_volumes(q)).reshape(N_AXES, 2)
        return pv.sum(axis=1)

    def potential_energy(self, q: np.ndarray, p: np.ndarray, gravity: bool = True) -> float:
        """U = -sum p V + U_g: the function whose gradient is -tau and whose Hessian is K_q."""
        u = -self.system_energy(q, p)
        return u + self.grav.energy(self.pose(q)) if gravity else u

    # ----------------------------------------------------------------------------------- stiffness
    def stiffness_maps(self, q: np.ndarray) -> np.ndarray:
        """G_j(q) (6, 3, 4): [k_j1, k_j2, k_jc] = G_j p_j."""
        return self.actuator_terms(q).G

    def actuator_stiffness_blocks(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The six 2x2 blocks K_U,j (6, 2, 2)."""
        return actuation.stiffness_blocks(self.actuator_terms(q), np.asarray(p, dtype=float))

    @staticmethod
    def block_diagonal(blocks: np.ndarray) -> np.ndarray:
        K = np.zeros((N_UJOINTS, 2, N_UJOINTS, 2))
        j = np.arange(N_UJOINTS)
        K[j, :, j, :] = blocks
        return K.reshape(N_AXES, N_AXES)

    def gravity_stiffness(self, q: np.ndarray) -> np.ndarray:
        """K_g = d^2 U_g / dq^2 (12, 12)."""
        return self.grav.hessian(self.pose(q))

    def stiffness(self, q: np.ndarray, p: np.ndarray, gravity: bool = True) -> np.ndarray:
        """K_q (12, 12) N m/rad; gravity=False gives the paper's actuator-only, block-diagonal form."""
        K = self.block_diagonal(self.actuator_stiffness_blocks(q, p))
        return K + self.gravity_stiffness(q) if gravity else K

    # ---------------------------------------------------------------------------------- compliance
    def evaluate(self, q: np.ndarray, p: np.ndarray, gravity: bool = True) -> ModelState:
        """Tip, J, K_q, C_q, C_x, J_c, principal compliances and energies at (q, p), one fused pass
        (host/model/fused.py; tests/model/test_fused.py checks it against the term-by-term functions)."""
        q = np.asarray(q, dtype=float)
        p = np.asarray(p, dtype=float)
        return ModelState(q, *self._with_gravity(self.fused.state_terms(q, p, None, gravity), gravity))

    def evaluate_leading(self, q: np.ndarray, u: np.ndarray, gravity: bool = True) -> ModelState:
        """:meth:`evaluate` at the pressures that hold q with leading pressures u (trailing solved)."""
        q = np.asarray(q, dtype=float)
        u = np.asarray(u, dtype=float)
        return ModelState(q, *self._with_gravity(self.fused.state_terms(q, None, u, gravity), gravity))

    @staticmethod
    def _with_gravity(terms: tuple, gravity: bool) -> tuple:
        return (terms[0], gravity, *terms[1:])

    def task_compliance(self, q: np.ndarray, p: np.ndarray, gravity: bool = True,
                        pose: Pose | None = None) -> np.ndarray:
        """C_x (3, 3) m/N at (q, p), one fused pass (``pose`` is accepted for callers that have one and
        ignored: the fused pass recomputes the chain for less than reading it would cost)."""
        return self.fused.tip_and_compliance(np.asarray(q, dtype=float), np.asarray(p, dtype=float),
                                             gravity)[1]

    def tip_and_compliance(self, q: np.ndarray, p: np.ndarray | None,
                           gravity: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """(tip (3,), C_x (3, 3)) at (q, p) from one pass; C_x is None when p is None (tip only)."""
        return self.fused.tip_and_compliance(np.asarray(q, dtype=float),
                                             None if p is None else np.asarray(p, dtype=float), gravity)

    def compliance_jacobian(self, q: np.ndarray, u: np.ndarray, gravity: bool = True) -> np.ndarray:
        """J_c (6, 12) at (q, u): d vec(C_x) / d u with the trailing pressures following the balance."""
        return self.evaluate_leading(q, u, gravity).J_c

    # ---------------------------------------------------------------------------------- equilibria
    def default_state(self, gravity: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The documented reference state: q = 0, every leading pressure at mid range (200 kPa for
        0..400 kPa), trailing pressures from the torque balance (with gravity by default, as the plant
        has gravity). For the straight baseline gravity exerts no torque at q = 0, so all 24 are mid."""
        q = np.zeros(N_AXES)
        return q, self.trailing_pressures(q, self.p_mid[LEADING_MUSCLES], gravity)

    def equilibrium_q(self, p: np.ndarray, q0: np.ndarray | None = None, gravity: bool = True,
                      tip_force: np.ndarray | None = None, tol: float = 1e-10,
                      max_iter: int = 100) -> np.ndarray:
        """The posture q where the arm comes to rest at pressures p (Pa): Newton on the potential energy.

        Stops when the net joint torque is below ``tol`` (N m); raises EquilibriumError otherwise.
        The energy Hessian is K_q (plus the small tip-force curvature, dropped), so convergence is
        quadratic near a stable rest posture.
        """
        p = self._vector(p, N_MUSCLES, "p")
        q = np.zeros(N_AXES) if q0 is None else self._vector(q0, N_AXES, "q0").copy()
        f = None if tip_force is None else self._vector(tip_force, 3, "tip_force")

        def energy(x: np.ndarray) -> float:
            e = self.potential_energy(x, p, gravity)
            return e - float(f @ self.tip_position(x)) if f is not None else e

        e = energy(q)
        for _ in range(max_iter):
            r = self.torque_residual(q, p, gravity, f)
            if np.max(np.abs(r)) < tol:
                return q
            K = self.stiffness(q, p, gravity)
            w_min = np.linalg.eigvalsh(K)[0]
            if w_min <= 1e-9:  # not convex here: shift to a descent direction
                K = K + (1e-6 - w_min + 1e-3 * abs(w_min)) * np.eye(N_AXES)
            step = np.linalg.solve(K, r)  # grad U = -r
            alpha = 1.0
            while alpha > 1e-8:
                q_new = q + alpha * step
                e_new = energy(q_new)
                if e_new <= e + 1e-4 * alpha * float(-(r @ step)) or np.max(np.abs(alpha * step)) < 1e-12:
                    break
                alpha *= 0.5
            q, e = q_new, e_new
        r = self.torque_residual(q, p, gravity, f)
        if np.max(np.abs(r)) < max(tol, 1e-8):
            return q
        raise EquilibriumError(f"{self.morph.name}: static equilibrium did not converge in {max_iter} "
                               f"iterations (max torque residual {np.max(np.abs(r)):.3g} N m)")


def load_arm(name_or_path: str | Path) -> ArmModel:
    """``load_arm("baseline")``, ``load_arm("s_curve")`` or ``load_arm(path)``; ConfigError on a bad file."""
    return ArmModel(load_morphology(name_or_path))
