"""Run metrics accumulated per cycle (tip error, compliance error, energy, timing) for summary.json.

Pure arithmetic kept out of the loggers (I/O code has no maths) and out of the controller (the figures
are about the measured arm, not the controller's reference).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from host.controller.core import StepOutput, compliance_error
from host.streaming import Moments


def headline(metrics: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """(the figures to report, whether they are the scored window's) from ``RunMetrics.summary()``: the
    scored window's, or the whole run's when the run stopped before that window began."""
    scored = bool(metrics["scored_cycles"])
    return (metrics if scored else metrics["whole_run"]), scored


class _Window:
    """The running sums of one window (the scored one, or the whole run)."""

    __slots__ = ("comp", "comp_ref", "energy", "pos")

    def __init__(self) -> None:
        self.pos, self.comp, self.comp_ref, self.energy = Moments(), Moments(), Moments(), Moments()

    def figures(self) -> dict[str, float | None]:
        rms, peak = self.pos.rms(), self.pos.peak()
        return {
            "tip_rmse_mm": None if rms is None else rms * 1e3,
            "tip_error_max_mm": None if peak is None else peak * 1e3,
            "compliance_error_mean": self.comp.mean(),
            "compliance_error_reference_mean": self.comp_ref.mean(),
            "system_energy_mean_j": self.energy.mean(),
        }


@dataclass
class RunMetrics:
    """The run's figures, each with one definition wherever it is shown (result line, summary.json,
    ``umarm compare``, the demo and ``umarm figure8``).

    The headline figures cover the task's scored window, t >= ``scored_from_s`` (``Task.scored_from_s``:
    the figure-8 after its settle and lead-in, as the paper scores it; every other task from t = 0);
    ``whole_run`` repeats them over every control cycle. Compliance error is a fraction (0.05 = 5 %).
    Running sums, not per-cycle lists (host.streaming): the memory is the same after an hour or a week.
    """

    scored_from_s: float = 0.0
    scored: _Window = field(default_factory=_Window)
    whole: _Window = field(default_factory=_Window)
    p_cmd_min_pa: float = np.inf
    p_cmd_max_pa: float = -np.inf

    def add(self, out: StepOutput, t_s: float) -> tuple[float, float | None]:
        """Record one cycle at task time ``t_s`` (``StepOutput.t``, the state log's ``t_s``).

        Returns (tip error m, compliance error or None) for the per-cycle log."""
        e = float(np.linalg.norm(out.x_d - out.x))
        ref = compliance_error(out.C_ref, out.C_d, out.weights)
        ce = None if out.C_meas is None else compliance_error(out.C_meas, out.C_d, out.weights)
        for w in (self.whole, self.scored) if t_s >= self.scored_from_s else (self.whole,):
            w.pos.add(e)
            w.energy.add(out.energy_j)
            w.comp_ref.add(ref)
            if ce is not None:
                w.comp.add(ce)
        self.p_cmd_min_pa = min(self.p_cmd_min_pa, float(out.p_cmd.min()))
        self.p_cmd_max_pa = max(self.p_cmd_max_pa, float(out.p_cmd.max()))
        return e, ce

    def summary(self) -> dict[str, Any]:
        n = self.whole.pos.count
        return {
            "control_cycles": n,
            "scored_from_s": self.scored_from_s,
            "scored_cycles": self.scored.pos.count,
            **self.scored.figures(),
            "whole_run": self.whole.figures(),
            "p_cmd_min_kpa": None if not n else self.p_cmd_min_pa / 1e3,
            "p_cmd_max_kpa": None if not n else self.p_cmd_max_pa / 1e3,
        }
