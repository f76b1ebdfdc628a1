"""``umarm validate-compliance``: the paper's simulated compliance validation on the MuJoCo plant.

Prints a per-case table (or ``--json``), optionally writes the paper-style figure (``--plot DIR`` writes
``compliance_validation.png`` into DIR, like every ``--plot`` of the CLI), and exits
1 when the mean relative error misses the goal (0.05), so CI can gate on it. The experiment itself is
``experiments.compliance_validation``; this module only parses, prints and plots.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tools.argtypes import non_negative_int, positive_float, positive_int
from tools.plotting import add_plot_option, plot_folder, save_figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="baseline", help="morphology name or TOML path (default baseline)")
    parser.add_argument("--cases", type=positive_int, default=5, help="random pressure targets (default 5)")
    parser.add_argument("--directions", type=positive_int, default=8,
                        help="tip-force directions per case (default 8)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the random targets (default 0)")
    parser.add_argument("--source", choices=("regulators", "ideal"), default="regulators",
                        help="who holds the pressures: the 24 node emulators' regulators over the DBC "
                             "(default, ~1.5 min for 5 x 8) or ideal pressure sources (~10 s)")
    parser.add_argument("--displacement-mm", type=positive_float, default=None,
                        help="largest model displacement of a case's force set (default 3 mm with ideal "
                             "sources, 10 mm with regulators)")
    parser.add_argument("--mismatch", metavar="PRESET[:SEED][,NAME=VALUE...]",
                        help="validate on an arm built to tolerance (plant.mismatch presets: nominal, "
                             "realistic): the model stays nominal, as the real arm's would")
    parser.add_argument("--json", action="store_true", help="print the full result as JSON")
    add_plot_option(parser, "compliance_validation.png",
                    "per case: model vs simulated tip displacements in the force plane")


def _config(args: argparse.Namespace):
    from experiments.compliance_validation import ValidationConfig

    extra: dict[str, object] = {} if args.displacement_mm is None else {
        "displacement_m": args.displacement_mm * 1e-3}
    if args.mismatch is not None:
        from plant.mismatch import parse_mismatch_option

        extra["mismatch"] = parse_mismatch_option(args.mismatch)
    return ValidationConfig.for_source(args.source, cases=args.cases, directions=args.directions,
                                       seed=args.seed, **extra)


def run(args: argparse.Namespace) -> int:
    from experiments.compliance_validation import run_validation
    from host.model import load_arm

    cfg = _config(args)
    arm = load_arm(args.arm)
    if args.plot is not None:
        plot_folder(args.plot)  # before minutes of simulation, not after them

    def progress(k: int, case) -> None:
        if not args.json:
            print(f"case {k + 1}/{cfg.cases}: settled in {case.settle_time_s:5.1f} s simulated, "
                  f"mean relative error {case.mean_relative_error:.4f} over {len(case.directions)} "
                  "directions", flush=True)

    result = run_validation(arm, cfg, progress)
    plot = None if args.plot is None else _plot(result, args.plot)
    if args.json:
        json.dump(result.to_dict(), sys.stdout, indent=1)
        print()
    else:
        verdict = "meets" if result.passed else "MISSES"
        plant = "nominal plant" if result.plant == "nominal" else (
            f"plant built to tolerance ({result.plant['preset']}, seed {result.plant['seed']})")
        print(f"{result.arm}, {plant}, {result.source} pressures: mean relative error "
              f"{result.mean_relative_error:.4f} (max {result.max_relative_error:.4f}), {verdict} the goal "
              f"<= {result.goal}")
        unsettled = [k + 1 for k, c in enumerate(result.cases) if not c.settled]
        if unsettled:
            print(f"note: in case(s) {unsettled} a settle hit the time limit (regulator ripple); their "
                  "displacements are the averages at that time")
        if plot is not None:
            print(f"figure written to {plot}")
    return 0 if result.passed else 1


PLOT_FILE = "compliance_validation.png"


def _plot(result, folder: Path) -> Path:
    """One panel per case in the force plane spanned by e1, e2: the model's two most compliant principal
    directions (the forces lie in that plane). Model displacement C_x f (circles, with the ellipse it
    traces for the case's force magnitude) against the simulated one (crosses), the error as a segment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.lines import Line2D

    n = len(result.cases)
    cols = min(n, 5)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.9 * rows + 1.0), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for k, (ax, case) in enumerate(zip(axes.flat, result.cases, strict=False)):
        plane = np.array(case.plane) * 1e3  # rows e1, e2: project displacements (m) onto them, in mm
        sim = np.array([d.dx_sim_m for d in case.directions]) @ plane.T
        mod = np.array([d.dx_model_m for d in case.directions]) @ plane.T
        f = np.array([d.force_N for d in case.directions])
        # The model's ellipse in the force plane: principal compliances times the force magnitude.
        t = np.linspace(0, 2 * np.pi, 200)
        w1, w2 = case.principal_compliance_m_per_N[2], case.principal_compliance_m_per_N[1]
        fmag = float(np.linalg.norm(f[0]))
        ax.plot(1e3 * w1 * fmag * np.cos(t), 1e3 * w2 * fmag * np.sin(t), color="0.7", lw=1)
        for s, m in zip(sim, mod, strict=True):
            ax.plot([0, m[0]], [0, m[1]], color="tab:blue", lw=0.6)
            ax.plot([m[0], s[0]], [m[1], s[1]], color="k", lw=0.8)
        ax.scatter(mod[:, 0], mod[:, 1], marker="o", facecolors="none", edgecolors="tab:blue")
        ax.scatter(sim[:, 0], sim[:, 1], marker="x", color="tab:orange")
        ax.set_aspect("equal", adjustable="datalim")
        e1, e2 = (", ".join(f"{x:+.2f}" for x in e) for e in case.plane)
        ax.set_title(f"case {k + 1}: |f| = {fmag:.3g} N, mean error {case.mean_relative_error:.3f}\n"
                     f"e1 = ({e1}), e2 = ({e2})", fontsize=8)
        ax.set_xlabel("tip displacement along e1 [mm]", fontsize=8)
        ax.set_ylabel("tip displacement along e2 [mm]", fontsize=8)
        ax.tick_params(labelsize=7)
    handles = [Line2D([], [], color="0.7", lw=1),
               Line2D([], [], color="tab:blue", marker="o", markerfacecolor="none", lw=0.6),
               Line2D([], [], color="tab:orange", marker="x", ls="none"),
               Line2D([], [], color="k", lw=0.8)]
    labels = ["model ellipse: C_x f over all directions of f", "model displacement C_x f",
              "simulated displacement (MuJoCo)", "error (model to simulated)"]
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(f"simulated compliance validation ({result.arm}, {result.source} pressures): mean relative "
                 f"error {result.mean_relative_error:.4f}\n"
                 "e1, e2: the model's two most compliant principal directions of C_x (world frame); "
                 f"|f|: the constant tip force of a case, applied in {len(result.cases[0].directions)} "
                 "directions in the e1-e2 plane", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return save_figure(fig, folder / PLOT_FILE)
