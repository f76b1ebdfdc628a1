"""The model evaluated once per cycle at the controller's reference state (q_d, u_d), fused.

``ArmModel.evaluate`` plus ``ArmModel.trailing_map`` would run the forward kinematics and the muscle
terms twice per cycle; this takes everything the cycle needs (the trailing map for the IC step, the
volumes for the energy loop, the link frames for the logs) from the model's one fused pass
(host/model/fused.py). tests/model/test_fused.py checks it against the model stated term by term and
tests/host/test_controller_lockstep.py against ``ArmModel.evaluate`` so they cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model.arm import ArmModel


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
    q = np.asarray(q, dtype=float)
    u = np.asarray(u, dtype=float)
    return ReferenceState(q, u, *arm.fused.reference_terms(q, u, gravity))
