"""``umarm ic-tradeoff``: the paper's Table I as curves (``experiments.ic_tradeoff``).

    umarm ic-tradeoff [--arm baseline] [--transitions 30] [--seed 0] [--json] [--plot DIR]

Error and mean solve time of both solvers against the posture spread (0.1..0.5 of the joint-limit box),
and at spread 0.4 each solver's error-time front: the iterative solver over its stopping tolerance
(0.05..5e-4 per step), differential evolution over its generation cap (5..200). The paper's Table I
point is drawn on both. Progress on stderr. ``--plot DIR`` writes ``ic_tradeoff.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tools.argtypes import non_negative_int, positive_int
from tools.plotting import add_plot_option, plot_folder, save_figure

FRONT_SETTING = {"iterative": "stopping tolerance", "global": "DE generations"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="baseline", help="baseline, s_curve or a morphology TOML path")
    parser.add_argument("--transitions", type=positive_int, default=30,
                        help="transitions per curve point, the same ones for every point (default 30)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_plot_option(parser, "ic_tradeoff.png", "error and time vs posture spread; error-time fronts")


def run(args: argparse.Namespace) -> int:
    from experiments.ic_tradeoff import run_tradeoff
    from host.model import load_arm

    arm = load_arm(args.arm)
    if args.plot is not None:
        plot_folder(args.plot)  # before the sweep, not after it
    result = run_tradeoff(arm, args.transitions, args.seed,
                          progress=lambda text: print(f"ic-tradeoff: {text}", file=sys.stderr, flush=True))
    out = result.to_dict()
    if args.plot is not None:
        out["plot"] = str(_plot(args.plot, out))
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"IC trade-off, arm {out['arm']}, {out['transitions']} transitions per point, seed {out['seed']}")
    print(f"{'posture spread':>15s} {'iterative %':>12s} {'ms':>8s} {'global %':>10s} {'ms':>8s}")
    for a, b in zip(out["against_spread"]["iterative"], out["against_spread"]["global"], strict=True):
        print(f"{a['posture_spread']:>15g} {100 * a['compliance_error_mean']:>12.2f} "
              f"{a['solve_time_ms']:>8.1f} {100 * b['compliance_error_mean']:>10.2f} "
              f"{b['solve_time_ms']:>8.1f}")
    print(f"fronts at posture spread {out['front_posture_spread']:g}:")
    for name, key in (("iterative", "tol_c"), ("global", "de_maxiter")):
        pts = ", ".join(f"{p[key]:g}: {100 * p['compliance_error_mean']:.2f} % in {p['solve_time_ms']:.1f} ms"
                        for p in out["front"][name])
        print(f"  {name} ({key}) {pts}")
    paper = out["paper"]
    it, gl = paper["iterative"], paper["global"]
    print(f"paper (Table I): iterative {100 * it['compliance_error']:.2f} % in {it['solve_time_ms']} ms, "
          f"global {100 * gl['compliance_error']:.2f} % in {gl['solve_time_ms']} ms")
    if "plot" in out:
        print(f"wrote {out['plot']}")
    return 0


def _plot(folder: Path, out: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a_err, a_time, a_front) = plt.subplots(1, 3, figsize=(16, 5))
    colors = {"iterative": "tab:blue", "global": "tab:orange"}
    for name, c in colors.items():
        pts = out["against_spread"][name]
        s = [p["posture_spread"] for p in pts]
        a_err.plot(s, [100 * p["compliance_error_mean"] for p in pts], "o-", color=c, label=name)
        a_time.plot(s, [p["solve_time_ms"] for p in pts], "o-", color=c, label=name)
        front = out["front"][name]
        a_front.plot([p["solve_time_ms"] for p in front], [100 * p["compliance_error_mean"] for p in front],
                     "o-", color=c, label=f"{name} front ({FRONT_SETTING[name]})")
        paper = out["paper"][name]
        a_err.axhline(100 * paper["compliance_error"], color=c, ls="--", lw=1,
                      label=f"paper {name} (spread not stated)")
        a_time.axhline(paper["solve_time_ms"], color=c, ls="--", lw=1, label=f"paper {name}")
        a_front.plot([paper["solve_time_ms"]], [100 * paper["compliance_error"]], "*", ms=14, color=c,
                     label=f"paper {name} (Table I)")
    spread = "posture spread [fraction of the joint-limit box]"
    a_err.set(xlabel=spread, ylabel="compliance error [% rel., mean]", title="(A) error vs posture spread")
    a_time.set(xlabel=spread, ylabel="solve time [ms, mean]",
               title="(B) solve time vs posture spread", yscale="log")
    a_front.set(xlabel="solve time [ms, mean]", ylabel="compliance error [% rel., mean]", xscale="log",
                title=f"(C) error-time fronts at spread {out['front_posture_spread']:g}")
    for ax in (a_err, a_time, a_front):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, folder / "ic_tradeoff.png")
