"""Table I as curves: compliance error and solve time against the posture spread, and the error-time
Pareto fronts of both solvers (iterative: its stopping tolerance; global: its DE generation cap).

Why curves: the paper's Table I is one point per solver, and two of its settings are not stated (how
far apart the postures are) or are a choice (when the iterative solver stops, how long DE may search).
The error floor grows with the spread for both solvers, and the time ratio moves with the stopping
rule, so a single ratio says little without the curve it sits on. Every point of a front solves the same
transitions (one seeded draw), so the points differ only in the setting.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from experiments.ic_benchmark import draw_transitions, run_benchmark
from experiments.ic_solvers import SolverConfig, global_solve, iterative_solve, score
from host.model import ArmModel

SPREADS = (0.1, 0.2, 0.3, 0.4, 0.5)
# iterative stopping tolerance: per-step compliance-error improvement (and energy change) to stop below
TOLERANCES = (0.05, 0.02, 0.01, 5e-3, 2e-3, 1e-3, 5e-4)
DE_ITERATIONS = (5, 10, 20, 40, 60, 120, 200)
# the paper's Table I (200 transitions): compliance error (fraction) and mean solve time (ms)
PAPER = {"iterative": {"compliance_error": 0.0654, "solve_time_ms": 55.6},
         "global": {"compliance_error": 0.0113, "solve_time_ms": 301.1}}


@dataclass(frozen=True)
class CurvePoint:
    setting: float
    compliance_error: float  # mean over the transitions, fraction
    solve_time_ms: float  # mean


@dataclass
class Tradeoff:
    arm: str
    transitions: int
    seed: int
    spread: dict[str, list[CurvePoint]]  # "iterative"/"global": one point per posture spread
    front: dict[str, list[CurvePoint]]  # "iterative": per tolerance, "global": per DE generation cap
    front_spread: float

    def to_dict(self) -> dict[str, object]:
        def pts(points: list[CurvePoint], name: str) -> list[dict[str, float]]:
            return [{name: p.setting, "compliance_error_mean": p.compliance_error,
                     "solve_time_ms": p.solve_time_ms} for p in points]

        return {"arm": self.arm, "transitions": self.transitions, "seed": self.seed,
                "against_spread": {k: pts(v, "posture_spread") for k, v in self.spread.items()},
                "front_posture_spread": self.front_spread,
                "front": {"iterative": pts(self.front["iterative"], "tol_c"),
                          "global": pts(self.front["global"], "de_maxiter")},
                "paper": PAPER}


def _mean_point(setting: float, scores: list[float], times: list[float]) -> CurvePoint:
    return CurvePoint(setting, float(np.mean(scores)), 1e3 * float(np.mean(times)))


def run_tradeoff(arm: ArmModel, transitions: int = 30, seed: int = 0, cfg: SolverConfig | None = None,
                 spreads: Sequence[float] = SPREADS, tolerances: Sequence[float] = TOLERANCES,
                 de_iterations: Sequence[float] = DE_ITERATIONS, front_spread: float = 0.4,
                 progress: Callable[[str], None] | None = None) -> Tradeoff:
    cfg = cfg or SolverConfig()
    # one untimed solve each first: the compiled kernels load (or compile) on first use, which would
    # otherwise land in the first point's mean
    q, p, target = draw_transitions(arm, 1, seed, cfg, front_spread)[0]
    iterative_solve(arm, q, arm.leading(p), target, cfg)
    global_solve(arm, q, target, replace(cfg, de_maxiter=2), seed=seed)
    spread_curves: dict[str, list[CurvePoint]] = {"iterative": [], "global": []}
    for s in spreads:
        res = run_benchmark(arm, transitions, seed, cfg, s).summary()
        for name in ("iterative", "global"):
            m = res[name]
            spread_curves[name].append(CurvePoint(s, m["compliance_error_mean"], m["solve_time_ms"]))  # type: ignore[index]
        if progress is not None:
            progress(f"posture spread {s:g} done")
    problems = draw_transitions(arm, transitions, seed, cfg, front_spread)
    fronts: dict[str, list[CurvePoint]] = {"iterative": [], "global": []}
    for tol in tolerances:
        c = replace(cfg, tol_c=tol, tol_e=tol)
        errs, times = [], []
        for q, p, target in problems:
            sol = iterative_solve(arm, q, arm.leading(p), target, c)
            errs.append(score(arm, sol, target).compliance_error)
            times.append(sol.solve_time_s)
        fronts["iterative"].append(_mean_point(tol, errs, times))
        if progress is not None:
            progress(f"iterative tolerance {tol:g} done")
    for it in de_iterations:
        c = replace(cfg, de_maxiter=int(it))
        errs, times = [], []
        for k, (q, _p, target) in enumerate(problems):
            sol = global_solve(arm, q, target, c, seed=seed * 100_003 + k)
            errs.append(score(arm, sol, target).compliance_error)
            times.append(sol.solve_time_s)
        fronts["global"].append(_mean_point(float(it), errs, times))
        if progress is not None:
            progress(f"DE {int(it)} generations done")
    return Tradeoff(arm.morph.name, transitions, seed, spread_curves, fronts, front_spread)
