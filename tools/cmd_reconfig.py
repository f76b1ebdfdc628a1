"""``umarm reconfig``: the paper's reconfiguration study (Fig. 8), baseline vs S-curve at q = 0.

Prints, per arm, the most isotropic gravity-free-equilibrium pressures, the isotropy and the
principal stiffnesses; ``--plot DIR`` writes ``reconfig.png`` (rows: arms; columns: resting skeleton,
tip-compliance ellipsoid, front x-z and side y-z workspace sections). The numbers come from
``experiments.reconfig``; this module parses, prints and draws.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from experiments.reconfig import IsotropyStudy, Workspace, isotropy_study, sample_workspace
from host.model import ArmModel, load_arm
from tools.argtypes import non_negative_int, positive_int
from tools.plotting import add_plot_option, plot_folder, save_figure
from umarm_errors import UmarmError

# the straight stack, the paper's S-curve as this project reads it, and the variant tuned for isotropy
ARMS = ("baseline", "s_curve", "s_curve_tuned")
GOALS = {"baseline_isotropy_max": 0.05, "s_curve_isotropy_min": 0.85}
PAPER = {"baseline": {"isotropy": 0.0},
         "s_curve": {"isotropy": 0.88, "principal_stiffness_N_per_m": [12.8, 11.9, 11.2]}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_plot_option(parser, "reconfig.png", "per arm: skeleton, compliance ellipsoid, workspace sections")
    parser.add_argument("--samples", type=positive_int, default=8000,
                        help="random postures per arm for the workspace sections (default 8000)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="random seed (optimiser starts, workspace)")


def _report(study: IsotropyStudy, arm: ArmModel) -> dict[str, object]:
    return {
        "isotropy": study.isotropy,
        "principal_stiffness_N_per_m": study.principal_stiffness,
        "principal_compliance_m_per_N": study.principal_compliance.tolist(),
        "pressures_kPa": (study.p / 1e3).tolist(),
        "energy_J": study.energy_J,
        "equilibrium_residual_Nm": study.residual_Nm,
        "at_paper_stiffness": _at_paper_stiffness(study, arm),
    }


def _at_paper_stiffness(study: IsotropyStudy, arm: ArmModel) -> dict[str, object] | None:
    """The same pressure pattern scaled so its stiffest direction has the paper's 12.8 N/m, evaluated
    through the model: with gravity off the stiffness is linear in the pressures and isotropy does not
    change, so the stiffness level is the pressure level's, not the geometry's (None when singular)."""
    k = study.principal_stiffness
    if k[0] is None:
        return None
    scale = PAPER["s_curve"]["principal_stiffness_N_per_m"][0] / k[0]  # type: ignore[index]
    p = study.p * scale
    w = np.linalg.eigvalsh(arm.task_compliance(np.zeros(12), p, gravity=False))
    return {"pressure_scale": float(scale), "mean_pressure_kPa": float(p.mean() / 1e3),
            "principal_stiffness_N_per_m": [float(1.0 / c) for c in w],
            "isotropy": float(w[0] / w[-1]),
            "within_limits": bool(np.all(p >= arm.p_min - 1e-6) and np.all(p <= arm.p_max + 1e-6))}


def _stiff_text(k: list[float | None]) -> str:
    return ", ".join("inf (singular)" if x is None else f"{x:.2f}" for x in k)


def run(args: argparse.Namespace) -> int:
    if args.samples < 100:
        raise UmarmError(f"--samples {args.samples}: expected at least 100 postures")
    if args.seed < 0:
        raise UmarmError(f"--seed {args.seed}: expected a non-negative integer")
    if args.plot is not None:
        plot_folder(args.plot)  # before the study, not after it
    t0 = time.perf_counter()
    arms = {name: load_arm(name) for name in ARMS}
    studies = {name: isotropy_study(arm, args.seed) for name, arm in arms.items()}
    t_iso = time.perf_counter() - t0
    out: dict[str, object] = {name: _report(st, arms[name]) for name, st in studies.items()}
    out["paper"] = PAPER
    out["goals"] = {
        "baseline_isotropy_max": GOALS["baseline_isotropy_max"],
        "s_curve_isotropy_min": GOALS["s_curve_isotropy_min"],
        "met": bool(studies["baseline"].isotropy <= GOALS["baseline_isotropy_max"]
                    and studies["s_curve"].isotropy >= GOALS["s_curve_isotropy_min"]),
    }
    out["isotropy_solve_s"] = t_iso
    if args.plot is not None:
        rng = np.random.default_rng(args.seed)
        spaces = {name: sample_workspace(arm, args.samples, rng) for name, arm in arms.items()}
        out["plot"] = str(_plot(args.plot, arms, studies, spaces))
    met = bool(out["goals"]["met"])  # type: ignore[index]
    if args.json:
        print(json.dumps(out))
        return 0 if met else 1
    for name, st in studies.items():
        print(f"{name}: isotropy {st.isotropy:.3f}, "
              f"principal stiffness {_stiff_text(st.principal_stiffness)} N/m, "
              f"energy {st.energy_J:.0f} J, q = 0 residual {st.residual_Nm:.1e} N m")
        level = out[name]["at_paper_stiffness"]  # type: ignore[index]
        if level is not None:
            print(f"  x {level['pressure_scale']:.3f} (mean {level['mean_pressure_kPa']:.0f} kPa): "
                  f"{_stiff_text(level['principal_stiffness_N_per_m'])} N/m, isotropy "
                  f"{level['isotropy']:.3f}")
        if name in PAPER:
            print(f"  paper: isotropy {PAPER[name]['isotropy']}"
                  + (f", {PAPER[name]['principal_stiffness_N_per_m']} N/m" if name == "s_curve" else ""))
        print("  pressures (kPa), rows = U-joints, [axis0+, axis0-, axis1+, axis1-]:")
        for row in st.p.reshape(6, 4) / 1e3:
            print("   " + " ".join(f"{x:7.1f}" for x in row))
    print(f"goals (baseline <= {GOALS['baseline_isotropy_max']}, "
          f"s_curve >= {GOALS['s_curve_isotropy_min']}): "
          f"{'met' if out['goals']['met'] else 'NOT met'}; isotropy optimisation {t_iso:.2f} s")  # type: ignore[index]
    if args.plot:
        print(f"wrote {out['plot']}")
    return 0 if met else 1


# ------------------------------------------------------------------------------------------ plotting
def _plot(folder: Path, arms: dict[str, ArmModel], studies: dict[str, IsotropyStudy],
          spaces: dict[str, Workspace]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_folder(folder)
    fig = plt.figure(figsize=(19, 4.75 * len(arms)))
    for r, (name, arm) in enumerate(arms.items()):
        st, ws = studies[name], spaces[name]
        frames, tip = arm.fk(np.zeros(12))
        pts = np.vstack([frames[:, :3, 3], tip])
        ax = fig.add_subplot(len(arms), 4, 4 * r + 1, projection="3d")
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "o-", color="0.2", lw=3)
        ax.set_title(f"{name}: q = 0 skeleton (joints and tip)")
        _equal_3d(ax, pts, "m")
        ax = fig.add_subplot(len(arms), 4, 4 * r + 2, projection="3d")
        _ellipsoid(ax, st)
        ax.set_title(f"{name}: tip compliance ellipsoid, isotropy {st.isotropy:.2f}")
        for c, plane in enumerate(("xz", "yz")):
            ax = fig.add_subplot(len(arms), 4, 4 * r + 3 + c)
            sec = ws.section(plane)
            ax.scatter(sec[:, 0], sec[:, 1], s=2, color="tab:blue", alpha=0.5,
                       label=f"reachable tip ({len(sec)} samples in the slab)")
            ax.plot(pts[:, "xyz".index(plane[0])], pts[:, 2], "o-", color="0.2", lw=2, label="q = 0 skeleton")
            ax.set_xlabel(f"{plane[0]} [m]")
            ax.set_ylabel("z [m]")
            ax.set_aspect("equal")
            ax.set_title(f"{name}: {'front x-z' if plane == 'xz' else 'side y-z'} section (joints ±40°)")
            leg = ax.legend(loc="lower left", fontsize=7)
            leg.legend_handles[0].set_sizes([12])  # type: ignore[union-attr]
    fig.tight_layout(w_pad=4.0)
    return save_figure(fig, folder / "reconfig.png")


ELLIPSOID_AXES = (("tab:blue", "stiffest"), ("gold", "middle"), ("tab:green", "softest"))


def _ellipsoid(ax: object, st: IsotropyStudy, n: int = 24) -> None:
    """Semi-axes = principal compliances, drawn in mm/N; a zero axis gets a small clamped thickness.
    The legend names each coloured principal axis with its stiffness."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    c = np.maximum(st.principal_compliance, 0.03 * st.principal_compliance[-1]) * 1e3  # m/N -> mm/N
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    pts = (sphere * c) @ st.principal_directions.T
    ax.plot_surface(pts[..., 0], pts[..., 1], pts[..., 2], color="0.8", alpha=0.4)  # type: ignore[attr-defined]
    handles: list[object] = [Patch(color="0.8", alpha=0.6, label="compliance ellipsoid (semi-axes in mm/N)")]
    for k, (color, what) in enumerate(ELLIPSOID_AXES):  # ascending compliance: stiffest first
        d = st.principal_directions[:, k] * c[k]
        ax.plot([-d[0], d[0]], [-d[1], d[1]], [-d[2], d[2]], color=color, lw=3)  # type: ignore[attr-defined]
        k_n_per_m = st.principal_stiffness[k]
        stiff = "singular, drawn thin" if k_n_per_m is None else f"{k_n_per_m:.3g} N/m"
        handles.append(Line2D([], [], color=color, lw=3, label=f"{what} axis: {stiff}"))
    ax.legend(handles=handles, loc="upper left", fontsize=7)  # type: ignore[attr-defined]
    _equal_3d(ax, pts.reshape(-1, 3), "mm/N")


def _equal_3d(ax: object, pts: np.ndarray, unit: str) -> None:
    mid = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    half = 0.5 * float(np.max(pts.max(axis=0) - pts.min(axis=0))) + 1e-9
    ax.set_xlim(mid[0] - half, mid[0] + half)  # type: ignore[attr-defined]
    ax.set_ylim(mid[1] - half, mid[1] + half)  # type: ignore[attr-defined]
    ax.set_zlim(mid[2] - half, mid[2] + half)  # type: ignore[attr-defined]
    ax.set_xlabel(f"x [{unit}]")  # type: ignore[attr-defined]
    ax.set_ylabel(f"y [{unit}]")  # type: ignore[attr-defined]
    ax.set_zlabel(f"z [{unit}]")  # type: ignore[attr-defined]
