"""``umarm compliance``: tip compliance, stiffness and the compliance Jacobian of the model at one state.

Defaults are the model's documented reference state (``ArmModel.default_state``): q = 0, every
leading pressure at mid range, trailing pressures from the torque balance with gravity. With ``--q``
but no ``--p`` the same mid-pressure rule holds that posture. This module parses and prints; the
numbers come from ``host.model``.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from host.model import ArmModel, ModelState, load_arm
from umarm_errors import UmarmError

# One unit for J_c in the table and the JSON: kPa, like every pressure a user sees.
JC_UNIT = ("m/N per kPa of leading pressure; rows [C00, C11, C22, C10, C20, C21], columns the 12 leading "
           "muscles")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="baseline", help="baseline, s_curve or a morphology TOML path")
    parser.add_argument("--q", nargs="+", metavar="RAD", help="12 joint angles, rad (default: 0)")
    parser.add_argument("--p", nargs="+", metavar="KPA",
                        help="24 gauge pressures, kPa (default: mid-pressure equilibrium at q)")
    parser.add_argument("--no-gravity", action="store_true",
                        help="actuator-only stiffness (the paper's form) and gravity-free equilibrium")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def _numbers(option: str, values: list[str], n: int) -> np.ndarray:
    if len(values) != n:
        raise UmarmError(f"{option}: expected {n} values, got {len(values)}")
    out = []
    for k, text in enumerate(values):
        try:
            x = float(text)
        except ValueError:
            raise UmarmError(f"{option}[{k}] = {text!r}: expected a number") from None
        if not math.isfinite(x):
            raise UmarmError(f"{option}[{k}] = {text!r}: expected a finite number")
        out.append(x)
    return np.array(out)


def _state(args: argparse.Namespace) -> tuple[ArmModel, ModelState]:
    arm = load_arm(args.arm)
    gravity = not args.no_gravity
    q = np.zeros(12) if args.q is None else arm.check_q(_numbers("--q", args.q, 12))
    if args.p is not None:
        p = arm.check_p(_numbers("--p", args.p, 24) * 1e3)
    else:
        p = arm.trailing_pressures(q, arm.p_mid[0::2], gravity)
        if np.any(p < arm.p_min) or np.any(p > arm.p_max):
            raise UmarmError("no mid-pressure equilibrium inside the pressure limits holds this --q "
                             f"(trailing pressures {np.round(p[1::2] / 1e3, 1).tolist()} kPa); pass --p")
    return arm, arm.evaluate(q, p, gravity)


def _report(arm: ArmModel, st: ModelState) -> dict[str, object]:
    return {
        "arm": arm.morph.name,
        "gravity": st.gravity,
        "q_rad": st.q.tolist(),
        "pressures_kPa": (st.p / 1e3).tolist(),
        "tip_m": st.tip.tolist(),
        "C_x": st.C_x.tolist(),
        "principal_compliance_m_per_N": st.principal_compliance.tolist(),
        "isotropy": st.isotropy,
        "energy_J": st.energy_J,
        "J": st.J.tolist(),
        "K_q": st.K_q.tolist(),
        # per kPa, as the table and every user-facing pressure (the model works in Pa internally)
        "J_c": (st.J_c * 1e3).tolist(),
        "units": {"C_x": "m/N", "J": "m/rad", "K_q": "N m/rad", "pressures_kPa": "kPa (gauge)",
                  "J_c": JC_UNIT},
    }


def _matrix(rows: np.ndarray, fmt: str) -> str:
    return "\n".join("    " + " ".join(format(x, fmt) for x in row) for row in np.atleast_2d(rows))


def _table(arm: ArmModel, st: ModelState) -> str:
    iso = st.isotropy
    lines = [
        f"arm {arm.morph.name} ({arm.morph.source}), gravity stiffness {'on' if st.gravity else 'off'}",
        "q (rad):", _matrix(st.q.reshape(6, 2), "8.4f"),
        "pressures (kPa), rows = U-joints, columns = [axis0+, axis0-, axis1+, axis1-]:",
        _matrix(st.p.reshape(6, 4) / 1e3, "8.1f"),
        f"tip (m): {' '.join(format(x, '.4f') for x in st.tip)}",
        f"system energy: {st.energy_J:.1f} J",
        "C_x (m/N):", _matrix(st.C_x + 0.0, "12.4e"),
        "principal compliances (m/N), ascending: "
        + " ".join(format(x, ".4e") for x in st.principal_compliance) + f"   isotropy {iso:.4f}",
        "K_q diagonal (N m/rad): " + " ".join(format(x, ".2f") for x in np.diag(st.K_q)),
        f"J_c ({JC_UNIT}):", _matrix(st.J_c * 1e3 + 0.0, "10.2e"),
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    arm, st = _state(args)
    print(json.dumps(_report(arm, st)) if args.json else _table(arm, st))
    return 0
