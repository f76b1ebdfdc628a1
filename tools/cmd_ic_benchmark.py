"""``umarm ic-benchmark``: the paper's static pose-to-pose inverse-compliance benchmark (Table I).

Iterative IK + IC (the host controller's own steps) against weighted-least-norm IK + differential
evolution, on random gravity-equilibrium transitions, both scored analytically. A counter goes to
stderr while it runs; ``--json`` prints one object; ``--plot DIR`` writes ``ic_benchmark.png``
(per-transition errors and energies, and the iterative solver's convergence). Maths in
``experiments.ic_benchmark``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from experiments.ic_benchmark import BenchmarkResult, run_benchmark
from experiments.ic_solvers import SolverConfig
from host.model import load_arm
from tools.argtypes import non_negative_int, positive_float, positive_int
from tools.plotting import add_plot_option, plot_folder, save_figure
from umarm_errors import UmarmError

# compliance error as a fraction (0.0654 = 6.54 %), the unit of every JSON figure; the table shows %
GOALS = {"iterative_compliance_error_max": 0.0654, "iterative_solve_time_ms_max": 5.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="baseline", help="baseline, s_curve or a morphology TOML path")
    parser.add_argument("--transitions", type=positive_int, default=200,
                        help="random transitions (default 200)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
    parser.add_argument("--posture-spread", type=positive_float, default=0.4,
                        help="postures drawn from this fraction of the joint-limit box (default 0.4)")
    parser.add_argument("--de-maxiter", type=positive_int, default=SolverConfig.de_maxiter,
                        help=f"differential evolution generations (default {SolverConfig.de_maxiter})")
    parser.add_argument("--de-popsize", type=positive_int, default=SolverConfig.de_popsize,
                        help=f"DE population multiplier, x12 members (default {SolverConfig.de_popsize})")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_plot_option(parser, "ic_benchmark.png",
                    "iterative convergence, per-transition compliance errors and energies")


def _check(args: argparse.Namespace) -> None:
    if args.transitions < 1:
        raise UmarmError(f"--transitions {args.transitions}: expected at least 1")
    if not 0.0 < args.posture_spread <= 1.0:
        raise UmarmError(f"--posture-spread {args.posture_spread}: expected a fraction in (0, 1]")
    if args.seed < 0:
        raise UmarmError(f"--seed {args.seed}: expected a non-negative integer")
    if args.de_maxiter < 1 or args.de_popsize < 1:
        raise UmarmError(f"--de-maxiter {args.de_maxiter} / --de-popsize {args.de_popsize}: expected >= 1")


def _progress(done: int, total: int) -> None:
    if sys.stderr.isatty() or done == total or done % 10 == 0:
        end = "\n" if done == total else ("\r" if sys.stderr.isatty() else "\n")
        print(f"ic-benchmark: transition {done}/{total}", end=end, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    _check(args)
    arm = load_arm(args.arm)
    if args.plot is not None:
        plot_folder(args.plot)  # before the benchmark, not after it
    cfg = replace(SolverConfig(), de_maxiter=args.de_maxiter, de_popsize=args.de_popsize)
    result = run_benchmark(arm, args.transitions, args.seed, cfg, args.posture_spread, _progress)
    out = result.summary()
    unmet = unmet_goals(out)
    out["goals"] = {**GOALS, "met": not unmet, "unmet": unmet}
    if args.plot is not None:
        out["plot"] = str(_plot(args.plot, result))
    if args.json:
        print(json.dumps(out))
    else:
        print(_table(out))
    return 1 if unmet else 0  # as bus-report, step-response and validate-compliance: CI can gate on it


def unmet_goals(out: dict) -> list[str]:
    """Each goal the iterative solver missed, with its figure and threshold (empty: all met); a NaN
    figure misses its goal."""
    it, gl = out["iterative"], out["global"]
    err_max, time_max = GOALS["iterative_compliance_error_max"], GOALS["iterative_solve_time_ms_max"]
    unmet = []
    if not it["compliance_error_mean"] <= err_max:
        unmet.append(f"compliance error {100 * it['compliance_error_mean']:.2f} % > {100 * err_max:g} %")
    if not it["solve_time_ms"] <= time_max:
        unmet.append(f"solve time {it['solve_time_ms']:.1f} ms > {time_max:g} ms")
    if not it["energy_J"] < gl["energy_J"]:
        unmet.append(f"energy {it['energy_J']:.1f} J >= global (DE) {gl['energy_J']:.1f} J")
    return unmet


def _table(out: dict) -> str:
    it, gl = out["iterative"], out["global"]
    rows = [
        ("compliance error (% rel., mean)", "compliance_error_mean", "%"),
        ("compliance error (% rel., median)", "compliance_error_median", "%"),
        ("solve time (ms, mean)", "solve_time_ms", ".1f"),
        ("solve time (ms, median)", "solve_time_ms_median", ".1f"),
        ("system energy (J)", "energy_J", ".1f"),
        ("position error (mm)", "position_error_mm", ".4f"),
        ("steps / DE generations", "steps", ".1f"),
        ("feasible fraction", "feasible_fraction", ".3f"),
        ("stable fraction (K_q > 0)", "stable_fraction", ".3f"),
    ]
    s = out["settings"]
    lines = [
        f"static IC benchmark, arm {out['arm']}, {out['transitions']} transitions, seed {out['seed']}, "
        f"posture spread {s['posture_spread']}, start error {100 * out['start_compliance_error_mean']:.1f} %",
        f"{'metric':36s} {'global (DE)':>12s} {'iterative':>12s}",
    ]
    def cell(v: float, fmt: str) -> str:
        return f"{100 * v:>12.2f}" if fmt == "%" else f"{v:>12{fmt}}"

    lines += [f"{label:36s} {cell(gl[key], fmt)} {cell(it[key], fmt)}" for label, key, fmt in rows]
    lines.append(f"iterative: {it['time_per_iteration_ms']:.3f} ms per iteration (model + IK + IC step)")
    lines.append(f"time ratio iterative / global: {out['time_ratio']:.3f}; DE maxiter {s['de_maxiter']}, "
                 f"popsize {s['de_popsize']} (x12)")
    unmet = out["goals"]["unmet"]
    lines.append(f"goals (iterative <= {100 * GOALS['iterative_compliance_error_max']:g} %, "
                 f"<= {GOALS['iterative_solve_time_ms_max']:g} ms, energy below global): "
                 + ("met" if not unmet else f"NOT met: {'; '.join(unmet)}"))
    if "plot" in out:
        lines.append(f"wrote {out['plot']}")
    return "\n".join(lines)


def _plot(folder: Path, result: BenchmarkResult) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_folder(folder)
    tr = result.transitions
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    for t in tr[:20]:
        ax.semilogy(100 * np.maximum(t.iterative.trace[:, 1], 1e-4), color="tab:blue", alpha=0.5)
    ax.set_xlabel("iteration [-]")
    ax.set_ylabel("relative compliance error [%]")
    ax.set_title(f"iterative IK + IC convergence (first {min(len(tr), 20)} transitions)")
    ax = axes[1]
    e_it = [100 * t.iterative_score.compliance_error for t in tr]
    e_gl = [100 * t.global_score.compliance_error for t in tr]
    top = max(max(e_it), max(e_gl), 1e-3)
    ax.scatter(e_gl, e_it, s=8, label="one transition")
    ax.plot([0, top], [0, top], "k--", lw=1, label="equal (below: iterative better)")
    ax.set_xlabel("global (DE) compliance error [%]")
    ax.set_ylabel("iterative compliance error [%]")
    ax.set_title("final compliance error per transition")
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[2]
    ax.scatter([t.global_score.energy_J for t in tr], [t.iterative_score.energy_J for t in tr], s=8,
               label="one transition")
    lo = min(min(t.global_score.energy_J for t in tr), min(t.iterative_score.energy_J for t in tr))
    hi = max(max(t.global_score.energy_J for t in tr), max(t.iterative_score.energy_J for t in tr))
    ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="equal (below: iterative lower)")
    ax.set_xlabel("global (DE) system energy [J]")
    ax.set_ylabel("iterative system energy [J]")
    ax.set_title("system energy Σ p_i V_i per transition")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, folder / "ic_benchmark.png")
