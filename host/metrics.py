"""Run metrics accumulated per cycle (tip error, compliance error, energy, timing) for summary.json.

Pure arithmetic kept out of the loggers (I/O code has no maths) and out of the controller (the figures
are about the measured arm, not the controller's reference).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from host.controller.core import StepOutput, compliance_error


def headline(metrics: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """(the figures to report, whether they are the scored window's) from ``RunMetrics.summary()``: the
    scored window's, or the whole run's when the run stopped before that window began."""
    scored = bool(metrics["scored_cycles"])
    return (metrics if scored else metrics["whole_run"]), scored


@dataclass
class RunMetrics:
    """The run's figures, each with one definition wherever it is shown (result line, summary.json,
    ``umarm compare``, the demo and ``umarm figure8``).

    The headline figures cover the task's scored window, t >= ``scored_from_s`` (``Task.scored_from_s``:
    the figure-8 after its settle and lead-in, as the paper scores it; every other task from t = 0);
    ``whole_run`` repeats them over every control cycle. Compliance error is a fraction (0.05 = 5 %).
    """

    scored_from_s: float = 0.0
    t_s: list[float] = field(default_factory=list)
    pos_err_m: list[float] = field(default_factory=list)
    comp_t_s: list[float] = field(default_factory=list)
    comp_err: list[float] = field(default_factory=list)
    comp_err_ref: list[float] = field(default_factory=list)
    energy_j: list[float] = field(default_factory=list)
    p_cmd_min_pa: float = np.inf
    p_cmd_max_pa: float = -np.inf

    def add(self, out: StepOutput, t_s: float) -> tuple[float, float | None]:
        """Record one cycle at task time ``t_s`` (``StepOutput.t``, the state log's ``t_s``).

        Returns (tip error m, compliance error or None) for the per-cycle log."""
        e = float(np.linalg.norm(out.x_d - out.x))
        self.t_s.append(t_s)
        self.pos_err_m.append(e)
        self.energy_j.append(out.energy_j)
        self.comp_err_ref.append(compliance_error(out.C_ref, out.C_d, out.weights))
        ce = None
        if out.C_meas is not None:
            ce = compliance_error(out.C_meas, out.C_d, out.weights)
            self.comp_t_s.append(t_s)
            self.comp_err.append(ce)
        self.p_cmd_min_pa = min(self.p_cmd_min_pa, float(out.p_cmd.min()))
        self.p_cmd_max_pa = max(self.p_cmd_max_pa, float(out.p_cmd.max()))
        return e, ce

    def summary(self) -> dict[str, Any]:
        t, ct = np.asarray(self.t_s), np.asarray(self.comp_t_s)
        scored = t >= self.scored_from_s
        return {
            "control_cycles": len(self.pos_err_m),
            "scored_from_s": self.scored_from_s,
            "scored_cycles": int(scored.sum()),
            **self._figures(scored, ct >= self.scored_from_s),
            "whole_run": self._figures(np.ones(t.size, bool), np.ones(ct.size, bool)),
            "p_cmd_min_kpa": None if not self.pos_err_m else self.p_cmd_min_pa / 1e3,
            "p_cmd_max_kpa": None if not self.pos_err_m else self.p_cmd_max_pa / 1e3,
        }

    def _figures(self, cycles: np.ndarray, comp: np.ndarray) -> dict[str, float | None]:
        def stat(a: list[float], m: np.ndarray, f: Any) -> float | None:
            v = np.asarray(a)[m] if a else np.zeros(0)
            return float(f(v)) if v.size else None

        return {
            "tip_rmse_mm": stat(self.pos_err_m, cycles, lambda a: np.sqrt(np.mean(a * a)) * 1e3),
            "tip_error_max_mm": stat(self.pos_err_m, cycles, lambda a: a.max() * 1e3),
            "compliance_error_mean": stat(self.comp_err, comp, np.mean),
            "compliance_error_reference_mean": stat(self.comp_err_ref, cycles, np.mean),
            "system_energy_mean_j": stat(self.energy_j, cycles, np.mean),
        }
