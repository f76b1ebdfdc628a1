"""The static pose-to-pose benchmark (paper Table I): N random transitions, both pipelines, per-metric means.

A transition draws two gravity-equilibrium states from one seeded generator: the target (its posture
fixes x* and C_x* and is then discarded) and the start (posture and leading pressures both solvers
begin from). Per-transition records are kept so the plots and tests can look inside the means.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from experiments.ic_solvers import Score, Solution, SolverConfig, Target, global_solve, iterative_solve, score
from experiments.sampling import sample_equilibrium
from host.controller import compliance_error
from host.model import ArmModel


@dataclass
class TransitionResult:
    target: Target
    start_error: float  # compliance error of the start state against the target
    iterative: Solution
    iterative_score: Score
    global_: Solution
    global_score: Score


@dataclass
class BenchmarkResult:
    arm: str
    seed: int
    cfg: SolverConfig
    posture_spread: float
    transitions: list[TransitionResult]

    def summary(self) -> dict[str, object]:
        """The JSON object of ``umarm ic-benchmark --json`` (means over the transitions)."""
        it = self._means("iterative")
        gl = self._means("global_")
        return {
            "arm": self.arm,
            "seed": self.seed,
            "transitions": len(self.transitions),
            "iterative": it,
            "global": gl,
            "time_ratio": it["solve_time_ms"] / gl["solve_time_ms"],
            # compliance errors are fractions (0.05 = 5 %), as in every summary.json; the table prints %
            "start_compliance_error_mean": float(np.mean([t.start_error for t in self.transitions])),
            "settings": {
                "max_steps": self.cfg.max_steps, "tol_x_m": self.cfg.tol_x_m, "tol_c": self.cfg.tol_c,
                "tol_e": self.cfg.tol_e, "de_maxiter": self.cfg.de_maxiter, "de_popsize": self.cfg.de_popsize,
                "de_tol": self.cfg.de_tol, "pressure_margin": self.cfg.ic.margin,
                "posture_spread": self.posture_spread,
                "compliance_error": "||vec(C_x - C_x*)|| / ||vec(C_x*)||, vec = [C00,C11,C22,C10,C20,C21]",
            },
        }

    def _means(self, which: str) -> dict[str, float]:
        sols = [getattr(t, which) for t in self.transitions]
        scores = [getattr(t, which.rstrip("_") + "_score") for t in self.transitions]
        out = {
            "compliance_error_mean": float(np.mean([s.compliance_error for s in scores])),
            "compliance_error_median": float(np.median([s.compliance_error for s in scores])),
            "solve_time_ms": 1e3 * float(np.mean([s.solve_time_s for s in sols])),
            "solve_time_ms_median": 1e3 * float(np.median([s.solve_time_s for s in sols])),
            "energy_J": float(np.mean([s.energy_J for s in scores])),
            "position_error_mm": 1e3 * float(np.mean([s.position_error_m for s in scores])),
            "steps": float(np.mean([s.steps for s in sols])),
            "feasible_fraction": float(np.mean([s.feasible for s in scores])),
            "stable_fraction": float(np.mean([s.stable for s in scores])),
        }
        if which == "iterative":  # wall time per model evaluation + IK step + IC step
            evaluations = float(np.sum([s.steps + 1 for s in sols]))
            out["time_per_iteration_ms"] = 1e3 * float(np.sum([s.solve_time_s for s in sols])) / evaluations
        return out


def run_benchmark(arm: ArmModel, transitions: int, seed: int, cfg: SolverConfig | None = None,
                  posture_spread: float = 0.4,
                  progress: Callable[[int, int], None] | None = None) -> BenchmarkResult:
    """``posture_spread``: the postures of both states come from this fraction of the joint-limit box
    (the paper does not state its spread; the compliance error floor grows with it, see
    docs/experiments.md)."""
    cfg = cfg or SolverConfig()
    out: list[TransitionResult] = []
    for k, (start_q, start_p, target) in enumerate(draw_transitions(arm, transitions, seed, cfg,
                                                                    posture_spread)):
        start_err = _start_error(arm, start_q, start_p, target)
        it = iterative_solve(arm, start_q, arm.leading(start_p), target, cfg)
        gl = global_solve(arm, start_q, target, cfg, seed=seed * 100_003 + k)
        out.append(TransitionResult(target, start_err, it, score(arm, it, target), gl,
                                    score(arm, gl, target)))
        if progress is not None:
            progress(k + 1, transitions)
    return BenchmarkResult(arm.morph.name, seed, cfg, posture_spread, out)


def draw_transitions(arm: ArmModel, n: int, seed: int, cfg: SolverConfig,
                     posture_spread: float) -> list[tuple[np.ndarray, np.ndarray, Target]]:
    """(start q, start p, target) of each transition, from one seeded generator: the target state (its
    posture fixes x* and C_x* and is then discarded), then the start. Every study of these solvers draws
    here, so the same seed means the same transitions."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        tgt = sample_equilibrium(arm, rng, cfg.ic.margin, posture_spread)
        start = sample_equilibrium(arm, rng, cfg.ic.margin, posture_spread)
        st = arm.evaluate(tgt.q, tgt.p, gravity=True)
        out.append((start.q, start.p, Target(x=st.tip, C=st.C_x)))
    return out


def _start_error(arm: ArmModel, q: np.ndarray, p: np.ndarray, target: Target) -> float:
    return compliance_error(arm.task_compliance(q, p, gravity=True), target.C, np.ones(6))
