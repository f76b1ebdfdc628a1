"""Reject a task whose tip path leaves the arm's reach, before any pressure is commanded.

Why a distance check and not a full IK feasibility test: it is exact for the outer boundary (the chain
cannot reach beyond its length from the first U-joint), costs nothing, and catches the common mistakes
(millimetres typed as metres, an absolute waypoint meant to be relative). Points inside the sphere the
joint limits exclude are left to the IK, which then tracks as close as it can.
"""

from __future__ import annotations

import numpy as np

from host.model.arm import ArmModel
from host.tasks.spec import Task
from umarm_errors import ConfigError

REACH_MARGIN = 1.0 + 1e-9  # the hanging start pose is the fully stretched chain itself


def check_reachable(task: Task, arm: ArmModel, origin: np.ndarray, samples: int = 2001) -> None:
    pivot = arm.joint_frames().origin[0]  # the first U-joint: the chain's fixed point
    first_link = float(np.linalg.norm(pivot - arm.morph.base_position_m))
    reach = (arm.morph.total_length_m - first_link) * REACH_MARGIN
    t = np.linspace(0.0, task.duration_s, samples)
    x = task.x_d(t, np.asarray(origin, float))
    d = np.linalg.norm(x - pivot, axis=1)
    k = int(np.argmax(d))
    if d[k] > reach:
        raise ConfigError(
            f"{task.source}: the tip target at t = {t[k]:.2f} s, {np.round(x[k], 4).tolist()} m, is "
            f"{d[k]:.3f} m from the first joint of arm {arm.morph.name!r}; expected at most its reach "
            f"{reach:.3f} m (check units and whether the waypoints should be relative)"
        )
