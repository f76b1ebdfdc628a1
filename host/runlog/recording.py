"""The rerun ``.rrd`` recording of a run: skeleton, target and achieved compliance ellipsoids at the tip,
tip target and path, pressures and timing.

Sampled every ``every`` cycles (default 5, 30 Hz at 150 Hz): the recording is for people, who do not
need every cycle (the CSV state log has them all). rerun is imported lazily so ``umarm --help`` and the
tests that do not record stay fast.

Columns, not log calls: the samples go into numpy buffers of ``ROWS_PER_CHUNK`` rows and reach rerun
as one ``send_columns`` chunk per entity (rerun's own advice for time series). Why: with one ``log``
call per entity and sample, the host's memory grew for as long as the recording stayed open, released
only at ``disconnect`` -- 7.8 MB per simulated minute in the soak with rerun's default 200 ms batcher
flush (many small chunks, each indexed by the file sink until the footer is written), still about
1 MB a minute with the batcher flushing every 300 rows; the same entities sent as columns stay flat
(standalone, 11 simulated minutes of the 11 entities: 118.5 -> 119.6 MB). Sending a full buffer costs
about 6 ms, most of a 6.7 ms cycle, so its entities go out one per recorded sample over the next
samples (about 1 ms each), and whatever is buffered or pending goes out at ``close``, which every exit
path of the host calls. Entities, timelines (``cycle``, ``time``), rows and values are those the log
calls wrote.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from host.controller.core import StepOutput
from host.geometry import compliance_ellipsoid

ELLIPSOID_SCALE_M_PER_M_PER_N = 0.5  # 0.1 m/N compliance drawn as a 5 cm semi-axis
ROWS_PER_CHUNK = 300  # samples per entity and chunk: 10 s of a 150 Hz run at every = 5
REFERENCE_RGB = (120, 120, 255)
MEASURED_RGB = (255, 160, 40)
TIP_TARGET_RGB = (40, 200, 40)
TIP_TARGET_RADIUS_M = 0.006
ELLIPSOID_RGBA = {"target": (40, 200, 40, 90), "achieved": (255, 80, 80, 90)}
SCALARS = ("timing/compute_us", "timing/lateness_us", "energy/system_j")


class _Buffer:
    """``ROWS_PER_CHUNK`` samples of every entity; ``points`` = skeleton points (links + tip)."""

    def __init__(self, points: int) -> None:
        n = ROWS_PER_CHUNK
        self.n = 0
        self.cycle = np.zeros(n, np.int64)
        self.t = np.zeros(n)
        self.reference = np.zeros((n, points, 3))
        self.measured = np.zeros((n, points, 3))
        self.has_measured = np.zeros(n, bool)
        self.tip_target = np.zeros((n, 3))
        self.centre = np.zeros((n, 3))
        self.half = {name: np.zeros((n, 3)) for name in ELLIPSOID_RGBA}
        self.quat = {name: np.zeros((n, 4)) for name in ELLIPSOID_RGBA}
        self.p_meas_kpa = np.zeros((n, 24))
        self.p_cmd_kpa = np.zeros((n, 24))
        self.scalars = np.zeros((n, len(SCALARS)))


class Recording:
    def __init__(self, path: Path, every: int = 5) -> None:
        import rerun as rr

        self.rr = rr
        self.every = max(1, int(every))
        self.rec = rr.RecordingStream("umarm_host")
        self.rec.save(str(path))
        self.path = path
        self._closed = False
        self._buf: _Buffer | None = None
        self._pending: list[Callable[[], None]] = []  # sends of a full buffer, one per recorded sample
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
        if self._pending:
            self._pending.pop(0)()
        b = self._buf
        if b is None:
            b = self._buf = _Buffer(link_frames.shape[0] + 1)
        i = b.n
        b.cycle[i], b.t[i] = cycle, out.t
        b.reference[i, :-1], b.reference[i, -1] = link_frames[:, :3, 3], out.x_ref
        b.has_measured[i] = q_meas_frames is not None
        if q_meas_frames is not None:
            b.measured[i, :-1], b.measured[i, -1] = q_meas_frames[:, :3, 3], out.x
        b.tip_target[i], b.centre[i] = out.x_d, out.x
        for name, C in (("target", out.C_d),
                        ("achieved", out.C_meas if out.C_meas is not None else out.C_ref)):
            b.half[name][i], b.quat[name][i] = compliance_ellipsoid(C, ELLIPSOID_SCALE_M_PER_M_PER_N)
        b.p_meas_kpa[i] = p_meas_pa / 1e3
        b.p_cmd_kpa[i] = out.p_cmd / 1e3
        b.scalars[i] = (compute_us, lateness_us, out.energy_j)
        b.n += 1
        if b.n == ROWS_PER_CHUNK:
            self._pending.extend(self._sends(b))  # a new buffer takes the next samples
            self._buf = None

    def _sends(self, b: _Buffer) -> list[Callable[[], None]]:
        """One closure per entity sending the buffer's ``b.n`` rows as one chunk."""
        rr, rec, n = self.rr, self.rec, b.n

        def index(rows: Any) -> list[Any]:
            return [rr.TimeColumn("cycle", sequence=b.cycle[:n][rows]),
                    rr.TimeColumn("time", duration=b.t[:n][rows])]

        def send(entity: str, rows: Any, columns: Callable[[np.ndarray], Any]) -> Callable[[], None]:
            return lambda: rec.send_columns(entity, indexes=index(rows), columns=columns(rows))

        def strips(points: np.ndarray, rgb: tuple[int, ...]) -> Callable[[Any], Any]:
            def make(rows: Any) -> Any:
                pts = points[:n][rows]
                k = len(pts)
                cols = rr.LineStrips3D.columns(strips=pts, colors=np.tile(rgb, (k, 1)))
                return cols.partition(np.ones(k, int))
            return make

        def ellipsoid(name: str) -> Callable[[Any], Any]:
            return lambda rows: rr.Ellipsoids3D.columns(
                half_sizes=b.half[name][:n], centers=b.centre[:n], quaternions=b.quat[name][:n],
                colors=np.tile(ELLIPSOID_RGBA[name], (n, 1)))

        def pressures(p: np.ndarray) -> Callable[[Any], Any]:
            return lambda rows: rr.Scalars.columns(scalars=p[:n].reshape(-1)).partition(
                np.full(n, p.shape[1]))

        def scalar(j: int) -> Callable[[Any], Any]:
            return lambda rows: rr.Scalars.columns(scalars=b.scalars[:n, j])

        every = slice(None)
        sends = [send("arm/reference", every, strips(b.reference, REFERENCE_RGB))]
        if b.has_measured[:n].any():
            sends.append(send("arm/measured", b.has_measured[:n], strips(b.measured, MEASURED_RGB)))
        sends.append(send("arm/tip_target", every, lambda rows: rr.Points3D.columns(
            positions=b.tip_target[:n], radii=np.full(n, TIP_TARGET_RADIUS_M),
            colors=np.tile(TIP_TARGET_RGB, (n, 1)))))
        sends += [send(f"arm/compliance/{name}", every, ellipsoid(name)) for name in ELLIPSOID_RGBA]
        sends += [send("pressure/measured_kpa", every, pressures(b.p_meas_kpa)),
                  send("pressure/command_kpa", every, pressures(b.p_cmd_kpa))]
        sends += [send(entity, every, scalar(j)) for j, entity in enumerate(SCALARS)]
        return sends

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._buf is not None and self._buf.n:
                self._pending.extend(self._sends(self._buf))
            self._buf = None
            try:
                while self._pending:
                    self._pending.pop(0)()
            finally:
                self.rec.flush()
                self.rec.disconnect()  # writes the file's footer: a complete .rrd, not a legacy stream
