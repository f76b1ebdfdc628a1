"""Chamber volumes for standalone runs, from the arm model (host.model's McKibben volume).

Why here and not in ``chamber``: loading an arm reads its morphology file (I/O), and the chamber
maths stays free of it. The plant computes the moving volumes itself; this only fixes the volume a
standalone fixed-volume chamber should have so standalone figures match the arm's muscles.
"""

from __future__ import annotations

import numpy as np

from node_emulator.config import NodeConfig


def standalone_volumes_ml(cfg: NodeConfig, q: np.ndarray | None = None) -> np.ndarray:
    """Per-node chamber volume (ml): muscle i = nn - 1 of ``[chamber] arm`` at joint angles ``q``
    (default q = 0), or ``default_volume_ml`` for every node when no arm is configured."""
    n = cfg.nodes.count
    if not cfg.chamber.arm:
        return np.full(n, cfg.chamber.default_volume_ml)
    from host.model.arm import load_arm  # the McKibben volume is the only thing taken from the model

    arm = load_arm(cfg.chamber.arm)
    return arm.muscle_volumes(np.zeros(12) if q is None else np.asarray(q, dtype=float)) * 1e6
