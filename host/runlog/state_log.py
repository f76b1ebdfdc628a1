"""Per-cycle state log (CSV, one row per control cycle), flushed in blocks and on close.

CSV because every analysis tool reads it and a crash leaves every flushed row readable. Columns are
fixed by :data:`COLUMNS`; pressures in kPa, lengths in m, compliance vec entries in m/N.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from host.controller.core import StepOutput
from host.tasks.compliance import vec
from umarm_errors import UmarmError

AXES = [f"{n}{k}" for n in ("q", "q_d") for k in range(12)]
P = [f"{n}{i:02d}_kpa" for n in ("p", "p_cmd") for i in range(24)]
VEC = [f"{n}_{e}" for n in ("C_meas", "C_ref", "C_d") for e in ("00", "11", "22", "10", "20", "21")]
COLUMNS = (
    [
        "t_s",
        "cycle",
        "compute_us",
        "lateness_us",
        "profile",
        "ramp",
        "tip_err_mm",
        "compliance_err",
        "energy_j",
    ]
    + [f"{n}_{a}" for n in ("x", "x_d", "x_ref") for a in "xyz"]
    + AXES
    + P
    + VEC
)


class StateLog:
    def __init__(self, path: Path, flush_every: int = 150) -> None:
        self.path = path
        self._fh = path.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(COLUMNS)
        self.flush_every = flush_every
        self.rows = 0

    def write(
        self,
        out: StepOutput,
        q: np.ndarray,
        p_pa: np.ndarray,
        cycle: int,
        compute_us: float,
        lateness_us: float,
        tip_err_m: float,
        comp_err: float | None,
    ) -> None:
        c_meas = [""] * 6 if out.C_meas is None else [f"{v:.6g}" for v in vec(out.C_meas)]
        row = [
            f"{out.t:.6f}",
            cycle,
            f"{compute_us:.1f}",
            f"{lateness_us:.1f}",
            out.profile,
            f"{out.ramp:.3f}",
            f"{tip_err_m * 1e3:.4f}",
            "" if comp_err is None else f"{comp_err:.5f}",
            f"{out.energy_j:.3f}",
        ]
        # Python floats (.tolist()): formatting and dividing numpy scalars one by one cost twice as much
        # for the same digits (np.float64 formats as float does; the division is the same IEEE one).
        row += [f"{v:.6f}" for v in np.concatenate((out.x, out.x_d, out.x_ref, q, out.q_d)).tolist()]
        row += [f"{v / 1e3:.2f}" for v in np.concatenate((p_pa, out.p_cmd)).tolist()]
        row += c_meas + [f"{v:.6g}" for v in np.concatenate((vec(out.C_ref), vec(out.C_d))).tolist()]
        self._w.writerow(row)
        self.rows += 1
        if self.rows % self.flush_every == 0:
            self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()


def read_state_log(path: Path) -> list[dict[str, str]]:
    """The rows of a state log as written above, one dict per control cycle (the reader beside the writer,
    so every analysis reads the file one way). A missing file or an empty log is a UmarmError."""
    try:
        with Path(path).open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise UmarmError(f"{path}: cannot read the state log: {exc.strerror}") from None
    if not rows:
        raise UmarmError(f"{path}: no control cycles logged (the run stopped during start-up?)")
    return rows
