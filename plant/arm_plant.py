"""The MuJoCo pneumatic plant: 12 hinges, 24 chambers, McKibben torques, gravity, an external tip force.

One physics step (``step``):
  1. muscle torques tau = -(dL/dq)^T F(L(q), p) from the chambers' current pressures -> ``qfrc_applied``
     (see ``plant.muscle_drive`` for why generalized forces);
  2. the tip force, if any, as ``xfrc_applied`` on the tip link (force at the tip point: the torque about
     the link's CoM is added, because MuJoCo applies ``xfrc_applied`` at the CoM);
  3. ``mj_step`` (implicitfast by default: joint damping is integrated implicitly; the explicit muscle
     stiffness keeps omega dt <= 0.54 at 2 ms even with every muscle at 400 kPa);
  4. the chambers advance to the new volumes V(L(q)): from the valves' mass flow (``valves`` source) or
     held at their targets (``ideal`` source, chamber pressure = target, for validation).

  5. a divergence check: MuJoCo answers a non-finite or huge acceleration by logging "Nan, Inf or huge
     value in QACC" and silently *resetting* the state; the plant raises ``PlantDivergedError`` instead
     (also on a non-finite joint state or chamber pressure), so a run can never go on from nonsense.

Why the two sources: the ideal source isolates the mechanics (it is what the model assumes: pressures
fixed while the arm deflects); the valve source is what the node emulators drive, with the gas
compressing as a sealed muscle contracts and the regulators restoring the pressure.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from host.model import N_AXES, N_LINKS, N_MUSCLES, ArmModel, load_arm
from plant.chambers import ChamberBank, GasParams
from plant.mismatch import PlantMismatch, built_morphology, draw
from plant.mjcf import TIP_SITE, build_mjcf, link_name
from plant.muscle_drive import MuscleDrive
from umarm_errors import UmarmError

IDEAL = "ideal"
VALVES = "valves"
DEFAULT_TIMESTEP_S = 0.002
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


class PlantDivergedError(UmarmError):
    """The simulation left the physical range (non-finite state or MuJoCo's bad-acceleration reset)."""


class ArmPlant:
    """One simulated arm. Pressures are gauge Pa; forces in N in the world frame (z up)."""

    def __init__(self, arm: ArmModel | str | Path = "baseline", timestep_s: float = DEFAULT_TIMESTEP_S,
                 integrator: str = "implicitfast", gas: GasParams | None = None,
                 mismatch: PlantMismatch | None = None) -> None:
        if not 1e-4 <= timestep_s <= 5e-3:
            raise UmarmError(f"plant timestep_s = {timestep_s}: expected 1e-4 .. 5e-3 s")
        if integrator not in ("implicitfast", "implicit", "Euler", "RK4"):
            raise UmarmError(f"plant integrator = {integrator!r}: expected implicitfast, implicit, Euler "
                             "or RK4")
        # ``arm`` is the arm as designed (what the host's model and the node limits are built from);
        # with a mismatch the physics is the arm as built (``self.morph``, ``self.built``).
        self.arm = arm if isinstance(arm, ArmModel) else load_arm(arm)
        self.built = None if mismatch is None or mismatch.nominal else draw(mismatch)
        self.morph = self.arm.morph if self.built is None else built_morphology(self.arm.morph, self.built)
        physics_arm = self.arm if self.built is None else ArmModel(self.morph)
        self.mjcf = build_mjcf(physics_arm, timestep_s, integrator)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self.muscles = MuscleDrive(self.morph, self.built)
        self._tip_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, TIP_SITE)
        self._body_ids = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, link_name(k))
                                   for k in range(N_LINKS)])
        self._tip_body = int(self._body_ids[-1])
        if self.model.nq != N_AXES:
            raise UmarmError(f"generated MJCF has {self.model.nq} joints, expected {N_AXES}")
        self.chambers = ChamberBank(self.muscles.volumes(np.zeros(N_AXES)), 0.0, gas)
        self.source = IDEAL
        self._target_pa = np.zeros(N_MUSCLES)
        self._tip_force = np.zeros(3)
        self._has_tip_force = False
        self._no_flow = np.zeros(N_MUSCLES)
        self.tension = np.zeros(N_MUSCLES)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, q: np.ndarray | None = None, gauge_pa: np.ndarray | float | None = None) -> None:
        """Put the arm at rest at q (default 0); chambers at gauge_pa (default: the ideal targets).

        The clock keeps running: coupled node emulators, cyclic frames and mocap need monotonic time.
        """
        t = self.data.time
        mujoco.mj_resetData(self.model, self.data)
        self.data.time = t
        if q is not None:
            self.data.qpos[:] = self._check(q, N_AXES, "q")
        mujoco.mj_forward(self.model, self.data)
        self._refresh_geometry()
        self.muscles.rest(self._L)
        p = self._target_pa if gauge_pa is None else gauge_pa
        self.chambers.hold(p, self._V)
        self._apply_tip_force()

    def _refresh_geometry(self) -> None:
        """Muscle geometry at the current q, cached: the end of one step is the start of the next."""
        self._geom_q = self.data.qpos.copy()
        self._L, self._dL, self._V = self.muscles.geometry(self._geom_q)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def qvel(self) -> np.ndarray:
        return self.data.qvel.copy()

    @property
    def chamber_gauge_pa(self) -> np.ndarray:
        """What each node's pressure sensor sees (its chamber's gauge pressure)."""
        return self.chambers.gauge_pa

    @property
    def chamber_volume_m3(self) -> np.ndarray:
        return self.chambers.volume_m3

    def tip_position(self) -> np.ndarray:
        return self.data.site_xpos[self._tip_site].copy()

    def tip_pose(self) -> np.ndarray:
        """Tip position and the tip link's orientation, (x, y, z, qw, qx, qy, qz)."""
        return np.concatenate([self.data.site_xpos[self._tip_site], self.data.xquat[self._tip_body]])

    def link_poses(self) -> np.ndarray:
        """(7, 7): each link frame's origin (its proximal joint) and orientation quaternion."""
        return np.hstack([self.data.xpos[self._body_ids], self.data.xquat[self._body_ids]])

    # ------------------------------------------------------------------ inputs
    def set_ideal_pressures(self, gauge_pa: np.ndarray) -> None:
        """Ideal pressure sources: every chamber is held at its target from the next step on."""
        self._target_pa = self._check(gauge_pa, N_MUSCLES, "pressures").copy()
        self.source = IDEAL
        self.chambers.hold(self._target_pa)

    def use_valves(self) -> None:
        """Hand the chambers to the valves: from now on pressure follows the mass flow given to step()."""
        self.source = VALVES

    def set_tip_force(self, force_n: np.ndarray) -> None:
        """Constant external force at the tip point (world frame) until changed; zeros removes it."""
        self._tip_force = self._check(force_n, 3, "tip force").copy()
        self._has_tip_force = bool(self._tip_force.any())
        self._apply_tip_force()

    def _apply_tip_force(self) -> None:
        xf = self.data.xfrc_applied
        if not self._has_tip_force:
            xf[self._tip_body] = 0.0
            return
        a = self.data.site_xpos[self._tip_site] - self.data.xipos[self._tip_body]
        f = self._tip_force
        # torque about the CoM of the force at the tip point; written out (np.cross costs 10x more)
        xf[self._tip_body] = (f[0], f[1], f[2], a[1] * f[2] - a[2] * f[1], a[2] * f[0] - a[0] * f[2],
                              a[0] * f[1] - a[1] * f[0])

    def set_joint_losses(self, damping: np.ndarray | None = None, friction: np.ndarray | None = None) -> None:
        """Override joint damping (N m s/rad) and Coulomb friction (N m) per axis; None restores the
        morphology's values. Used by experiments that need a different settling behaviour."""
        self.model.dof_damping[:] = self.morph.joint_damping if damping is None else self._check(
            damping, N_AXES, "joint damping")
        self.model.dof_frictionloss[:] = self.morph.joint_friction if friction is None else self._check(
            friction, N_AXES, "joint friction")

    @staticmethod
    def _check(v: np.ndarray | float, n: int, what: str) -> np.ndarray:
        a = np.asarray(v, dtype=float)
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise UmarmError(f"plant {what}: expected {n} finite numbers, got shape {a.shape}")
        return a

    # ------------------------------------------------------------------ dynamics
    def step(self, mdot_kg_s: np.ndarray | None = None) -> None:
        """Advance one timestep. mdot_kg_s: valve mass flow into each chamber (valves source only)."""
        if not np.array_equal(self._geom_q, self.data.qpos):  # someone moved the joints between steps
            self._refresh_geometry()
        tau, self.tension = self.muscles.torques_from(self._L, self._dL, self.chambers.gauge_pa)
        self.data.qfrc_applied[:] = tau
        if self._has_tip_force:
            self._apply_tip_force()
        bad_qacc = self.data.warning[_BADQACC].number
        mujoco.mj_step(self.model, self.data)
        if self.data.warning[_BADQACC].number != bad_qacc or not np.isfinite(
                self.data.qpos.sum() + self.data.qvel.sum()):
            self._diverged("MuJoCo reported a non-finite or huge joint acceleration (state reset)"
                           if self.data.warning[_BADQACC].number != bad_qacc else "non-finite joint state")
        self._refresh_geometry()
        self.muscles.moved(self._L)
        v1 = self._V
        if self.source == IDEAL:
            self.chambers.hold(self._target_pa, v1)
        elif mdot_kg_s is None:
            self.chambers.step(self._no_flow, v1, self.dt)
        else:
            if np.shape(mdot_kg_s) != (N_MUSCLES,):
                raise UmarmError(f"plant step: mdot_kg_s must be {N_MUSCLES} mass flows (kg/s), "
                                 f"got shape {np.shape(mdot_kg_s)}")
            self.chambers.step(mdot_kg_s, v1, self.dt)
        if not np.isfinite(self.chambers.absolute_pa.sum()):
            self._diverged("non-finite chamber pressure")

    def _diverged(self, what: str) -> None:
        p = self.chambers.gauge_pa
        worst = int(np.nanargmax(np.where(np.isfinite(p), p, np.inf)))
        raise PlantDivergedError(
            f"plant diverged at t = {self.time:.4f} s: {what}; "
            f"q = {np.round(self.data.qpos, 3).tolist()} rad, "
            f"highest chamber: muscle {worst} at {p[worst] / 1e3:.4g} kPa gauge, volume "
            f"{self.chambers.volume_m3[worst] * 1e6:.3g} ml")

    def settle(self, advance: Callable[[], None] | None = None, max_time_s: float = 20.0,
               qvel_tol: float = 1e-6, hold_s: float = 0.1, min_time_s: float = 0.0) -> float:
        """Step until every joint speed stays below qvel_tol (rad/s) for hold_s; return the time taken.

        ``advance`` is one step of whatever drives the plant (default: ``self.step`` with the current
        source), so the same settling rule serves the ideal source and the node emulators.
        """
        advance = advance or self.step
        t0 = self.time
        calm_since = None
        while self.time - t0 < max_time_s:
            advance()
            if np.max(np.abs(self.data.qvel)) < qvel_tol and self.time - t0 >= min_time_s:
                calm_since = self.time if calm_since is None else calm_since
                if self.time - calm_since >= hold_s:
                    return self.time - t0
            else:
                calm_since = None
        raise UmarmError(f"plant did not settle within {max_time_s} s (max joint speed "
                         f"{np.max(np.abs(self.data.qvel)):.2e} rad/s > {qvel_tol:.1e}); "
                         "check the pressures, damping and the timestep")
