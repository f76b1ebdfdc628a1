"""The rerun ``.rrd`` recording of a run: skeleton, target and achieved compliance ellipsoids at the tip,
tip target and path, pressures and timing.

Logged every ``every`` cycles (default 5, 30 Hz at 150 Hz): a rerun log call costs tens of microseconds
and the recording is for people, who do not need every cycle (the CSV state log has them all).
rerun is imported lazily so ``umarm --help`` and the tests that do not record stay fast.

Chunking: rerun's batcher turns the rows logged between two flushes into one chunk per entity, and its
default flush is every 200 ms of wall time. The file sink keeps an index entry for every chunk it wrote
(the ``.rrd`` footer's manifest, written at ``disconnect``), so with the default a long run's memory grew
with its wall time: a virtual-time soak logs a few rows per entity per flush and grew 7.8 MB per
simulated minute (benchmarks/soak.py, docs/hil.md), released only when the recording closed. Flushing
by row count instead (``ROWS_PER_CHUNK`` samples per entity, 10 s of a 150 Hz run at ``every`` = 5)
makes the number of chunks a function of the run's length alone, the same in real and virtual time,
and a few hundred times smaller; the logged rows, entities and timelines are unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from host.controller.core import StepOutput
from host.geometry import compliance_ellipsoid

ELLIPSOID_SCALE_M_PER_M_PER_N = 0.5  # 0.1 m/N compliance drawn as a 5 cm semi-axis
ROWS_PER_CHUNK = 300  # samples per entity and chunk (see the module docstring)
# A backstop only: a run logging slower than ROWS_PER_CHUNK per minute still reaches the file within one.
FLUSH_TICK_S = 60.0
FLUSH_BYTES = 8 << 20  # above one chunk of the largest entity (300 skeletons: ~30 kB), a guard only


class Recording:
    def __init__(self, path: Path, every: int = 5) -> None:
        from datetime import timedelta

        import rerun as rr

        self.rr = rr
        self.every = max(1, int(every))
        batcher = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=FLUSH_TICK_S),
                                        flush_num_bytes=FLUSH_BYTES, flush_num_rows=ROWS_PER_CHUNK)
        self.rec = rr.RecordingStream("umarm_host", batcher_config=batcher)
        self.rec.save(str(path))
        self.path = path
        self._closed = False
        self._warm_up()

    def _warm_up(self) -> None:
        """The first log call of each archetype costs ~25 ms (lazy setup inside rerun): pay it here,
        before the control loop starts, with static entities, so the first cycles keep their deadlines."""
        rr, rec = self.rr, self.rec
        z = np.zeros((1, 3))
        rec.log("setup/origin", rr.Points3D(z, radii=0.004), static=True)
        rec.log("setup/axes", rr.LineStrips3D([np.vstack([z, [[0.1, 0.0, 0.0]]])]), static=True)
        rec.log(
            "setup/unit",
            rr.Ellipsoids3D(half_sizes=[[0.01] * 3], centers=z, quaternions=[[0, 0, 0, 1]]),
            static=True,
        )
        rec.log("setup/zero", rr.Scalars([0.0]), static=True)

    def log(
        self,
        cycle: int,
        out: StepOutput,
        link_frames: np.ndarray,
        q_meas_frames: np.ndarray | None,
        compute_us: float,
        lateness_us: float,
        p_meas_pa: np.ndarray,
    ) -> None:
        if self._closed or cycle % self.every:
            return
        rr, rec = self.rr, self.rec
        rec.set_time("cycle", sequence=cycle)
        rec.set_time("time", duration=out.t)
        skeleton = np.vstack([link_frames[:, :3, 3], out.x_ref[None, :]])
        rec.log("arm/reference", rr.LineStrips3D([skeleton], colors=[[120, 120, 255]]))
        if q_meas_frames is not None:
            meas = np.vstack([q_meas_frames[:, :3, 3], out.x[None, :]])
            rec.log("arm/measured", rr.LineStrips3D([meas], colors=[[255, 160, 40]]))
        rec.log("arm/tip_target", rr.Points3D([out.x_d], radii=0.006, colors=[[40, 200, 40]]))
        for name, C, color in (
            ("target", out.C_d, [40, 200, 40, 90]),
            ("achieved", out.C_meas if out.C_meas is not None else out.C_ref, [255, 80, 80, 90]),
        ):
            half, quat = compliance_ellipsoid(C, ELLIPSOID_SCALE_M_PER_M_PER_N)
            rec.log(
                f"arm/compliance/{name}",
                rr.Ellipsoids3D(half_sizes=[half], centers=[out.x], quaternions=[quat], colors=[color]),
            )
        rec.log("pressure/measured_kpa", rr.Scalars(p_meas_pa / 1e3))
        rec.log("pressure/command_kpa", rr.Scalars(out.p_cmd / 1e3))
        rec.log("timing/compute_us", rr.Scalars([compute_us]))
        rec.log("timing/lateness_us", rr.Scalars([lateness_us]))
        rec.log("energy/system_j", rr.Scalars([out.energy_j]))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.rec.flush()
            self.rec.disconnect()  # writes the file's footer: a complete .rrd, not a legacy stream
