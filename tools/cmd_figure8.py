"""``umarm figure8``: the paper's dynamic benchmark (Fig. 5) through the full bench.

Figure-8 cycles with the compliance profile switching x-soft/y-stiff <-> x-stiff/y-soft every half-loop,
the real host driving the emulated arm over CAN, once with the iterative controller and once with the
global differential-evolution baseline (``experiments.figure8``). Each run keeps its run folder
(``RUN/iterative``, ``RUN/global``: CAN trace, state.csv, run.rrd, summary.json, bench_report.json);
``--plot DIR`` writes ``figure8.png`` (position error, compliance error, system energy vs time, tip path).
Progress on stderr; real time, so the default 3 cycles take about 2 x 45 s.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from dbc.table import CONTROL_RATE_HZ
from experiments.figure8 import (
    METHODS,
    MethodRun,
    figure8_task,
    run_figure8,
    run_label,
    switch_times,
    tracking_start_s,
)
from experiments.ic_solvers import SolverConfig
from host.controller.config import MODES
from host.model import load_arm
from host.runlog.run_folder import RunFolder
from plant.mismatch import parse_mismatch_option
from tools.argtypes import non_negative_float, positive_float, positive_int
from tools.plotting import add_plot_option, plot_folder, save_figure
from umarm_errors import UmarmError

GOALS = {"iterative_position_rmse_mm_max": 35.0, "iterative_compliance_error_max": 0.064,
         "iterative_updates_per_cycle_min": 1.0, "loop_rate_hz_min": 0.95 * CONTROL_RATE_HZ}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="baseline", help="baseline, s_curve or a morphology TOML path")
    parser.add_argument("--cycles", type=positive_float, default=3.0, help="figure-8 cycles (default 3)")
    parser.add_argument("--period", type=positive_float, default=None, metavar="S",
                        help="seconds per figure-8 (default: the task's, 12 s); profiles switch every half")
    parser.add_argument("--settle", type=non_negative_float, default=None, metavar="S",
                        help="hold before moving (default: the task's, 2 s)")
    parser.add_argument("--lead-in", type=non_negative_float, default=None, metavar="S",
                        help="amplitude ramp-in (default: the task's, 3 s)")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help="comma-separated subset of iterative,global (default both)")
    parser.add_argument("--de-maxiter", type=positive_int, default=SolverConfig.de_maxiter,
                        help=f"DE generations per solve (default {SolverConfig.de_maxiter})")
    parser.add_argument("--de-popsize", type=positive_int, default=SolverConfig.de_popsize,
                        help=f"DE population multiplier, x12 members (default {SolverConfig.de_popsize})")
    parser.add_argument("--clock", choices=("realtime", "virtual"), default="realtime",
                        help="realtime: the bench in a child process on the wall clock (default: the DE "
                             "baseline's update rate is wall-clock time); virtual: lock-step, iterative only")
    parser.add_argument("--modes", default="umarm",
                        help="comma-separated controller modes: umarm (IK/IC on the reference state, "
                             "feedforward), paper (Algorithm 1 as printed: from the measured state, no "
                             "feedforward, actuator-only K_q); default umarm. With two, runs are named "
                             "MODE-METHOD")
    parser.add_argument("--mismatch", metavar="PRESET[:SEED][,NAME=VALUE...]",
                        help="emulate an arm built to tolerance (plant.mismatch presets: nominal, "
                             "realistic); the host keeps the nominal model. Default: the plant is the model")
    parser.add_argument("--out", help="run folder (default runs/figure8-<UTC time>)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_plot_option(parser, "figure8.png",
                    "position error, compliance error, system energy vs time, tip path")


def _modes(args: argparse.Namespace) -> tuple[str, ...]:
    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    if not modes or any(m not in MODES for m in modes) or len(set(modes)) != len(modes):
        raise UmarmError(f"--modes {args.modes!r}: expected a comma-separated subset of {', '.join(MODES)}")
    return modes


def _check(args: argparse.Namespace) -> tuple[str, ...]:
    if not 0 < args.cycles <= 20:
        raise UmarmError(f"--cycles {args.cycles:g}: expected a number of cycles in (0, 20]")
    for name in ("period", "settle", "lead_in"):
        v = getattr(args, name)
        low_ok = v is None or (v > 0 if name == "period" else v >= 0)
        if not low_ok or (v is not None and v > 120):
            raise UmarmError(f"--{name.replace('_', '-')} {v:g}: expected seconds in "
                             f"{'(0' if name == 'period' else '[0'}, 120]")
    if args.de_maxiter < 1 or args.de_popsize < 1:
        raise UmarmError(f"--de-maxiter {args.de_maxiter} / --de-popsize {args.de_popsize}: expected >= 1")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise UmarmError(f"--methods {args.methods!r}: expected a comma-separated subset of "
                         f"{', '.join(METHODS)}")
    return methods


def _progress(method: str, done: float, total: float) -> None:
    step = round(done * 150)
    if step % 150 == 0 or done >= total - 1e-9:
        end = "\r" if sys.stderr.isatty() and done < total else "\n"
        print(f"figure8: {method} {done:5.1f} / {total:.1f} s", end=end, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    methods = _check(args)
    modes = _modes(args)
    mismatch = None if args.mismatch is None else parse_mismatch_option(args.mismatch)
    arm = load_arm(args.arm)
    task = figure8_task(args.cycles, args.period, args.settle, args.lead_in)
    solver = SolverConfig(de_maxiter=args.de_maxiter, de_popsize=args.de_popsize)
    if args.plot is not None:
        plot_folder(args.plot)  # before minutes of real-time runs
    out_dir = RunFolder.create(args.out, command="figure8").root
    if args.clock == "virtual" and "global" in methods:
        raise UmarmError("--clock virtual: the global baseline's update rate is its DE worker's wall-clock "
                         "solve time; use --clock realtime, or --methods iterative")
    runs = run_figure8(arm, task, out_dir, methods, _progress, solver, clock=args.clock, modes=modes,
                       mismatch=mismatch)
    labels = tuple(run_label(m, mode, modes) for mode in modes for m in methods)
    complete = tuple(runs) == labels and all(
        r.exit_code == 0 and str(r.figures.get("stop_cause") or "").startswith("task ")
        for r in runs.values())
    methods = tuple(runs)  # an interrupted benchmark reports the runs it made
    out: dict[str, Any] = {
        "arm": arm.morph.name,
        "task": task.name,
        "cycles": args.cycles,
        "period_s": task.trajectory.period_s,
        "duration_s": task.duration_s,
        "tracking_from_s": tracking_start_s(task),
        "controller_modes": list(modes),
        "plant": "nominal" if mismatch is None or mismatch.nominal else mismatch.describe(),
        "run_dir": str(out_dir),
        **{m: r.figures for m, r in runs.items()},
        "paper": {"iterative": {"position_rmse_mm": 70.5, "compliance_error": 0.064, "energy_J_mean": 287,
                                "update_rate_hz": 29},
                  "global": {"position_rmse_mm": 120.2, "compliance_error": 0.106, "energy_J_mean": 462,
                             "update_rate_hz": 1.3}},
    }
    goal_run = run_label("iterative", "umarm", modes)  # the goals are the default controller's
    if goal_run in runs:
        it = runs[goal_run].figures
        checks = {
            "position": it["position_rmse_mm"] <= GOALS["iterative_position_rmse_mm_max"],
            "compliance": it["compliance_error"] <= GOALS["iterative_compliance_error_max"],
            "update_every_cycle": (it["updates_per_cycle"] or 0.0)
            >= GOALS["iterative_updates_per_cycle_min"],
            # the loop itself at 150 Hz: on a loaded machine the scheduler skips cycles (reported, not hidden)
            "loop_rate": it["loop_rate_hz"] >= GOALS["loop_rate_hz_min"],
        }
        out["goals"] = {**GOALS, **{k: bool(v) for k, v in checks.items()}, "met": bool(all(checks.values()))}
    if args.plot is not None:
        out["plot"] = str(_plot(args.plot, runs, tracking_start_s(task)))
    if args.json:
        print(json.dumps(out))
    else:
        print(_table(out, methods))
    return 0 if complete else 1


def _table(out: dict[str, Any], methods: tuple[str, ...]) -> str:
    rows = [("tip position RMSE (mm)", "position_rmse_mm", ".1f"),
            ("tip position error max (mm)", "position_error_max_mm", ".1f"),
            ("compliance error (mean)", "compliance_error", ".3f"),
            ("system energy (J, mean)", "energy_J_mean", ".1f"),
            ("compliance updates (Hz)", "update_rate_hz", ".1f"),
            ("compliance updates per cycle", "updates_per_cycle", ".3f"),
            ("control loop (Hz)", "loop_rate_hz", ".1f"),
            ("skipped control cycles", "skipped_cycles", "d"),
            ("host exit code", "exit_code", "d")]
    first = out[methods[0]]
    lines = [f"figure-8 with compliance switching, arm {out['arm']}, {out['cycles']:g} cycles of "
             f"{out['period_s']:g} s, figures over t >= {out['tracking_from_s']:g} s; {first['clock']} time, "
             f"a node lost after {first['supervision_lost_after_cycles']} silent cycles"
             + (" (relaxed for real time; deployed: 3)" if first["clock"] == "realtime" else ""),
             f"{'metric':32s}" + "".join(f"{m:>17s}" for m in methods)
             + f"{'paper it.':>11s}{'paper gl.':>11s}"]
    for label, key, fmt in rows:
        cells = "".join(f"{_cell(out[m].get(key), fmt):>17s}" for m in methods)
        paper = "".join(f"{_cell(out['paper'][m].get(key), '.4g'):>11s}" for m in METHODS)
        lines.append(f"{label:32s}{cells}{paper}")
    for m in methods:
        g = out[m]
        if g.get("de_solve_ms_median") is not None:
            lines.append(f"{m}: {g['de_solutions']} DE solutions, median solve "
                         f"{g['de_solve_ms_median']:.0f} ms (max {g['de_solve_ms_max']:.0f} ms), "
                         f"{g['de_generations_mean']:.0f} generations")
    if out["plant"] != "nominal":
        p = out["plant"]
        lines.append(f"plant built to tolerance: preset {p['preset']}, seed {p['seed']} (the host's model is "
                     "nominal; residual monitor off)")
    if "goals" in out:
        g = out["goals"]
        flags = ", ".join(f"{k} {'ok' if g[k] else 'NOT met'}"
                          for k in ("position", "compliance", "update_every_cycle", "loop_rate"))
        lines.append("goals (iterative RMSE <= 35 mm, compliance error <= 0.064, one update per cycle, loop "
                     f">= 142.5 Hz): {flags}")
    for m in methods:
        cause = out[m].get("stop_cause") or ""
        if out[m]["exit_code"] != 0 or not cause.startswith("task "):
            lines.append(f"{m}: host stopped early: {cause or 'unknown cause'}")
    lines.append(f"run folders: {out['run_dir']}/{{{','.join(methods)}}}")
    if "plot" in out:
        lines.append(f"wrote {out['plot']}")
    return "\n".join(lines)


def _cell(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _plot(folder: Path, runs: dict[str, MethodRun], t_from: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    plot_folder(folder)
    palette = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    (a_pos, a_ce), (a_en, a_xy) = axes
    for k, (m, r) in enumerate(runs.items()):
        s, c = r.series, palette[k % len(palette)]
        a_pos.plot(s.t, s.tip_err_mm, color=c, lw=1, label=m)
        a_ce.plot(s.t, s.compliance_err, color=c, lw=1, label=m)
        a_en.plot(s.t, s.energy_j, color=c, lw=1, label=m)
        o = s.x_d[0] if len(s.t) else np.zeros(3)  # a run that stopped during start-up has no cycle
        a_xy.plot(1e3 * (s.x[:, 0] - o[0]), 1e3 * (s.x[:, 1] - o[1]), color=c, lw=1, label=m)
    first = next(iter(runs.values())).series
    o = first.x_d[0] if len(first.t) else np.zeros(3)
    a_xy.plot(1e3 * (first.x_d[:, 0] - o[0]), 1e3 * (first.x_d[:, 1] - o[1]), "k--", lw=1, label="target")
    for ax, title, ylabel in ((a_pos, "(A) position error", "tip position error [mm]"),
                              (a_ce, "(B) compliance error", "relative compliance error [-]"),
                              (a_en, "(C) system energy", "system energy Σ p_i V_i [J]")):
        for k, ts in enumerate(switch_times(first)):
            ax.axvline(ts, color="gray", ls=":", lw=0.8, label="profile switch" if k == 0 else None)
        ax.axvspan(0, t_from, color="0.93", zorder=0, label=f"not scored (t < {t_from:g} s)")
        ax.set_title(title)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.legend(loc="upper right", fontsize=8)
    tracked = np.concatenate([r.series.compliance_err[r.series.t >= t_from] for r in runs.values()])
    tracked = tracked[np.isfinite(tracked)]
    if tracked.size:  # the start-up transient would flatten the tracking phase
        a_ce.set_ylim(0.0, max(0.1, 1.3 * float(np.percentile(tracked, 99))))
    a_xy.set_title("(D) tip path in the horizontal plane")
    a_xy.set_xlabel("x [mm] (from the start tip)")
    a_xy.set_ylabel("y [mm] (from the start tip)")
    a_xy.set_aspect("equal", adjustable="datalim")
    a_xy.legend(loc="upper right")
    fig.suptitle("figure-8 with compliance switching (dotted: profile switches; grey: before tracking)")
    fig.tight_layout()
    return save_figure(fig, folder / "figure8.png")
