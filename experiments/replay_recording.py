"""The rerun recording of a pressure-target replay: the recorded and the simulated arm side by side.

Why a recording beside the 12-panel PNG: the plot shows each joint on its own; the recording shows
where in the motion the two arms part (skeletons and tip paths in 3D) on the same time axis as the
joint curves and the tip distance. Joint angles and the tip distance go in as columns at every
recorded cycle; the 3D skeletons every ``every``-th cycle (default 5, 30 Hz at 150 Hz), which is
what a person scrubbing the timeline needs. I/O only: the points come from ``experiments.replay``.
rerun is imported lazily so the rest of the replay does not pay for it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments.replay import ReplayResult
from umarm_errors import UmarmError

RECORDED_RGB = [60, 120, 255]
SIMULATED_RGB = [255, 140, 30]


def write_replay_recording(path: Path, res: ReplayResult, recorded_pts: np.ndarray, simulated_pts: np.ndarray,
                           every: int = 5) -> Path:
    """Write ``path`` (.rrd). ``*_pts``: (m, 8, 3) link origins and tip per recorded sample."""
    import rerun as rr

    both = np.isfinite(res.q_simulated).all(axis=1) & np.isfinite(res.q_recorded).all(axis=1)
    idx = np.flatnonzero(np.isfinite(res.t) & both)
    if idx.size == 0:
        raise UmarmError("replay: no sample to record (no recorded cycle matched the simulation)")
    rec = rr.RecordingStream("umarm_replay")
    try:
        rec.save(str(path))
    except Exception as exc:  # rerun raises its own error types for an unwritable path
        raise UmarmError(f"{path}: cannot write the rerun recording ({exc})") from None
    try:
        t = res.t[idx]
        time_col = [rr.TimeColumn("time", duration=t)]
        for k in range(12):
            for name, q in (("recorded", res.q_recorded), ("simulated", res.q_simulated)):
                rec.send_columns(f"joints/q{k:02d}/{name}", indexes=time_col,
                                 columns=rr.Scalars.columns(scalars=q[idx, k]))
        tip_mm = 1e3 * np.linalg.norm(simulated_pts[idx, -1] - recorded_pts[idx, -1], axis=1)
        rec.send_columns("error/tip_distance_mm", indexes=time_col,
                         columns=rr.Scalars.columns(scalars=tip_mm))
        arms = (("recorded", recorded_pts, RECORDED_RGB), ("simulated", simulated_pts, SIMULATED_RGB))
        for name, pts, rgb in arms:
            rec.log(f"arm/path/{name}", rr.LineStrips3D([pts[idx, -1]], colors=[rgb]), static=True)
        for i in idx[:: max(1, int(every))]:
            rec.set_time("time", duration=float(res.t[i]))
            for name, pts, rgb in arms:
                rec.log(f"arm/{name}", rr.LineStrips3D([pts[i]], colors=[rgb]))
                rec.log(f"arm/tip/{name}", rr.Points3D([pts[i, -1]], radii=0.006, colors=[rgb]))
    finally:
        rec.flush()
        rec.disconnect()  # writes the file's footer: a complete .rrd, not a legacy stream
    return path
