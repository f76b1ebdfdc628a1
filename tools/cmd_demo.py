"""``umarm demo``: the README's main job.

Until the full bench runs end to end, the demo shows the arm model itself: both morphologies at their
documented mid-pressure equilibrium, the skeleton and the tip-compliance ellipsoid (the tip displacement
under a 1 N force in every direction, so its semi-axes are the principal compliances in metres), written
as a PNG with a ``summary.json`` into a run folder.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from tools.run_dir import make_run_dir

ARMS = ("baseline", "s_curve")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="RUN_DIR", help="run folder (default: runs/demo-<UTC time>)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def _ellipsoid_surface(center: np.ndarray, C_x: np.ndarray, n: int = 24) -> tuple[np.ndarray, ...]:
    """Points C_x f for unit forces f: the set of tip displacements under 1 N."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    f = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    pts = f @ C_x.T + center
    return pts[..., 0], pts[..., 1], pts[..., 2]


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from host.model import load_arm

    run_dir = make_run_dir("demo", args.out)
    fig = plt.figure(figsize=(11, 5.5))
    summary: dict[str, object] = {"run_dir": str(run_dir)}
    for k, name in enumerate(ARMS):
        arm = load_arm(name)
        q, p = arm.default_state()
        st = arm.evaluate(q, p)
        frames, tip = arm.fk(q)
        chain = np.vstack([frames[:, :3, 3], tip[None, :]])
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], "-o", color="0.2", lw=3, ms=4, label="links")
        X, Y, Z = _ellipsoid_surface(tip, st.C_x)
        ax.plot_surface(X, Y, Z, color="tab:orange", alpha=0.35, linewidth=0)
        ax.set_title(
            f"{name}: isotropy {st.isotropy:.2f}\n"
            f"principal compliance {', '.join(f'{c:.3f}' for c in st.principal_compliance)} m/N"
        )
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        lo = np.minimum(chain.min(axis=0), [X.min(), Y.min(), Z.min()])
        hi = np.maximum(chain.max(axis=0), [X.max(), Y.max(), Z.max()])
        mid, half = (lo + hi) / 2, max((hi - lo).max() / 2, 0.1)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
        summary[name] = {
            "tip_m": tip.tolist(),
            "principal_compliance_m_per_N": st.principal_compliance.tolist(),
            "isotropy": float(st.isotropy),
            "energy_J": float(st.energy_J),
            "pressures_kPa": (p / 1e3).tolist(),
        }
    fig.suptitle("umarm model at the mid-pressure equilibrium (q = 0): tip displacement under 1 N")
    fig.tight_layout()
    png = run_dir / "model_compliance.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    summary["plot"] = str(png)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary))
        return 0
    for name in ARMS:
        s = summary[name]
        assert isinstance(s, dict)
        pc = ", ".join(f"{c:.4f}" for c in s["principal_compliance_m_per_N"])
        print(f"{name:9s} tip {np.round(s['tip_m'], 3)} m  principal compliance [{pc}] m/N  "
              f"isotropy {s['isotropy']:.3f}  energy {s['energy_J']:.1f} J")
    print(f"wrote {png} and {run_dir / 'summary.json'}", file=sys.stderr)
    return 0
