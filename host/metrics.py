"""Run metrics accumulated per cycle (tip error, compliance error, energy, timing) for summary.json.

Pure arithmetic kept out of the loggers (I/O code has no maths) and out of the controller (the figures
are about the measured arm, not the controller's reference).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from host.controller.core import StepOutput, compliance_error


@dataclass
class RunMetrics:
    pos_err_m: list[float] = field(default_factory=list)
    comp_err: list[float] = field(default_factory=list)
    comp_err_ref: list[float] = field(default_factory=list)
    energy_j: list[float] = field(default_factory=list)
    p_cmd_min_pa: float = np.inf
    p_cmd_max_pa: float = -np.inf

    def add(self, out: StepOutput) -> tuple[float, float | None]:
        """Record one cycle; returns (tip error m, compliance error or None) for the per-cycle log."""
        e = float(np.linalg.norm(out.x_d - out.x))
        self.pos_err_m.append(e)
        self.energy_j.append(out.energy_j)
        self.comp_err_ref.append(compliance_error(out.C_ref, out.C_d, out.weights))
        ce = None
        if out.C_meas is not None:
            ce = compliance_error(out.C_meas, out.C_d, out.weights)
            self.comp_err.append(ce)
        self.p_cmd_min_pa = min(self.p_cmd_min_pa, float(out.p_cmd.min()))
        self.p_cmd_max_pa = max(self.p_cmd_max_pa, float(out.p_cmd.max()))
        return e, ce

    def summary(self) -> dict[str, float | int | None]:
        def stat(a: list[float], f) -> float | None:
            return float(f(np.asarray(a))) if a else None

        return {
            "control_cycles": len(self.pos_err_m),
            "tip_rmse_mm": stat(self.pos_err_m, lambda a: np.sqrt(np.mean(a * a)) * 1e3),
            "tip_error_max_mm": stat(self.pos_err_m, lambda a: a.max() * 1e3),
            "compliance_error_mean": stat(self.comp_err, np.mean),
            "compliance_error_reference_mean": stat(self.comp_err_ref, np.mean),
            "system_energy_mean_j": stat(self.energy_j, np.mean),
            "p_cmd_min_kpa": None if not self.pos_err_m else self.p_cmd_min_pa / 1e3,
            "p_cmd_max_kpa": None if not self.pos_err_m else self.p_cmd_max_pa / 1e3,
        }
