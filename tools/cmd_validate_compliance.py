"""``umarm validate-compliance``: the paper's simulated compliance validation on the MuJoCo plant.

Prints a per-case table (or ``--json``), optionally writes the paper-style figure (``--plot``), and exits
1 when the mean relative error misses the goal (0.05), so CI can gate on it. The experiment itself is
``plant.compliance_validation``; this module only parses, prints and plots.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from host.errors import UmarmError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="baseline", help="morphology name or TOML path (default baseline)")
    parser.add_argument("--cases", type=int, default=5, help="random pressure targets (default 5)")
    parser.add_argument("--directions", type=int, default=8, help="tip-force directions per case (default 8)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random targets (default 0)")
    parser.add_argument("--source", choices=("regulators", "ideal"), default="regulators",
                        help="who holds the pressures: the 24 node emulators' regulators over the DBC "
                             "(default, ~1.5 min for 5 x 8) or ideal pressure sources (~10 s)")
    parser.add_argument("--displacement-mm", type=float, default=None,
                        help="largest model displacement of a case's force set (default 3 mm with ideal "
                             "sources, 10 mm with regulators)")
    parser.add_argument("--json", action="store_true", help="print the full result as JSON")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="write the figure to this PNG file")


def _config(args: argparse.Namespace):
    from plant.compliance_validation import ValidationConfig

    extra = {} if args.displacement_mm is None else {"displacement_m": args.displacement_mm * 1e-3}
    return ValidationConfig.for_source(args.source, cases=args.cases, directions=args.directions,
                                       seed=args.seed, **extra)


def run(args: argparse.Namespace) -> int:
    from host.model import load_arm
    from plant.compliance_validation import run_validation

    cfg = _config(args)
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise UmarmError(f"--plot {args.plot}: expected a file name ending in .png")
    arm = load_arm(args.arm)

    def progress(k: int, case) -> None:
        if not args.json:
            print(f"case {k + 1}/{cfg.cases}: settled in {case.settle_time_s:5.1f} s simulated, "
                  f"mean relative error {case.mean_relative_error:.4f} over {len(case.directions)} "
                  "directions", flush=True)

    result = run_validation(arm, cfg, progress)
    if args.plot is not None:
        _plot(result, args.plot)
    if args.json:
        json.dump(result.to_dict(), sys.stdout, indent=1)
        print()
    else:
        verdict = "meets" if result.passed else "MISSES"
        print(f"{result.arm}, {result.source} pressures: mean relative error "
              f"{result.mean_relative_error:.4f} (max {result.max_relative_error:.4f}), {verdict} the goal "
              f"<= {result.goal}")
        unsettled = [k + 1 for k, c in enumerate(result.cases) if not c.settled]
        if unsettled:
            print(f"note: in case(s) {unsettled} a settle hit the time limit (regulator ripple); their "
                  "displacements are the averages at that time")
        if args.plot is not None:
            print(f"figure written to {args.plot}")
    return 0 if result.passed else 1


def _plot(result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(result.cases)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), squeeze=False)
    for k, (ax, case) in enumerate(zip(axes[0], result.cases, strict=True)):
        plane = np.array(case.plane) * 1e3  # project displacements (m) onto the force plane, in mm
        sim = np.array([d.dx_sim_m for d in case.directions]) @ plane.T
        mod = np.array([d.dx_model_m for d in case.directions]) @ plane.T
        f = np.array([d.force_N for d in case.directions])
        # The model's ellipse in the force plane: principal compliances times the force magnitude.
        t = np.linspace(0, 2 * np.pi, 200)
        w1, w2 = case.principal_compliance_m_per_N[2], case.principal_compliance_m_per_N[1]
        fmag = float(np.linalg.norm(f[0]))
        ax.plot(1e3 * w1 * fmag * np.cos(t), 1e3 * w2 * fmag * np.sin(t), color="0.7", lw=1,
                label="model ellipse")
        for s, m in zip(sim, mod, strict=True):
            ax.plot([0, m[0]], [0, m[1]], color="tab:blue", lw=0.6)
            ax.plot([m[0], s[0]], [m[1], s[1]], color="k", lw=0.8)
        ax.scatter(mod[:, 0], mod[:, 1], marker="o", facecolors="none", edgecolors="tab:blue",
                   label="model C_x f")
        ax.scatter(sim[:, 0], sim[:, 1], marker="x", color="tab:orange", label="simulated")
        ax.set_aspect("equal")
        ax.set_title(f"case {k + 1}: err {case.mean_relative_error:.3f}", fontsize=9)
        ax.set_xlabel("dx along e1 [mm]", fontsize=8)
        if k == 0:
            ax.set_ylabel("dx along e2 [mm]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"simulated compliance validation ({result.arm}, {result.source}): mean relative error "
                 f"{result.mean_relative_error:.4f}", fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=130)
    except OSError as exc:
        raise UmarmError(f"--plot {path}: cannot write the figure: {exc.strerror}") from exc
    finally:
        plt.close(fig)
