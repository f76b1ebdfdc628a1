"""MJCF text generated from the arm model (the same object and morphology file the host uses).

Why generate instead of keeping an XML file: geometry must exist once (the morphology TOML). Nothing is
re-derived here: body placements come from the model's home link frames (``arm.chain.home_frames``),
hinge axes from its q = 0 screw axes (``arm.chain.axis0``/``pivot0``), and masses, CoMs, inertias,
limits, damping, friction and armature from the morphology's fields.

Frame mapping. Body k's fixed placement is inv(F_{k-1}) F_k of the model's home frames, so at q = 0 the
MuJoCo link frames are the model's. Each hinge is given by the model's world axis and pivot at q = 0,
expressed in the body that carries it; MuJoCo then rotates the second hinge of a body by the first,
exactly as the product of exponentials does (axis 1 of a U-joint rides on axis 0). The FK test checks
frames, CoMs and the tip against the model at random q.
Link 0 is welded to the world (no joints); links 1..6 carry U-joints 0..5.

Collisions are off (contype = conaffinity = 0): the arm hangs free, and the plant's speed matters.

Joint limits are a stiff stop: the range is the morphology's ``q_min_rad``/``q_max_rad`` (the same limits
the host plans within), and the limit constraint uses ``solreflimit = "2 dt, 1"`` (time constant two
timesteps, the stiffest MuJoCo integrates stably; critically damped) with ``solimplimit = "0.95 0.99
0.001"`` (impedance near 1 from the first 1 mm of penetration). MuJoCo's default (20 ms, 0.9..0.95) is
a soft spring that a muscle at full pressure pushes well past the limit; past it the antagonist is
stretched towards its fibre length, where the McKibben volume vanishes. The constraint is inactive
inside the range, so the statics there are unchanged.
"""

from __future__ import annotations

import numpy as np

from host.geometry import rotation_to_quaternion_xyzw
from host.model import ArmModel, Link


def _vec(v: np.ndarray) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.ravel(v))


def _inertial(link: Link) -> str:
    inertia = np.asarray(link.inertia_kg_m2, dtype=float)
    full = inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    return f'<inertial pos="{_vec(link.com_m)}" mass="{link.mass_kg:.17g}" fullinertia="{_vec(full)}"/>'


def joint_name(axis: int) -> str:
    """Name of the hinge for q[axis]: ``u{j}_a{a}`` with axis = 2 j + a."""
    return f"u{axis // 2}_a{axis % 2}"


def link_name(k: int) -> str:
    return f"link{k}"


TIP_SITE = "tip"


#: Joint-limit impedance (MuJoCo solimp: d0, d_width, width in rad); see the module docstring.
LIMIT_SOLIMP = (0.95, 0.99, 0.001)


def build_mjcf(arm: ArmModel, timestep_s: float = 0.002, integrator: str = "implicitfast") -> str:
    """The complete MJCF document for one arm."""
    morph = arm.morph
    F = arm.chain.home_frames
    axis0, pivot0 = arm.chain.axis0, arm.chain.pivot0
    damping, friction, armature = morph.joint_damping, morph.joint_friction, morph.joint_armature
    qmin, qmax = morph.q_min, morph.q_max
    lines = [
        f'<mujoco model="{morph.name}">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{timestep_s:.17g}" integrator="{integrator}" '
        f'gravity="{_vec(morph.gravity_m_s2)}">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <worldbody>",
    ]
    indent = "    "
    closers = []
    for k, link in enumerate(morph.links):
        rel = F[0] if k == 0 else np.linalg.inv(F[k - 1]) @ F[k]
        quat_wxyz = np.roll(rotation_to_quaternion_xyzw(rel[:3, :3]), 1)  # MJCF wants w first
        lines.append(f'{indent}<body name="{link_name(k)}" pos="{_vec(rel[:3, 3])}" '
                     f'quat="{_vec(quat_wxyz)}">')
        lines.append(f"{indent}  {_inertial(link)}")
        if k > 0:
            Rk, ok = F[k][:3, :3], F[k][:3, 3]
            for a in (0, 1):
                i = 2 * (k - 1) + a
                lines.append(
                    f'{indent}  <joint name="{joint_name(i)}" type="hinge" '
                    f'pos="{_vec(Rk.T @ (pivot0[i] - ok))}" '
                    f'axis="{_vec(Rk.T @ axis0[i])}" range="{qmin[i]:.17g} {qmax[i]:.17g}" '
                    f'damping="{damping[i]:.17g}" frictionloss="{friction[i]:.17g}" '
                    f'armature="{armature[i]:.17g}" solreflimit="{2.0 * timestep_s:.17g} 1" '
                    f'solimplimit="{_vec(LIMIT_SOLIMP)}"/>')
        lines.append(
            f'{indent}  <geom type="capsule" fromto="0 0 0 0 0 {-link.length_m:.17g}" '
            f'size="{link.radius_m:.17g}" contype="0" conaffinity="0" mass="0" rgba="0.6 0.6 0.7 1"/>')
        if k == len(morph.links) - 1:
            tip_local = F[k][:3, :3].T @ (arm.chain.tip0 - F[k][:3, 3])
            lines.append(f'{indent}  <site name="{TIP_SITE}" pos="{_vec(tip_local)}" size="0.01"/>')
        closers.append(f"{indent}</body>")
        indent += "  "
    lines += reversed(closers)
    lines += ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines) + "\n"
