"""``umarm demo``: the README's main job -- the whole system running the paper's figure-8.

    umarm demo [--cycles 3] [--period S] [--arm baseline] [--out DIR] [--json] [--clock virtual|realtime]

The real host program (``HostApp``, what ``umarm host`` runs) drives the emulated arm (MuJoCo plant, 24
valve-node firmwares, mocap emulation, CAN wire timing model) through ``bench.system.run_system``: the
shipped ``figure8`` task with the compliance profile switching every half-loop, ``--cycles``/``--period``
overriding the task file. ``--clock virtual`` (the default) runs both in lock-step virtual time: the
deployed host at exactly 150 Hz with its deployed supervision (a node is lost after 3 silent cycles),
deterministic, on any machine however busy. ``--clock realtime`` runs the bench in a child process on a
``unix:`` bus against the host on the wall clock -- real transport and wake-up latency, and on a shared
machine real stalls, so its supervision tolerance is relaxed to ``REALTIME_LOST_AFTER_CYCLES`` (printed
with the result). A progress bar goes to stderr; the run folder gets the CAN trace, the rerun ``.rrd``,
PNG plots (tip path vs target, compliance error, energy, pressures) and ``summary.json`` (the host's
summary plus ``system`` and ``demo`` sections).

Exit code: the host's (0 task finished; 3 it stopped safely on a fault -- the summary says why).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from tools.argtypes import positive_float

DEMO_KEYS = ("run_dir", "trace", "rrd", "position_rmse_mm", "compliance_error", "energy_J_mean",
             "figures_over", "node_faults", "loop_rate_hz", "deadline_misses", "bus_load", "clock",
             "supervision_lost_after_cycles", "sim_speed")
# Supervision tolerance of a real-time demo (100 ms at 150 Hz): host and bench share a 2-core machine with
# whatever else runs on it, and a stall of tens of ms there is not a lost valve. Virtual time, the real arm
# and the HIL suite keep the deployed 3 cycles.
REALTIME_LOST_AFTER_CYCLES = 15


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cycles", type=positive_float, default=3.0,
                        help="figure-8 loops (default 3, as the paper)")
    parser.add_argument("--period", type=positive_float, metavar="S",
                        help="seconds per loop (default: the task file's, 12 s); the compliance profile "
                             "switches every half period")
    parser.add_argument("--arm", default="baseline",
                        help="arm morphology: baseline, s_curve or a TOML path (default baseline)")
    parser.add_argument("--out", metavar="RUN_DIR", help="run folder (default: runs/demo-<UTC time>)")
    parser.add_argument("--json", action="store_true",
                        help=f"print only the summary as one JSON object ({', '.join(DEMO_KEYS)})")
    parser.add_argument("--clock", choices=("virtual", "realtime"), default="virtual",
                        help="virtual (default): host and emulated arm in this one process, in lock-step "
                             "on a virtual-time clock: the deployed 150 Hz and supervision (a node lost "
                             "after 3 silent cycles), the same figures every run, on any machine; "
                             "realtime: the bench in a child process on a local unix: bus, the host on the "
                             "wall clock, supervision relaxed to a node lost after "
                             f"{REALTIME_LOST_AFTER_CYCLES} silent cycles")


def demo_summary(run: Any, lost_after_cycles: int) -> dict[str, Any]:
    """The demo's figures (exactly ``DEMO_KEYS``) from a ``bench.system.SystemRun``.

    Tip RMSE, compliance error and energy are the host's own (``summary.json`` ``metrics``, one
    definition): over the task's scored window, the first full loop on, when the profile switching
    starts, as ``umarm figure8`` and the paper score it. A run that stopped before that window began
    reports its whole-run figures instead (``figures_over`` says which)."""
    from host.metrics import headline

    m, timing, system = run.summary["metrics"], run.summary["timing"], run.summary["system"]
    fig, scored = headline(m)
    sim = system.get("bench_sim_time_s")
    return {
        "run_dir": str(run.run_dir),
        "trace": str(run.trace),
        "rrd": None if run.rrd is None else str(run.rrd),
        "position_rmse_mm": fig["tip_rmse_mm"],
        "compliance_error": fig["compliance_error_mean"],
        "energy_J_mean": fig["system_energy_mean_j"],
        "figures_over": f"t >= {m['scored_from_s']:g} s" if scored else "the whole run",
        "node_faults": run.summary["node_faults"]["degraded"],
        "loop_rate_hz": system["loop_rate_hz"],
        "deadline_misses": timing["deadline_misses"],
        "bus_load": system["bus_load"],
        "clock": run.clock,
        "supervision_lost_after_cycles": lost_after_cycles,
        # simulated seconds per wall second (virtual time; real time is 1 by definition)
        "sim_speed": round(sim / run.wall_time_s, 3) if run.clock == "virtual" and run.wall_time_s else 1.0,
    }


def _read_state(path: Path) -> tuple[dict[str, list[float]], list[str]]:
    """state.csv as columns of floats (empty cells -> nan) and the profile column (names) beside them.
    A log with no control cycles gives no columns."""
    from host.runlog.state_log import read_state_log
    from umarm_errors import UmarmError

    try:
        rows = read_state_log(path)
    except UmarmError:  # no control cycles logged: nothing to plot
        return {}, []
    cols: dict[str, list[float]] = {}
    profile: list[str] = []
    for row in rows:
        for k, v in row.items():
            if k == "profile":
                profile.append(str(v))
                continue
            cols.setdefault(k, []).append(float(v) if v not in ("", None) else math.nan)
    return cols, profile


def _profile_segments(t: Any, profile: list[str]) -> list[tuple[float, str]]:
    """(start time, profile name) of every stretch of one compliance profile, the first at t[0]."""
    if not profile:
        return []
    return [(float(t[0]), profile[0])] + [(float(t[k]), profile[k]) for k in range(1, len(profile))
                                          if profile[k] != profile[k - 1]]


def _mark_phases(ax: Any, t: Any, segments: list[tuple[float, str]], scored_from_s: float | None,
                 names: bool = True) -> None:
    """Shade the scored window, draw the profile switches (dotted) and, with ``names``, label each stretch."""
    if scored_from_s is not None and t.size and t[-1] > scored_from_s:
        ax.axvspan(scored_from_s, t[-1], color="tab:green", alpha=0.10, lw=0,
                   label=f"scored window (t ≥ {scored_from_s:g} s)")
    for k, (ts, _name) in enumerate(segments[1:]):
        ax.axvline(ts, color="0.35", ls=":", lw=1.0, label="compliance profile switch" if k == 0 else None)
    if names:
        for ts, name in segments:
            ax.text(ts, 0.97, f" {name}", transform=ax.get_xaxis_transform(), ha="left", va="top",
                    fontsize=7, color="0.3")


def compliance_figure(t: Any, err: Any, profile: list[str], scored_from_s: float | None = None) -> Any:
    """The tip compliance error over time, scaled to the scored window (the start-up transient before it,
    up to ~30x larger, would flatten the part that is scored), which is shaded; dotted: profile switches."""
    import matplotlib.pyplot as plt
    import numpy as np

    segments = _profile_segments(t, profile)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    ax.plot(t, err, color="tab:red", lw=0.9, label="compliance error (measured state vs target)")
    _mark_phases(ax, t, segments, scored_from_s)
    scored = np.isfinite(err) & (t >= scored_from_s if scored_from_s is not None else True)
    title = "tip compliance error |W vec(C_x − C_d)| / |W vec(C_d)|"
    if scored.any():
        mean = float(np.mean(err[scored]))
        over = "the scored window" if scored_from_s is not None else "the run"
        ax.axhline(mean, color="k", ls="-.", lw=0.9, label=f"mean over {over}: {mean:.3f}")
        # the scored window's peak, unless a few outliers dwarf its 99th percentile (then those clip)
        p99, peak_scored = float(np.percentile(err[scored], 99)), float(np.max(err[scored]))
        top = max(1.1 * peak_scored if peak_scored <= 4 * p99 else 1.3 * p99, 1.5 * mean, 1e-3)
        ax.set_ylim(0.0, top)
        peak = float(np.nanmax(err))
        if peak > top:
            where = "" if peak_scored > top else " outside it"
            title += f"\n(y axis from the scored window; values up to {peak:.2f}{where} are clipped)"
    ax.set(xlabel="t [s]", ylabel="relative compliance error [-]", title=title)
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8, frameon=False)
    return fig


def energy_figure(t: Any, energy: Any, profile: list[str], scored_from_s: float | None = None) -> Any:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.2))
    ax.plot(t, energy, color="tab:green", lw=1.0, label="system energy")
    _mark_phases(ax, t, _profile_segments(t, profile), scored_from_s)
    ax.set(xlabel="t [s]", ylabel="system energy Σ p_i V_i [J]", title="system energy (24 muscles)")
    ax.set_xlim(float(t[0]), float(t[-1]))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, fontsize=8, frameon=False)
    return fig


PAIR_COLOURS = ("tab:blue", "tab:red")  # the "+" (leading) and "-" (trailing) muscle of every pair


def pressures_figure(t: Any, c: dict[str, Any], profile: list[str] | None = None) -> Any:
    """One panel per axis q[2j+a] (rows: segments, i.e. two U-joints each), each with its pair's two
    muscles i = 4j + 2a + s (valve node i + 1): measured solid, commanded dashed, "+" and "-" in two
    colours, so a pair and a lagging regulator can be told apart; one shared legend."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(3, 4, figsize=(15, 9.5), sharex=True, sharey=True)
    segments = _profile_segments(t, profile or [])
    for k, ax in enumerate(axes.flat):  # k = 2j + a
        j, a = divmod(k, 2)
        plus = 4 * j + 2 * a
        for s, colour in enumerate(PAIR_COLOURS):
            ax.plot(t, c[f"p{plus + s:02d}_kpa"], color=colour, lw=1.6, alpha=0.55)
            ax.plot(t, c[f"p_cmd{plus + s:02d}_kpa"], "--", color=colour, lw=1.0)
        _mark_phases(ax, t, segments, None, names=False)
        ax.set_title(f"joint {j} axis {a} (q{k}): nodes {plus + 1:02d} (+) / {plus + 2:02d} (−)", fontsize=9)
        ax.grid(alpha=0.3)
        if k % 4 == 0:
            ax.set_ylabel("gauge pressure [kPa]")
        if k >= 8:
            ax.set_xlabel("t [s]")
    handles = [Line2D([], [], color=PAIR_COLOURS[0], lw=1.6, alpha=0.55),
               Line2D([], [], color=PAIR_COLOURS[0], lw=1.0, ls="--"),
               Line2D([], [], color=PAIR_COLOURS[1], lw=1.6, alpha=0.55),
               Line2D([], [], color=PAIR_COLOURS[1], lw=1.0, ls="--")]
    labels = ["+ muscle (leading), measured", "+ muscle, commanded",
              "− muscle (trailing), measured", "− muscle, commanded"]
    if len(segments) > 1:
        handles.append(Line2D([], [], color="0.35", ls=":", lw=1.0))
        labels.append("compliance profile switch")
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle("muscle pressures per axis (muscle i = 4j + 2a + s, valve node i + 1)")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


