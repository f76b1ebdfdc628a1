"""Muscle tensions to joint torques, using the host model's own routing and McKibben law.

Documented choice: generalized forces, not MuJoCo tendons. Each step the plant evaluates the model's
routing L(q) and dL/dq (``host.model.routing.Routing``), the McKibben tension F(L, p)
(``host.model.mckibben.tension``) and applies

    tau = -(dL/dq)^T F        (MuJoCo ``qfrc_applied``)

which is exactly tau = -dU_act/dq with U_act = -sum p V(L(q)) at the current pressures, the model's
torque. MuJoCo fixed tendons are linear in q and could not express the routing's cross-axis term;
spatial tendons would be a second geometry. Because the routing of U-joint j depends only on q_j and
the Jacobian is assembled block by block, muscles of one U-joint never act on another.

Chamber volume floor: the ideal McKibben volume (B^2 - L^2) L / (4 pi N^2) goes to zero as a muscle is
stretched to its fibre length (L -> B, only reachable beyond the joint limits), and a sealed chamber's
pressure would diverge with it. A real bladder never goes flat (wall thickness, end fittings), so the
chamber volume the pneumatics see is floored at ``VOLUME_FLOOR_FRACTION`` of each muscle's volume at
q = 0. Inside the joint limits the ideal volume stays above it (baseline: >= 21 % at +-0.7 rad), so
the floor changes nothing there; the tension keeps the model's law (it depends on L and p only).

An arm built to tolerance (``plant.mismatch.MismatchDraw``) gives each muscle its own B, N and L0, adds
the tubing's dead volume to each chamber (gas the regulators must move, no force: the tension is the
muscle's own -p dV/dL) and adds braid friction (``BraidFriction``): the host's model knows none of it.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

from host.model.jit import compiled
from host.model.mckibben import tension, volume
from host.model.morphology import N_MUSCLES, N_UJOINTS, Morphology
from host.model.routing import Routing
from plant.mismatch import HYSTERESIS_LENGTH_M, MismatchDraw


def _kernel() -> ModuleType | None:
    """The compiled geometry and torques (``plant.kernel``); None where numba is missing or disabled."""
    return compiled("plant.kernel")


#: Smallest chamber volume, as a fraction of the muscle's volume at q = 0 (see the module docstring).
VOLUME_FLOOR_FRACTION = 0.1


class BraidFriction:
    """Dry friction between braid and bladder as Dahl's model (see ``plant.mismatch``): per muscle a state
    z in [-1, 1] that approaches the sign of the length change exponentially in the length travelled,
    and a force ``fraction * F_static * z`` added to the tension (a muscle being stretched pulls back
    harder, one contracting pulls less), so the force-length loop is rate-independent like a real one."""

    def __init__(self, fraction: np.ndarray, length_m: float) -> None:
        self.fraction = np.asarray(fraction, dtype=float).reshape(N_UJOINTS, 4)
        self.length_m = float(length_m)
        self.z = np.zeros((N_UJOINTS, 4))
        self._last_L: np.ndarray | None = None

    def rest(self, L: np.ndarray) -> None:
        """The arm was put at rest with the muscles at lengths ``L`` (6, 4): no friction built up."""
        self.z = np.zeros((N_UJOINTS, 4))
        self._last_L = L.copy()

    def travel(self, L: np.ndarray) -> None:
        """The muscles moved to lengths ``L`` (6, 4): the exact update for a constant direction of travel."""
        if self._last_L is not None:
            dL = L - self._last_L
            target = np.sign(dL)
            decay = np.exp(-np.abs(dL) / self.length_m)
            self.z = np.where(target != 0.0, target + (self.z - target) * decay, self.z)
        self._last_L = L.copy()

    def force(self, F_static: np.ndarray) -> np.ndarray:
        return self.fraction * F_static * self.z


class MuscleDrive:
    """Per-step evaluation of the 24 muscles (lengths, volumes, tensions, joint torques).

    ``built`` (an arm built to tolerance) gives per-muscle B, N, L0, dead volume and braid friction;
    without it the muscles are exactly the model's.
    """

    def __init__(self, morph: Morphology, built: MismatchDraw | None = None) -> None:
        L0 = None if built is None else morph.nominal_length_m * built.rest_length_scale
        self.routing = Routing(morph, L0)
        self.B = morph.fiber_length_m if built is None else morph.fiber_length_m * built.fiber_length_scale
        self.N = morph.fiber_turns if built is None else morph.fiber_turns * built.fiber_turns_scale
        self._B6 = self.B.reshape(N_UJOINTS, 4)
        self._N6 = self.N.reshape(N_UJOINTS, 4)
        self._routing_constants = self.routing.constants()
        v_home = volume(self.lengths(np.zeros(2 * N_UJOINTS)), self.B, self.N)
        self.volume_floor_m3 = VOLUME_FLOOR_FRACTION * v_home
        self.dead_volume_m3 = np.zeros(N_MUSCLES) if built is None else built.dead_volume_fraction * v_home
        self.friction = None if built is None or not built.hysteresis_fraction.any() else BraidFriction(
            built.hysteresis_fraction, HYSTERESIS_LENGTH_M)

    def rest(self, L: np.ndarray) -> None:
        """The arm was put at rest with the muscles at lengths ``L`` (6, 4) (no braid friction built up)."""
        if self.friction is not None:
            self.friction.rest(L)

    def moved(self, L: np.ndarray) -> None:
        """One step took the muscles to lengths ``L`` (6, 4): the braid friction follows the travel."""
        if self.friction is not None:
            self.friction.travel(L)

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """Muscle lengths (24,) in the global muscle order 4 j + 2 a + s."""
        return self.routing.lengths(q).reshape(N_MUSCLES)

    def volumes(self, q: np.ndarray) -> np.ndarray:
        """Chamber volumes V(L(q)) (24,) in m^3 (bladder, never below its floor, plus dead volume)."""
        return np.maximum(volume(self.lengths(q), self.B, self.N), self.volume_floor_m3) + self.dead_volume_m3

    def geometry(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L (6, 4), dL/dq_j (6, 4, 2), V (24,)) at q: one routing evaluation serves torques and volumes.

        Fresh arrays every call: the plant keeps them as the geometry of the step just ended."""
        k = _kernel()
        if k is not None:
            L, dL, V = np.empty((N_UJOINTS, 4)), np.empty((N_UJOINTS, 4, 2)), np.empty(N_MUSCLES)
            k.geometry(np.ascontiguousarray(q, dtype=float), *self._routing_constants, self._B6, self._N6,
                       self.volume_floor_m3, self.dead_volume_m3, L, dL, V)
            return L, dL, V
        L, dL, _, _ = self.routing.compact_derivatives(q)
        V = np.maximum(volume(L, self._B6, self._N6).reshape(N_MUSCLES), self.volume_floor_m3)
        return L, dL, V + self.dead_volume_m3

    def torques_from(self, L: np.ndarray, dL: np.ndarray,
                     gauge_pa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Generalized joint torques (12,) and muscle tensions (24,) from a geometry() evaluation."""
        k = _kernel() if self.friction is None else None
        if k is not None:
            tau, F24 = np.empty(2 * N_UJOINTS), np.empty(N_MUSCLES)
            k.torques(L, dL, np.ascontiguousarray(gauge_pa, dtype=float), self._B6, self._N6, tau, F24)
            return tau, F24
        F = tension(L, gauge_pa.reshape(N_UJOINTS, 4), self._B6, self._N6)
        if self.friction is not None:
            F = np.maximum(F + self.friction.force(F), 0.0)
        tau = -(dL * F[:, :, None]).sum(axis=1)
        return tau.reshape(2 * N_UJOINTS), F.reshape(N_MUSCLES)

    def torques(self, q: np.ndarray, gauge_pa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Generalized joint torques (12,) and muscle tensions (24,) at q and the chamber pressures."""
        L, dL, _ = self.routing.derivatives(q)
        return self.torques_from(L, dL, gauge_pa)
