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
import time
from pathlib import Path
from typing import Any

DEMO_KEYS = ("run_dir", "trace", "rrd", "position_rmse_mm", "compliance_error", "energy_J_mean",
             "loop_rate_hz", "deadline_misses", "bus_load", "clock", "supervision_lost_after_cycles",
             "sim_speed")
# Supervision tolerance of a real-time demo (100 ms at 150 Hz): host and bench share a 2-core machine with
# whatever else runs on it, and a stall of tens of ms there is not a lost valve. Virtual time, the real arm
# and the HIL suite keep the deployed 3 cycles.
REALTIME_LOST_AFTER_CYCLES = 15


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cycles", type=float, default=3.0, help="figure-8 loops (default 3, as the paper)")
    parser.add_argument("--period", type=float, metavar="S",
                        help="seconds per loop (default: the task file's, 12 s); the compliance profile "
                             "switches every half period")
    parser.add_argument("--arm", default="baseline",
                        help="arm morphology: baseline, s_curve or a TOML path (default baseline)")
    parser.add_argument("--out", metavar="RUN_DIR", help="run folder (default: runs/demo-<UTC time>)")
    parser.add_argument("--json", action="store_true",
                        help=f"print only the summary as one JSON object ({', '.join(DEMO_KEYS)})")
    parser.add_argument("--clock", choices=("virtual", "realtime"), default="virtual",
                        help="virtual: lock-step, the deployed 150 Hz and supervision, deterministic "
                             "(default); realtime: the bench in a child process on the wall clock")


class ProgressBar:
    """A one-line bar on stderr (redrawn at most 5 times a second); plain lines when stderr is a file."""

    def __init__(self, label: str, stream: Any = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -1.0
        self._last_decile = -1

    def __call__(self, done: float, total: float) -> None:
        frac = min(max(done / total, 0.0), 1.0) if total > 0 else 1.0
        now = time.monotonic()
        if self.tty:
            if now - self._last < 0.2 and frac < 1.0:
                return
            self._last = now
            n = int(frac * 30)
            self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {done:5.1f}/{total:.1f} s")
            self.stream.flush()
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            self.stream.write(f"{self.label}: {done:.1f}/{total:.1f} s ({frac * 100:.0f} %)\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty and self._last >= 0:
            self.stream.write("\n")
            self.stream.flush()


def demo_summary(run: Any, tracking_from_s: float, lost_after_cycles: int) -> dict[str, Any]:
    """The demo's figures (exactly ``DEMO_KEYS``) from a ``bench.system.SystemRun``.

    Tip RMSE, compliance error and energy are taken over the tracking phase (t >= ``tracking_from_s``,
    the first full loop on, when the profile switching starts), as ``umarm figure8`` and the paper do:
    the settle and lead-in before it are not the benchmark. A run that stopped before the tracking
    phase began falls back on the host's whole-run figures."""
    from experiments.figure8 import figures, read_series
    from host.errors import UmarmError

    m, timing, system = run.summary["metrics"], run.summary["timing"], run.summary["system"]
    whole = {"position_rmse_mm": m["tip_rmse_mm"], "compliance_error": m["compliance_error_mean"],
             "energy_J_mean": m["system_energy_mean_j"]}
    try:
        fig = figures(read_series(run.state_log), tracking_from_s)
    except UmarmError:
        fig = whole
    sim = system.get("bench_sim_time_s")
    return {
        "run_dir": str(run.run_dir),
        "trace": str(run.trace),
        "rrd": None if run.rrd is None else str(run.rrd),
        "position_rmse_mm": fig["position_rmse_mm"],
        "compliance_error": fig["compliance_error"],
        "energy_J_mean": fig["energy_J_mean"],
        "loop_rate_hz": system["loop_rate_hz"],
        "deadline_misses": timing["deadline_misses"],
        "bus_load": system["bus_load"],
        "clock": run.clock,
        "supervision_lost_after_cycles": lost_after_cycles,
        # simulated seconds per wall second (virtual time; real time is 1 by definition)
        "sim_speed": round(sim / run.wall_time_s, 3) if run.clock == "virtual" and run.wall_time_s else 1.0,
    }


def _read_state(path: Path) -> dict[str, list[float]]:
    """state.csv as columns of floats (empty cells -> nan); the profile column is skipped. A log with no
    control cycles gives no columns."""
    from host.errors import UmarmError
    from host.logging.state_log import read_state_log

    try:
        rows = read_state_log(path)
    except UmarmError:  # no control cycles logged: nothing to plot
        return {}
    cols: dict[str, list[float]] = {}
    for row in rows:
        for k, v in row.items():
            if k == "profile":
                continue
            cols.setdefault(k, []).append(float(v) if v not in ("", None) else math.nan)
    return cols


def write_plots(state_csv: Path, out: Path) -> list[Path]:
    """Tip path vs target, compliance error, energy and pressures as PNGs; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    c = {k: np.asarray(v) for k, v in _read_state(state_csv).items()}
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

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, c["compliance_err"], color="tab:red")
    ax.set(xlabel="t [s]", ylabel="compliance error", title="tip compliance error (measured vs target)")
    files.append(_save(fig, out / "compliance_error.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, c["energy_j"], color="tab:green")
    ax.set(xlabel="t [s]", ylabel="system energy [J]", title="system energy sum p_i V_i")
    files.append(_save(fig, out / "energy.png"))

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, ax in enumerate(axes):
        for i in range(12 * k, 12 * k + 12):
            (line,) = ax.plot(t, c[f"p{i:02d}_kpa"], lw=0.8)
            ax.plot(t, c[f"p_cmd{i:02d}_kpa"], "--", lw=0.6, color=line.get_color())
        ax.set(ylabel="pressure [kPa]", title=f"muscles {12 * k}..{12 * k + 11}: measured (solid), "
                                              "commanded (dashed)")
    axes[-1].set_xlabel("t [s]")
    files.append(_save(fig, out / "pressures.png"))
    return files


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    import contextlib
    from dataclasses import replace

    from bench.system import raised_priority, run_system
    from experiments.figure8 import figure8_task, tracking_start_s
    from host.config import HostConfig
    from host.errors import UmarmError
    from host.logging.run_folder import RunFolder
    from host.logging.summary import write_summary
    from host.model.arm import load_arm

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
    summary = demo_summary(result, t_from, lost_after)
    plots = write_plots(result.state_log, result.run_dir)
    full = dict(result.summary)
    full["demo"] = {**summary, "plots": [str(p) for p in plots], "cycles": args.cycles,
                    "period_s": task.trajectory.period_s, "figures_from_s": t_from, "nice": nice}
    write_summary(result.run_dir / "summary.json", full)
    if args.json:
        print(json.dumps(summary))
    else:
        def fmt(v: Any, spec: str) -> str:
            return "n/a" if v is None else format(v, spec)

        print(f"figures over t >= {t_from:g} s (the first full loop on, as umarm figure8 and the paper)")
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
        print(f"run folder          {result.run_dir} (trace, run.rrd, plots, summary.json)")
    if result.exit_code != 0:
        print(f"umarm demo: the host stopped early: {result.summary.get('stop_cause')}", file=sys.stderr)
    return result.exit_code
