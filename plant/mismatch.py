"""Plant-model mismatch: the emulated arm built to tolerance, so the host's model is no longer exact.

Why: the plant is generated from the same morphology file, routing and McKibben law as the host's model,
so a nominal run checks mostly that the model agrees with itself. A HIL bench is bought to find out what
happens when the arm is *not* the model. A ``PlantMismatch`` (tolerances + seed) is drawn once into a
``MismatchDraw``: per-muscle, per-axis and per-link factors that the plant (``ArmPlant(mismatch=...)``) and
the bench's node hardware (valve flow, sensor gain) apply. The host is never told: it keeps loading the
nominal morphology.

Every draw is uniform within the stated half-width, seeded, and the draw order is fixed, so a mismatch is
a pure function of (tolerances, seed) and a run with it stays deterministic.

Hysteresis follows the observation of Tondu and Lopez (B. Tondu, P. Lopez, "Modeling and control of
McKibben artificial muscle robot actuators", IEEE Control Systems Magazine 20(2):15-38, 2000) that a
McKibben muscle's hysteresis comes from dry friction between braid and bladder and scales with the
pressure; its state follows Dahl's solid-friction model (P. R. Dahl, "A solid friction model", The
Aerospace Corporation, TOR-0158(3107-18)-1, 1968): the friction force approaches +-F_c exponentially
in the length travelled, with characteristic length ``x_c``, rate-independent like the measured loops.

Pure maths and data; no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from host.model.morphology import N_AXES, N_LINKS, N_MUSCLES, N_UJOINTS, Morphology
from umarm_config import is_finite_number
from umarm_errors import ConfigError

#: Dahl characteristic length: the length change over which the braid friction builds up (m).
HYSTERESIS_LENGTH_M = 0.5e-3


@dataclass(frozen=True)
class Tolerances:
    """Half-widths of the uniform draws; relative unless the name says otherwise. 0 = exact."""

    fiber_length: float = 0.0  # McKibben B, per muscle
    fiber_turns: float = 0.0  # McKibben N, per muscle
    rest_length: float = 0.0  # L0 (installed length at q = 0), per muscle
    dead_volume: float = 0.0  # tube and fitting volume, 0..this fraction of the muscle's q = 0 volume
    moment_arm: float = 0.0  # pulley radius, per axis
    link_mass: float = 0.0  # mass (and inertia with it), per link
    com_offset_m: float = 0.0  # absolute CoM shift per link and coordinate (m)
    damping: float = 0.0  # joint viscous damping, per axis
    friction: float = 0.0  # joint Coulomb friction, per axis
    hysteresis: float = 0.0  # braid friction force 0..this fraction of the muscle's static tension
    valve_flow: float = 0.0  # valve sonic conductance (fill and exhaust), per node
    sensor_gain: float = 0.0  # pressure sensor gain, per node

    @property
    def nominal(self) -> bool:
        return all(getattr(self, f.name) == 0.0 for f in fields(self))


#: Upper bounds a file may ask for: beyond them the arm is another arm, not this one built to tolerance.
LIMITS: Mapping[str, float] = {
    "fiber_length": 0.15, "fiber_turns": 0.15, "rest_length": 0.05, "dead_volume": 0.5,
    "moment_arm": 0.15, "link_mass": 0.3, "com_offset_m": 0.02, "damping": 0.9, "friction": 0.9,
    "hysteresis": 0.2, "valve_flow": 0.5, "sensor_gain": 0.1}

#: Named mismatches. ``realistic``: a hand-built arm and catalogue valves, each figure an assumption
#: stated in docs/plant.md (manufacturing spread of hand-made muscles, assembly tolerance of L0, the
#: tubing's dead volume, valve flow and sensor gain within typical datasheet spreads).
PRESETS: Mapping[str, Tolerances] = {
    "nominal": Tolerances(),
    "realistic": Tolerances(fiber_length=0.02, fiber_turns=0.03, rest_length=0.01, dead_volume=0.15,
                            moment_arm=0.05, link_mass=0.10, com_offset_m=0.005, damping=0.5,
                            friction=0.5, hysteresis=0.05, valve_flow=0.15, sensor_gain=0.02),
}


@dataclass(frozen=True)
class PlantMismatch:
    """What to draw (``tolerances``) and from which ``seed``; ``preset`` names where it came from."""

    tolerances: Tolerances = Tolerances()
    seed: int = 0
    preset: str = "nominal"

    @property
    def nominal(self) -> bool:
        return self.tolerances.nominal

    def describe(self) -> dict[str, Any]:
        return {"preset": self.preset, "seed": self.seed,
                "tolerances": {f.name: getattr(self.tolerances, f.name) for f in fields(Tolerances)}}


@dataclass(frozen=True, eq=False)
class MismatchDraw:
    """One arm as built: factors in the index conventions of docs/CONVENTIONS.md."""

    fiber_length_scale: np.ndarray  # (24,)
    fiber_turns_scale: np.ndarray  # (24,)
    rest_length_scale: np.ndarray  # (24,)
    dead_volume_fraction: np.ndarray  # (24,) of the muscle's volume at q = 0
    moment_arm_scale: np.ndarray  # (12,)
    link_mass_scale: np.ndarray  # (7,)
    com_shift_m: np.ndarray  # (7, 3)
    damping_scale: np.ndarray  # (12,)
    friction_scale: np.ndarray  # (12,)
    hysteresis_fraction: np.ndarray  # (24,)
    valve_flow_scale: np.ndarray  # (24,) node nn = muscle nn - 1
    sensor_gain: np.ndarray  # (24,)
    source: PlantMismatch

    def summary(self) -> dict[str, Any]:
        """The drawn spread, for run reports: what the plant differs from the model by."""
        def span(a: np.ndarray) -> list[float]:
            return [round(float(a.min()), 4), round(float(a.max()), 4)]

        return {**self.source.describe(), "drawn_ranges": {
            f.name: span(getattr(self, f.name)) for f in fields(self) if f.name != "source"}}


def draw(mismatch: PlantMismatch) -> MismatchDraw:
    """The arm as built for ``mismatch`` (fixed draw order: the same seed gives the same arm)."""
    t = mismatch.tolerances
    rng = np.random.default_rng(np.random.SeedSequence([mismatch.seed, 0x504C414E54]))  # "PLANT"

    def around_one(tol: float, n: int | tuple[int, ...]) -> np.ndarray:
        return 1.0 + rng.uniform(-tol, tol, n)

    return MismatchDraw(
        fiber_length_scale=around_one(t.fiber_length, N_MUSCLES),
        fiber_turns_scale=around_one(t.fiber_turns, N_MUSCLES),
        rest_length_scale=around_one(t.rest_length, N_MUSCLES),
        dead_volume_fraction=rng.uniform(0.0, t.dead_volume, N_MUSCLES),
        moment_arm_scale=around_one(t.moment_arm, N_AXES),
        link_mass_scale=around_one(t.link_mass, N_LINKS),
        com_shift_m=rng.uniform(-t.com_offset_m, t.com_offset_m, (N_LINKS, 3)),
        damping_scale=around_one(t.damping, N_AXES),
        friction_scale=around_one(t.friction, N_AXES),
        hysteresis_fraction=rng.uniform(0.0, t.hysteresis, N_MUSCLES),
        valve_flow_scale=around_one(t.valve_flow, N_MUSCLES),
        sensor_gain=around_one(t.sensor_gain, N_MUSCLES),
        source=mismatch)


def built_morphology(morph: Morphology, d: MismatchDraw) -> Morphology:
    """The morphology of the arm as built, for the plant's MJCF: link masses, CoMs, inertias (scaled
    with the mass), pulley radii and joint losses. The muscles' per-muscle B, N and L0 do not fit the
    morphology's one muscle type per U-joint; the plant's muscle drive takes them from the draw."""
    links = tuple(replace(link, mass_kg=link.mass_kg * float(d.link_mass_scale[k]),
                          inertia_kg_m2=link.inertia_kg_m2 * float(d.link_mass_scale[k]),
                          com_m=link.com_m + d.com_shift_m[k])
                  for k, link in enumerate(morph.links))
    r = d.moment_arm_scale.reshape(N_UJOINTS, 2)
    c = d.damping_scale.reshape(N_UJOINTS, 2)
    f = d.friction_scale.reshape(N_UJOINTS, 2)
    ujoints = tuple(replace(
        u, pulley_radius_m=_pair(np.asarray(u.pulley_radius_m) * r[j]),
        damping_n_m_s_per_rad=_pair(np.asarray(u.damping_n_m_s_per_rad) * c[j]),
        friction_n_m=_pair(np.asarray(u.friction_n_m) * f[j])) for j, u in enumerate(morph.ujoints))
    return replace(morph, name=f"{morph.name} (as built: {d.source.preset}, seed {d.source.seed})",
                   links=links, ujoints=ujoints)


def _pair(a: np.ndarray) -> tuple[float, float]:
    return float(a[0]), float(a[1])


def parse_mismatch(table: Mapping[str, Any], source: str, default_seed: int = 0,
                   where: str = "plant") -> PlantMismatch:
    """A ``[plant]`` table: ``preset`` (default "nominal"), optional ``seed`` and any tolerance to
    override (e.g. ``hysteresis = 0.1``). ConfigError naming the file and the field otherwise."""
    allowed = {"preset", "seed", *(f.name for f in fields(Tolerances))}
    extra = sorted(set(table) - allowed)
    if extra:
        raise ConfigError(f"{source}: [{where}]: unknown key {extra[0]!r}; expected one of "
                          f"{', '.join(sorted(allowed))}")
    preset = table.get("preset", "nominal")
    if preset not in PRESETS:
        raise ConfigError(f"{source}: {where}.preset = {preset!r}: expected one of "
                          f"{', '.join(map(repr, PRESETS))}")
    seed = table.get("seed", default_seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{source}: {where}.seed = {seed!r}: expected an integer >= 0")
    tol = PRESETS[preset]
    overrides: dict[str, float] = {}
    for name, limit in LIMITS.items():
        if name not in table:
            continue
        v = table[name]
        if not is_finite_number(v) or not 0 <= v <= limit:
            raise ConfigError(f"{source}: {where}.{name} = {v!r}: expected a number in [0, {limit:g}]")
        overrides[name] = float(v)
    label = preset if not overrides else f"{preset} + {', '.join(sorted(overrides))}"
    return PlantMismatch(replace(tol, **overrides), seed, label)


def parse_mismatch_option(text: str) -> PlantMismatch:
    """``--mismatch PRESET[:SEED][,NAME=VALUE...]`` (e.g. ``realistic:3`` or ``realistic:1,hysteresis=0``):
    a preset, its seed and any tolerance overridden; ConfigError naming the option otherwise."""
    head, *pairs = text.split(",")
    name, _, seed_text = head.partition(":")
    if name not in PRESETS:
        raise ConfigError(f"--mismatch {text!r}: expected PRESET[:SEED][,NAME=VALUE...] with PRESET one of "
                          f"{', '.join(PRESETS)}")
    if seed_text and not seed_text.isdigit():
        raise ConfigError(f"--mismatch {text!r}: the seed after ':' must be an integer >= 0")
    table: dict[str, Any] = {"preset": name, "seed": int(seed_text or 0)}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        try:
            table[key.strip()] = float(value)
        except ValueError:
            eq = ""
        if not eq:
            raise ConfigError(f"--mismatch {text!r}: {pair!r} is not NAME=NUMBER (e.g. hysteresis=0)")
    return parse_mismatch(table, "--mismatch", where="mismatch")
