"""Reading a morphology TOML file into a validated :class:`Morphology`.

A typo in a geometry file would otherwise surface as a wrong compliance figure hours later, so every
key is checked here: required, known, of the right type, in range. Each failure is one
:class:`ConfigError` naming the file, the field path (``links[2].length_m``), the value and what was
expected. This is the only place in ``host.model`` that touches the file system.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from host.model.morphology import N_LINKS, N_UJOINTS, Link, Morphology, MuscleType, UJoint
from umarm_config import Fields, is_finite_number, read_toml
from umarm_errors import ConfigError

ARMS_DIR = Path(__file__).resolve().parent / "arms"


def builtin_arms() -> list[str]:
    """Names of the morphology files shipped with the package."""
    return sorted(p.stem for p in ARMS_DIR.glob("*.toml"))


def resolve_arm_path(name_or_path: str | Path) -> Path:
    """Map ``"baseline"``/``"s_curve"`` to the shipped file; anything else is taken as a path."""
    text = str(name_or_path)
    if text in builtin_arms():
        return ARMS_DIR / f"{text}.toml"
    path = Path(text)
    if path.is_file():
        return path
    names = ", ".join(builtin_arms())
    raise ConfigError(f"{text}: no such morphology file; expected a path to a .toml file or one of {names}")


# --------------------------------------------------------------------------------------------- checks
# The file's errors are umarm_config's (Fields.fail): "file: links[2].length_m = -0.17: expected a positive
# number (m)". The checks below walk the document by hand (their field paths carry list indices) and take
# only the wording from a table-less Fields.
def _number(ctx: Fields, field: str, v: Any, *, positive: bool = False, nonneg: bool = False,
            unit: str = "") -> float:
    what = "a positive number" if positive else "a non-negative number" if nonneg else "a finite number"
    what += f" ({unit})" if unit else ""
    if not is_finite_number(v):
        raise ctx.fail(field, v, what)
    x = float(v)
    if (positive and x <= 0.0) or (nonneg and x < 0.0):
        raise ctx.fail(field, v, what)
    return x


def _vector(ctx: Fields, field: str, v: Any, n: int, *, unit: str = "", nonneg: bool = False,
            positive: bool = False) -> tuple[float, ...]:
    what = f"a list of {n} numbers ({unit})" if unit else f"a list of {n} numbers"
    if not isinstance(v, list) or len(v) != n:
        raise ctx.fail(field, v, what)
    return tuple(_number(ctx, f"{field}[{k}]", x, nonneg=nonneg, positive=positive, unit=unit)
                 for k, x in enumerate(v))


def _string(ctx: Fields, field: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise ctx.fail(field, v, "a non-empty string")
    return v


def _inertia(ctx: Fields, field: str, v: Any) -> np.ndarray:
    """Accept principal moments [Ixx, Iyy, Izz] or a full symmetric 3x3 matrix; require it to be PSD."""
    expected = "3 principal moments [Ixx, Iyy, Izz] or a symmetric positive 3x3 matrix (kg m^2)"
    if isinstance(v, list) and len(v) == 3 and all(is_finite_number(x) for x in v):
        m = np.diag([float(x) for x in v])
    elif (isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) and len(r) == 3 for r in v)
          and all(is_finite_number(x) for r in v for x in r)):
        m = np.array(v, dtype=float)
    else:
        raise ctx.fail(field, v, expected)
    if not np.allclose(m, m.T) or np.linalg.eigvalsh(m).min() <= 0.0:
        raise ctx.fail(field, v, expected)
    return m


def rotation_from_rpy_deg(rpy: tuple[float, float, float]) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): the usual fixed-axis roll-pitch-yaw, angles in degrees."""
    r, p, y = np.radians(rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _table(ctx: Fields, field: str, v: Any, spec: dict[str, Callable[[str, Any], Any]]) -> dict[str, Any]:
    """Check a TOML table against ``spec`` (key -> converter): unknown keys and missing keys both fail."""
    if not isinstance(v, dict):
        raise ctx.fail(field, v, f"a table with keys {', '.join(spec)}")
    prefix = f"{field}." if field else ""
    for key in v:
        if key not in spec:
            known = ", ".join(spec)
            raise ctx.fail(f"{prefix}{key}", v[key], f"no such key here (unknown key); known keys: {known}")
    out = {}
    for key, convert in spec.items():
        if key not in v:
            raise ConfigError(f"{ctx.source}: {prefix}{key}: missing field (value absent); expected it in "
                              f"{field or 'the top level'}")
        out[key] = convert(f"{prefix}{key}", v[key])
    return out


def _array_of_tables(ctx: Fields, field: str, v: Any, n: int) -> list[dict[str, Any]]:
    if not isinstance(v, list) or len(v) != n or not all(isinstance(t, dict) for t in v):
        shown = f"{len(v)} entries" if isinstance(v, list) else v
        raise ctx.fail(field, shown, f"exactly {n} [[{field}]] tables")
    return v


def _ordered_pair(ctx: Fields, field_lo: str, lo: tuple[float, ...] | float, field_hi: str,
                  hi: tuple[float, ...] | float) -> None:
    los = lo if isinstance(lo, tuple) else (lo,)
    his = hi if isinstance(hi, tuple) else (hi,)
    for k, (a, b) in enumerate(zip(los, his, strict=True)):
        if a >= b:
            sub = f"[{k}]" if isinstance(lo, tuple) else ""
            raise ctx.fail(f"{field_lo}{sub}", a, f"a value below {field_hi}{sub} = {b} (min must be < max)")


# ------------------------------------------------------------------------------------------- parsing
def parse_morphology(data: dict[str, Any], source: str) -> Morphology:
    """Validate a decoded TOML document; ``source`` is the name used in error messages."""
    ctx = Fields({}, source, sep=": expected")
    num = lambda unit, **kw: lambda f, v: _number(ctx, f, v, unit=unit, **kw)  # noqa: E731
    vec = lambda n, unit, **kw: lambda f, v: _vector(ctx, f, v, n, unit=unit, **kw)  # noqa: E731
    string = lambda f, v: _string(ctx, f, v)  # noqa: E731
    passthrough = lambda f, v: v  # noqa: E731

    top = _table(ctx, "", data, {
        "name": string, "description": string, "gravity_m_s2": vec(3, "m/s^2"),
        "base": passthrough, "muscle_types": passthrough, "links": passthrough, "ujoints": passthrough,
    })
    base = _table(ctx, "base", top["base"], {"position_m": vec(3, "m"), "rpy_deg": vec(3, "deg")})

    if not isinstance(top["muscle_types"], dict) or not top["muscle_types"]:
        raise ctx.fail("muscle_types", top["muscle_types"], "a table of named [muscle_types.NAME] tables")
    muscle_types: dict[str, MuscleType] = {}
    for mname, mt in top["muscle_types"].items():
        field = f"muscle_types.{mname}"
        m = _table(ctx, field, mt, {
            "fiber_length_B_m": num("m", positive=True), "fiber_turns_N": num("turns", positive=True),
            "nominal_length_m": num("m", positive=True),
        })
        B, L0 = m["fiber_length_B_m"], m["nominal_length_m"]
        if not (B / math.sqrt(3.0) < L0 < B):
            raise ctx.fail(f"{field}.nominal_length_m", L0,
                           f"a length between B/sqrt(3) = {B / math.sqrt(3):.4f} m and B = {B} m "
                           "(a McKibben muscle only pulls in that range)")
        muscle_types[mname] = MuscleType(mname, B, m["fiber_turns_N"], L0)

    links = []
    for k, lt in enumerate(_array_of_tables(ctx, "links", top["links"], N_LINKS)):
        field = f"links[{k}]"
        d = _table(ctx, field, lt, {
            "name": string, "length_m": num("m", positive=True), "mass_kg": num("kg", positive=True),
            "com_m": vec(3, "m"), "inertia_kg_m2": lambda f, v: _inertia(ctx, f, v),
            "connector_rpy_deg": vec(3, "deg"), "radius_m": num("m", positive=True),
        })
        links.append(Link(
            d["name"], d["length_m"], d["mass_kg"], np.array(d["com_m"]), d["inertia_kg_m2"],
            rotation_from_rpy_deg(d["connector_rpy_deg"]), d["connector_rpy_deg"], d["radius_m"],
        ))

    ujoints = []
    for j, ut in enumerate(_array_of_tables(ctx, "ujoints", top["ujoints"], N_UJOINTS)):
        field = f"ujoints[{j}]"
        d = _table(ctx, field, ut, {
            "pulley_radius_m": vec(2, "m", positive=True),
            "cross_axis_coupling": num("dimensionless, 0..1", nonneg=True),
            "q_min_rad": vec(2, "rad"), "q_max_rad": vec(2, "rad"),
            "damping_N_m_s_per_rad": vec(2, "N m s/rad", nonneg=True),
            "friction_N_m": vec(2, "N m", nonneg=True),
            "armature_kg_m2": vec(2, "kg m^2", nonneg=True),
            "muscle": string,
            "p_min_kPa": num("kPa gauge", nonneg=True),
            "p_max_kPa": num("kPa gauge", positive=True),
        })
        if d["cross_axis_coupling"] > 1.0:
            raise ctx.fail(f"{field}.cross_axis_coupling", d["cross_axis_coupling"], "a number in [0, 1]")
        _ordered_pair(ctx, f"{field}.q_min_rad", d["q_min_rad"], f"{field}.q_max_rad", d["q_max_rad"])
        _ordered_pair(ctx, f"{field}.p_min_kPa", d["p_min_kPa"], f"{field}.p_max_kPa", d["p_max_kPa"])
        for a in (0, 1):
            if not (-math.pi / 2 < d["q_min_rad"][a] and d["q_max_rad"][a] < math.pi / 2):
                bad = d["q_min_rad"][a] if d["q_min_rad"][a] <= -math.pi / 2 else d["q_max_rad"][a]
                raise ctx.fail(f"{field}.q_{'min' if bad < 0 else 'max'}_rad[{a}]", bad,
                               "a joint limit inside (-pi/2, pi/2)")
        if d["muscle"] not in muscle_types:
            names = ", ".join(muscle_types)
            raise ctx.fail(f"{field}.muscle", d["muscle"], f"one of the muscle_types: {names}")
        mt = muscle_types[d["muscle"]]
        # The routing must keep every muscle pulling (L > B/sqrt(3)) and below full extension (L < B)
        # anywhere inside the joint limits, or the energy model stops describing a McKibben muscle.
        for a in (0, 1):
            qabs = max(abs(d["q_min_rad"][a]), abs(d["q_max_rad"][a]))
            stroke = d["pulley_radius_m"][a] * qabs
            lo, hi = mt.nominal_length_m - stroke, mt.nominal_length_m + stroke
            if lo <= mt.fiber_length_m / math.sqrt(3.0) or hi >= mt.fiber_length_m:
                raise ctx.fail(f"{field}.pulley_radius_m[{a}]", d["pulley_radius_m"][a],
                               f"a radius whose stroke over the joint limits keeps muscle '{mt.name}' "
                               f"between B/sqrt(3) and B (got lengths {lo:.4f}..{hi:.4f} m)")
        ujoints.append(UJoint(
            d["pulley_radius_m"], d["cross_axis_coupling"], d["q_min_rad"], d["q_max_rad"],
            d["damping_N_m_s_per_rad"], d["friction_N_m"], d["armature_kg_m2"], mt,
            d["p_min_kPa"] * 1e3, d["p_max_kPa"] * 1e3,
        ))

    return Morphology(
        name=top["name"], description=top["description"], source=source,
        gravity_m_s2=np.array(top["gravity_m_s2"]), base_position_m=np.array(base["position_m"]),
        base_rotation=rotation_from_rpy_deg(base["rpy_deg"]), links=tuple(links), ujoints=tuple(ujoints),
    )


def load_morphology(name_or_path: str | Path) -> Morphology:
    """Read and validate a morphology file (a shipped name or a path)."""
    path = resolve_arm_path(name_or_path)
    return parse_morphology(read_toml(path, "morphology"), str(path))
