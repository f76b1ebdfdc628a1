"""The model evaluated once per cycle at the controller's reference state (q_d, u_d), fused.

``ArmModel.evaluate`` plus ``ArmModel.trailing_map`` would run the forward kinematics and the muscle
terms twice per cycle; this composes the same host.model pieces from one kinematic pass and one muscle
pass, which is what keeps the whole IK + IC + PID step under a millisecond. The tests check it against
``ArmModel.evaluate`` / ``trailing_pressures`` so the two cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model import actuation, compliance, mckibben
from host.model.arm import LEADING_MUSCLES, TRAILING_MUSCLES, ArmModel
from host.model.kinematics import tip_jacobian


@dataclass(frozen=True)
class ReferenceState:
    q: np.ndarray  # (12,)
    u: np.ndarray  # (12,) leading pressures, Pa
    p: np.ndarray  # (24,) equilibrium pressures (trailing from the torque balance), Pa, unclipped
    tip: np.ndarray  # (3,)
    J: np.ndarray  # (3, 12)
    C_x: np.ndarray  # (3, 3)
    c_vec: np.ndarray  # (6,)
    J_c: np.ndarray  # (6, 12)
    T_pairs: np.ndarray  # (12, 12) trailing = T_pairs u + t_offset
    t_offset: np.ndarray  # (12,)
    volumes: np.ndarray  # (24,) m³
    joint_energy: np.ndarray  # (12,) J
    link_frames: np.ndarray  # (7, 4, 4), for the skeleton in the logs


def evaluate_reference(arm: ArmModel, q: np.ndarray, u: np.ndarray, gravity: bool = True) -> ReferenceState:
    pose = arm.chain.pose(q)
    J = tip_jacobian(pose)
    terms = arm.act.terms(q)
    T, Ainv = actuation.trailing_map(terms)
    tau_other = arm.grav.torque(pose) if gravity else np.zeros(12)
    t_off = (-np.einsum("jab,jb->ja", Ainv, tau_other.reshape(6, 2))).reshape(-1)
    T_pairs = arm.block_diagonal(T)
    p = np.empty(24)
    p[LEADING_MUSCLES] = u
    p[TRAILING_MUSCLES] = T_pairs @ u + t_off
    K = arm.block_diagonal(actuation.stiffness_blocks(terms, p))
    if gravity:
        K += arm.grav.hessian(pose)
    _C_q, JC, C_x = compliance.task_compliance(J, K)
    G_tilde = actuation.reduced_stiffness_map(terms, T)
    J_c = compliance.compliance_jacobian(JC, G_tilde)
    V = mckibben.volume(terms.L, arm.act.B, arm.act.N).reshape(-1)
    return ReferenceState(
        q=q,
        u=u,
        p=p,
        tip=pose.tip,
        J=J,
        C_x=C_x,
        c_vec=compliance.vec_sym3(C_x),
        J_c=J_c,
        T_pairs=T_pairs,
        t_offset=t_off,
        volumes=V,
        joint_energy=(p * V).reshape(12, 2).sum(axis=1),
        link_frames=pose.link_frames,
    )
