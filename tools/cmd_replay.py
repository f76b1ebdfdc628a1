"""``umarm replay TRACE``: pressure-target replay (paper Fig. 7), simulated vs recorded joint angles.

TRACE is a host run folder (``can_trace.asc`` or ``.blf`` plus ``state.csv``) or a trace file, with the
recorded joint angles in ``state.csv`` beside it or named by ``--state``. The host's commands from the
trace drive the plant (``--source regulators``: the 24 node firmwares; ``ideal``: ideal pressure
sources); the simulated joint angles are compared with the recorded ones at every recorded control
cycle. Maths and matching in ``experiments.replay``; ``--plot DIR`` writes ``replay.png`` (12 subplots).
Every replay writes a run folder (``--out``, default ``runs/replay-<UTC time>``) with ``replay.rrd``
(rerun: recorded and simulated arm, tip paths, joint curves) and ``replay.json`` (the JSON output).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from experiments.replay import SOURCES, ReplayResult, run_replay, skeleton_points
from experiments.replay_recording import write_replay_recording
from host.model import load_arm
from host.runlog import RunFolder, write_summary
from tools.plotting import add_plot_option, plot_folder, save_figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trace", metavar="TRACE", help="host run folder, or a CAN trace (.asc / .blf)")
    parser.add_argument("--state", metavar="CSV",
                        help="recorded joint angles: the host's state.csv (default: beside the trace)")
    parser.add_argument("--arm", default="baseline", help="baseline, s_curve or a morphology TOML path")
    parser.add_argument("--source", default="regulators", choices=SOURCES,
                        help="node regulators (default) or ideal pressure sources")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_plot_option(parser, "replay.png", "recorded vs simulated angle of each of the 12 joint axes")
    parser.add_argument("--out", metavar="DIR",
                        help="run folder for replay.rrd and replay.json (default runs/replay-<UTC time>)")


def _progress(done: float, total: float) -> None:
    end = "\r" if sys.stderr.isatty() else "\n"
    print(f"replay: {done:6.1f} / {total:.1f} s simulated", end=end, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    arm = load_arm(args.arm)
    if args.plot is not None:
        plot_folder(args.plot)  # before the replay, not after it
    res = run_replay(arm, args.trace, args.state, args.source, _progress)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    folder = RunFolder.create(args.out, command="replay").root
    rrd = write_replay_recording(folder / "replay.rrd", res, skeleton_points(arm, res.q_recorded),
                                 skeleton_points(arm, res.q_simulated))
    ok = np.isfinite(res.t)
    out: dict[str, Any] = {
        "trace": str(args.trace),
        "state": args.state,
        "arm": arm.morph.name,
        "source": res.source,
        "samples": int(ok.sum()),
        "duration_s": float(np.nanmax(res.t) - np.nanmin(res.t)),
        "host_frames_replayed": res.host_frames,
        "targets_frames": res.targets_frames,
        "joint_rmse_rad": [float(v) for v in res.joint_rmse_rad],
        "joint_rmse_mean_rad": float(np.mean(res.joint_rmse_rad)),
        "joint_rmse_max_rad": float(np.max(res.joint_rmse_rad)),
        "joint_range_rad": [float(v) for v in np.ptp(res.q_recorded[ok], axis=0)],
        "run_dir": str(folder),
        "rrd": str(rrd),
    }
    if args.plot is not None:
        out["plot"] = str(_plot(args.plot, res))
    write_summary(folder / "replay.json", out)
    if args.json:
        print(json.dumps(out))
        return 0
    lines = [f"replay of {out['trace']} into the plant ({res.source}), {out['samples']} recorded cycles over "
             f"{out['duration_s']:.1f} s, {res.host_frames} host frames ({res.targets_frames} HOST_TARGETS)",
             f"{'joint':>6s} {'RMSE (rad)':>11s} {'recorded range (rad)':>21s}"]
    for k in range(12):
        lines.append(f"{f'q{k}':>6s} {out['joint_rmse_rad'][k]:>11.4f} {out['joint_range_rad'][k]:>21.3f}")
    lines.append(f"mean RMSE {out['joint_rmse_mean_rad']:.4f} rad, max {out['joint_rmse_max_rad']:.4f} rad")
    lines.append(f"run folder {folder}: replay.rrd (rerun), replay.json")
    if "plot" in out:
        lines.append(f"wrote {out['plot']}")
    print("\n".join(lines))
    return 0


def _plot(folder: Path, res: ReplayResult) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_folder(folder)
    fig, axes = plt.subplots(6, 2, figsize=(12, 13), sharex=True)
    for k, ax in enumerate(axes.flat):  # row = U-joint j, column = axis a (q[2j + a])
        ax.plot(res.t, res.q_recorded[:, k], color="tab:blue", lw=1, label="recorded")
        ax.plot(res.t, res.q_simulated[:, k], color="tab:orange", lw=1, label="simulated")
        ax.set_title(f"q{k} (joint {k // 2}, axis {k % 2}), RMSE {res.joint_rmse_rad[k]:.4f} rad", fontsize=9)
        ax.set_ylabel(f"q{k} [rad]")
        if k == 0:
            ax.legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s] (trace clock)")
    fig.suptitle(f"pressure-target replay ({res.source}): simulated vs recorded joint angles")
    fig.tight_layout()
    return save_figure(fig, folder / "replay.png")