def write_plots(state_csv: Path, out: Path, scored_from_s: float | None = None) -> list[Path]:
    """Tip path vs target, compliance error, energy and pressures as PNGs; returns the files written.
    ``scored_from_s``: where the demo's figures start (the tracking phase), shaded in the time plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cols, profile = _read_state(state_csv)
    c = {k: np.asarray(v) for k, v in cols.items()}
    if not c or c["t_s"].size == 0:
        return []
    t = c["t_s"]
    files = []

    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(c["x_x"] * 1e3, c["x_y"] * 1e3, color="tab:blue", lw=0.6, alpha=0.6,
            label="measured tip (mocap, with its noise)")
    ax.plot(c["x_d_x"] * 1e3, c["x_d_y"] * 1e3, "--", color="k", lw=1.5, label="target")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title="tip path vs target (horizontal plane)")
    ax.axis("equal")
    ax.legend()
    files.append(_save(fig, out / "tip_path.png"))
    files.append(_save(compliance_figure(t, c["compliance_err"], profile, scored_from_s),
                       out / "compliance_error.png"))
    files.append(_save(energy_figure(t, c["energy_j"], profile, scored_from_s), out / "energy.png"))
    files.append(_save(pressures_figure(t, c, profile), out / "pressures.png", layout=False))
    return files


def _save(fig: Any, path: Path, layout: bool = True) -> Path:
    import matplotlib.pyplot as plt

    from tools.plotting import DPI

    if layout:
        fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    import contextlib
    from dataclasses import replace

    from bench.system import raised_priority, run_system
    from experiments.figure8 import figure8_task, tracking_start_s
    from host.config import HostConfig
    from host.model.arm import load_arm
    from host.runlog.run_folder import RunFolder
    from host.runlog.summary import write_summary
    from tools.progress import ProgressBar
    from tools.result_lines import verdict
    from umarm_errors import UmarmError

    if not (math.isfinite(args.cycles) and args.cycles > 0):
        raise UmarmError(f"--cycles {args.cycles:g}: expected a positive number of loops")
    if args.period is not None and not (math.isfinite(args.period) and args.period > 0):
        raise UmarmError(f"--period {args.period:g}: expected a positive number of seconds")
    task = figure8_task(args.cycles, args.period)
    arm = load_arm(args.arm)  # every input checked before the run folder exists
    cfg = HostConfig()
    if args.clock == "realtime":
        cfg = replace(cfg, supervision=replace(cfg.supervision, lost_after_cycles=REALTIME_LOST_AFTER_CYCLES))
    lost_after = cfg.supervision.lost_after_cycles
    folder = RunFolder.create(args.out, command="demo")
    bar = ProgressBar(f"umarm demo: {task.name}")
    print(f"umarm demo: {args.cycles:g} figure-8 loop(s) of {task.trajectory.period_s:g} s on arm "
          f"{args.arm!r}, {task.duration_s:g} s in all, {args.clock} time; run folder {folder.root}",
          file=sys.stderr)
    nice = None
    try:
        with raised_priority() if args.clock == "realtime" else contextlib.nullcontext() as nice:
            result = run_system(arm, task, folder.root, progress=bar, host_config=cfg, clock=args.clock)
    finally:
        bar.close()
    t_from = tracking_start_s(task)
    summary = demo_summary(result, lost_after)
    plots = write_plots(result.state_log, result.run_dir, t_from)
    full = dict(result.summary)
    full["demo"] = {**summary, "plots": [str(p) for p in plots], "cycles": args.cycles,
                    "period_s": task.trajectory.period_s, "figures_from_s": t_from, "nice": nice}
    write_summary(result.run_dir / "summary.json", full)
    if args.json:
        print(json.dumps(summary))
    else:
        def fmt(v: Any, spec: str) -> str:
            return "n/a" if v is None else format(v, spec)

        over = summary["figures_over"]
        why = ("(the first full loop on, as umarm figure8 and the paper)" if over.startswith("t >=")
               else "(it stopped before the first loop)")
        print(f"figures over {over} {why}")
        print(f"tip RMSE            {fmt(summary['position_rmse_mm'], '.1f')} mm   "
              "(paper, iterative: 70.5 mm)")
        print(f"compliance error    {fmt(summary['compliance_error'], '.3f')}      (paper: 0.064)")
        print(f"mean system energy  {fmt(summary['energy_J_mean'], '.0f')} J     (paper: 287 J)")
        print(f"loop rate           {fmt(summary['loop_rate_hz'], '.1f')} Hz, deadline misses "
              f"{summary['deadline_misses']} ({args.clock} time"
              + (f", {summary['sim_speed']:.1f}x real time)" if args.clock == "virtual" else ")"))
        deployed = HostConfig().supervision.lost_after_cycles
        tolerance = "the deployed rule" if lost_after == deployed else (
            f"relaxed for real time on a shared machine; deployed: {deployed}")
        print(f"supervision         a node is lost after {lost_after} silent cycles ({tolerance})")
        load = summary["bus_load"]
        print(f"measured bus load   {fmt(None if load is None else load * 100, '.1f')} %")
        faults = summary["node_faults"]
        print(f"node faults         {'; '.join(faults) if faults else 'none'}")
        print(f"run folder          {result.run_dir} (trace, run.rrd, plots, summary.json)")
        print(f"result              {verdict(result.summary)}")
    if result.exit_code != 0:
        print(f"umarm demo: the host stopped early: {result.summary.get('stop_cause')}", file=sys.stderr)
    return result.exit_code
