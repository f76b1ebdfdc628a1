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
from host.errors import UmarmError
from host.model import load_arm
from tools.plotting import plot_folder

GOALS = {"iterative_compliance_error_pct_max": 6.54, "iterative_solve_time_ms_max": 5.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="baseline", help="baseline, s_curve or a morphology TOML path")
    parser.add_argument("--transitions", type=int, default=200, help="random transitions (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--posture-spread", type=float, default=0.4,
                        help="postures drawn from this fraction of the joint-limit box (default 0.4)")
    parser.add_argument("--de-maxiter", type=int, default=SolverConfig.de_maxiter,
                        help=f"differential evolution generations (default {SolverConfig.de_maxiter})")
    parser.add_argument("--de-popsize", type=int, default=SolverConfig.de_popsize,
                        help=f"DE population multiplier, x12 members (default {SolverConfig.de_popsize})")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--plot", metavar="DIR", help="write ic_benchmark.png here")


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
    cfg = replace(SolverConfig(), de_maxiter=args.de_maxiter, de_popsize=args.de_popsize)
    result = run_benchmark(arm, args.transitions, args.seed, cfg, args.posture_spread, _progress)
    out = result.summary()
    it = out["iterative"]
    out["goals"] = {**GOALS, "met": bool(
        it["compliance_error_pct"] <= GOALS["iterative_compliance_error_pct_max"]  # type: ignore[index]
        and it["solve_time_ms"] <= GOALS["iterative_solve_time_ms_max"]  # type: ignore[index]
        and it["energy_J"] < out["global"]["energy_J"])}  # type: ignore[index]
    if args.plot:
        out["plot"] = str(_plot(Path(args.plot), result))
    if args.json:
        print(json.dumps(out))
        return 0
    print(_table(out))
    return 0


def _table(out: dict) -> str:
    it, gl = out["iterative"], out["global"]
    rows = [
        ("compliance error (% rel., mean)", "compliance_error_pct", ".2f"),
        ("compliance error (% rel., median)", "compliance_error_pct_median", ".2f"),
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
        f"posture spread {s['posture_spread']}, start error {out['start_compliance_error_pct']:.1f} %",
        f"{'metric':36s} {'global (DE)':>12s} {'iterative':>12s}",
    ]
    lines += [f"{label:36s} {gl[key]:>12{fmt}} {it[key]:>12{fmt}}" for label, key, fmt in rows]
    lines.append(f"iterative: {it['time_per_iteration_ms']:.3f} ms per iteration (model + IK + IC step)")
    lines.append(f"time ratio iterative / global: {out['time_ratio']:.3f}; DE maxiter {s['de_maxiter']}, "
                 f"popsize {s['de_popsize']} (x12)")
    lines.append(f"goals (iterative <= 6.54 %, <= 5 ms, energy below global): "
                 f"{'met' if out['goals']['met'] else 'NOT met'}")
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
    ax.set_xlabel("iteration")
    ax.set_ylabel("compliance error (%)")
    ax.set_title("iterative IK + IC convergence (first 20)")
    ax = axes[1]
    e_it = [100 * t.iterative_score.compliance_error for t in tr]
    e_gl = [100 * t.global_score.compliance_error for t in tr]
    top = max(max(e_it), max(e_gl), 1e-3)
    ax.scatter(e_gl, e_it, s=8)
    ax.plot([0, top], [0, top], "k--", lw=1)
    ax.set_xlabel("global (DE) error (%)")
    ax.set_ylabel("iterative error (%)")
    ax.set_title("final compliance error per transition")
    ax = axes[2]
    ax.scatter([t.global_score.energy_J for t in tr], [t.iterative_score.energy_J for t in tr], s=8)
    lo = min(min(t.global_score.energy_J for t in tr), min(t.iterative_score.energy_J for t in tr))
    hi = max(max(t.global_score.energy_J for t in tr), max(t.iterative_score.energy_J for t in tr))
    ax.plot([lo, hi], [lo, hi], "k--", lw=1)
    ax.set_xlabel("global energy (J)")
    ax.set_ylabel("iterative energy (J)")
    ax.set_title("system energy Σ pV per transition")
    fig.tight_layout()
    path = folder / "ic_benchmark.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
