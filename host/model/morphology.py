"""The arm's morphology as immutable data: what the TOML file says, already validated.

Everything geometric or physical about the arm (link lengths, masses, connector orientations, pulley
radii, McKibben parameters, limits, plant damping) lives here once. The host model, the MuJoCo plant
and the tools read these objects instead of keeping their own copies, so geometry exists once.

Frames: link ``k`` (0..6, base to tip) has its origin at its proximal end (the base mount for link 0,
U-joint ``k-1`` for the others) and extends along its local ``-z`` by ``length_m``. Its orientation is
the parent's frame (after the U-joint rotations) times the fixed ``connector`` rotation. U-joint ``j``
sits at the distal end of link ``j``; its axis 0 is link ``j``'s local x, its axis 1 the local y after
the axis-0 rotation. The tip is the distal end of link 6.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_LINKS = 7
N_UJOINTS = 6
N_AXES = 12
N_MUSCLES = 24


@dataclass(frozen=True, eq=False)
class Link:
    """One rigid link; ``com_m`` and ``inertia_kg_m2`` are in the link's own frame (see module doc)."""

    name: str
    length_m: float
    mass_kg: float
    com_m: np.ndarray  # (3,)
    inertia_kg_m2: np.ndarray  # (3, 3), about the CoM, link frame axes
    connector: np.ndarray  # (3, 3) fixed rotation from the parent joint frame (or base) to this link
    connector_rpy_deg: tuple[float, float, float]
    radius_m: float  # visual/collision radius for the plant's MJCF; no effect on the model


@dataclass(frozen=True, eq=False)
class MuscleType:
    """McKibben parameters (Bruder 2018): fiber length B, fiber turns N, length at q = 0."""

    name: str
    fiber_length_m: float  # B
    fiber_turns: float  # N
    nominal_length_m: float  # L0, length at q = 0


@dataclass(frozen=True, eq=False)
class UJoint:
    """One U-joint: pulley routing of its four muscles, limits, and the plant's joint losses.

    Routing (pulleys = the paper's bearings): axis-0 muscles ``L = L0 - sigma r0 q0``; the axis-1 pulley
    turns with the cross, so its tendons see the moment arm ``r1 (1 - kappa (1 - cos q0))`` and
    ``L = L0 - sigma r1 c(q0) q1``. ``kappa = cross_axis_coupling`` (0 = ideal decoupled pulleys,
    1 = full cosine foreshortening) is the in-joint cross-axis term that produces k_c at large angles.
    ``sigma = +1`` for the leading (+) muscle, -1 for the trailing (-) muscle.
    """

    pulley_radius_m: tuple[float, float]
    cross_axis_coupling: float
    q_min_rad: tuple[float, float]
    q_max_rad: tuple[float, float]
    damping_n_m_s_per_rad: tuple[float, float]
    friction_n_m: tuple[float, float]
    armature_kg_m2: tuple[float, float]
    muscle: MuscleType
    p_min_pa: float
    p_max_pa: float


@dataclass(frozen=True, eq=False)
class Morphology:
    """A validated arm description. Array properties follow the indexing of docs/CONVENTIONS.md."""

    name: str
    description: str
    source: str  # the file it was loaded from
    gravity_m_s2: np.ndarray  # (3,) world gravity vector
    base_position_m: np.ndarray  # (3,)
    base_rotation: np.ndarray  # (3, 3)
    links: tuple[Link, ...]
    ujoints: tuple[UJoint, ...]

    # ---- per-axis arrays (12,), axis index 2*j + a
    @property
    def q_min(self) -> np.ndarray:
        return np.array([u.q_min_rad[a] for u in self.ujoints for a in (0, 1)])

    @property
    def q_max(self) -> np.ndarray:
        return np.array([u.q_max_rad[a] for u in self.ujoints for a in (0, 1)])

    @property
    def joint_damping(self) -> np.ndarray:
        """Viscous joint damping for the plant, N m s/rad per axis."""
        return np.array([u.damping_n_m_s_per_rad[a] for u in self.ujoints for a in (0, 1)])

    @property
    def joint_friction(self) -> np.ndarray:
        """Coulomb friction torque for the plant, N m per axis."""
        return np.array([u.friction_n_m[a] for u in self.ujoints for a in (0, 1)])

    @property
    def joint_armature(self) -> np.ndarray:
        """Reflected rotor/ring inertia for the plant, kg m^2 per axis."""
        return np.array([u.armature_kg_m2[a] for u in self.ujoints for a in (0, 1)])

    @property
    def pulley_radius(self) -> np.ndarray:
        return np.array([u.pulley_radius_m[a] for u in self.ujoints for a in (0, 1)])

    # ---- per-muscle arrays (24,), muscle index 4*j + 2*a + s
    def _per_muscle(self, values: list[float]) -> np.ndarray:
        return np.repeat(np.asarray(values, dtype=float), 4)

    @property
    def p_min_pa(self) -> np.ndarray:
        return self._per_muscle([u.p_min_pa for u in self.ujoints])

    @property
    def p_max_pa(self) -> np.ndarray:
        return self._per_muscle([u.p_max_pa for u in self.ujoints])

    @property
    def fiber_length_m(self) -> np.ndarray:
        return self._per_muscle([u.muscle.fiber_length_m for u in self.ujoints])

    @property
    def fiber_turns(self) -> np.ndarray:
        return self._per_muscle([u.muscle.fiber_turns for u in self.ujoints])

    @property
    def nominal_length_m(self) -> np.ndarray:
        return self._per_muscle([u.muscle.nominal_length_m for u in self.ujoints])

    @property
    def total_mass_kg(self) -> float:
        return float(sum(link.mass_kg for link in self.links))

    @property
    def total_length_m(self) -> float:
        return float(sum(link.length_m for link in self.links))
