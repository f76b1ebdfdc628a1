"""The paper's dynamic benchmark (Fig. 5): figure-8 cycles with compliance switching, through the full bench.

Each method is one whole-system run (``bench.system.run_system``): the real host program
(``host.app.HostApp``) drives the emulated arm (24 node firmwares, MuJoCo plant, wire model, mocap
emulation) over CAN on a python-can virtual bus, in real time. The two methods differ only in the
controller's compliance update:

* ``iterative`` -- the default Controller: one IC step (compliance Jacobian) every control cycle;
* ``global`` -- ``experiments.global_compliance.GlobalDeCompliance``: differential evolution in a worker
  process, the latest solution applied when it is ready.

Figures come from the host's own per-cycle log (``state.csv``: measured tip error, measured-state
compliance error, Σ pV) over the tracking phase (from the first full-amplitude loop, when the profile
switching starts, to the end), and the update rate from the controller's count of compliance updates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dbc.names import CONTROL_RATE_HZ
from experiments.global_compliance import GlobalDeCompliance
from experiments.ic_solvers import SolverConfig
from host.config import HostConfig
from host.controller.config import MODES, paper_mode
from host.metrics import headline
from host.model import ArmModel
from host.runlog.state_log import read_state_log
from host.tasks.spec import Task, parse_task, resolve_task_path
from plant.mismatch import PlantMismatch
from umarm_config import read_toml
from umarm_errors import UmarmError

METHODS = ("iterative", "global")
# Real time only: host and bench share two cores with other work (and, for the global baseline, with its
# DE worker), and a bench step that lags 50 ms must not read as three lost status frames. Virtual time
# keeps the deployed supervision. The supervision itself is tested by the HIL suite.
REALTIME_LOST_AFTER_CYCLES = 30

Progress = Callable[[str, float, float], None]  # (method, task seconds done, task seconds in all)


def figure8_task(cycles: float | None = None, period_s: float | None = None, settle_s: float | None = None,
                 lead_in_s: float | None = None, source: str | Path = "figure8") -> Task:
    """The shipped figure-8 task (``umarm demo``, ``umarm figure8``, the benchmarks) with its loop
    count, period, settle or lead-in overridden (None keeps the file's). The switching stays at every
    half-loop from the first full loop on (``start_s`` = settle + lead-in, ``switch_every_s`` =
    period/2). Validation is the task parser's, so a bad override fails the way a bad file does,
    naming the field."""
    path = resolve_task_path(str(source))
    table = read_toml(path, "task")  # a fresh dict per call: safe to edit
    traj = table.setdefault("trajectory", {})
    comp = table.setdefault("compliance", {})
    overrides = {"cycles": cycles, "period_s": period_s, "settle_s": settle_s, "lead_in_s": lead_in_s}
    traj.update({k: v for k, v in overrides.items() if v is not None})
    comp["start_s"] = float(traj.get("settle_s", 0.0)) + float(traj.get("lead_in_s", 0.0))
    if "period_s" in traj:
        comp["switch_every_s"] = float(traj["period_s"]) / 2.0
    changed = [f"{k}={v:g}" for k, v in overrides.items() if v is not None]
    return parse_task(table, f"{path} ({', '.join(changed)})" if changed else str(path))


def tracking_start_s(task: Task) -> float:
    """When the first full-amplitude loop (and the profile switching) starts."""
    return task.scored_from_s


@dataclass
class Series:
    """Per-cycle time series of one run, read from its state.csv."""

    t: np.ndarray
    tip_err_mm: np.ndarray
    compliance_err: np.ndarray  # NaN where not evaluated
    energy_j: np.ndarray
    x: np.ndarray  # (n, 3) measured tip
    x_d: np.ndarray  # (n, 3) target tip
    profile: list[str]


def read_series(state_csv: Path) -> Series:
    rows = read_state_log(state_csv)

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] != "" else np.nan for r in rows])

    return Series(
        t=col("t_s"), tip_err_mm=col("tip_err_mm"), compliance_err=col("compliance_err"),
        energy_j=col("energy_j"), x=np.stack([col(f"x_{a}") for a in "xyz"], axis=1),
        x_d=np.stack([col(f"x_d_{a}") for a in "xyz"], axis=1), profile=[r["profile"] for r in rows],
    )


def read_series_or_empty(state_csv: Path) -> Series:
    """``read_series``, or an empty series for a run that logged no control cycle: it stopped during
    start-up (a fault, or real time not held on a loaded machine); its summary still has the figures."""
    try:
        return read_series(state_csv)
    except UmarmError:
        return Series(t=np.zeros(0), tip_err_mm=np.zeros(0), compliance_err=np.zeros(0),
                      energy_j=np.zeros(0), x=np.zeros((0, 3)), x_d=np.zeros((0, 3)), profile=[])


@dataclass
class MethodRun:
    method: str
    run_dir: Path
    exit_code: int
    series: Series
    summary: dict[str, Any]
    figures: dict[str, Any] = field(default_factory=dict)


def run_method(arm: ArmModel, task: Task, method: str, run_dir: Path, progress: Progress | None = None,
               solver: SolverConfig | None = None, rate_hz: float = CONTROL_RATE_HZ,
               clock: str = "realtime", mode: str = "umarm",
               mismatch: PlantMismatch | None = None) -> MethodRun:
    """One whole-system run of ``task`` with the given compliance update; run folder ``run_dir``.

    ``clock`` "realtime" (default): the bench in its own process on the wall clock. "virtual": lock-step
    (``bench.cosim``), the iterative method only -- the global baseline's update rate is its DE worker's
    wall-clock solve time, which virtual time would not see. ``mode``: the controller mode
    (``host.controller.config.MODES``). ``mismatch``: the emulated arm built to tolerance
    (``plant.mismatch``); the host keeps the nominal model. On such an arm the residual monitor is off:
    its static torque balance is the nominal model's, and the arm's own mismatch alone reaches its
    allowance (docs/experiments.md), which would stop the run that is meant to measure tracking."""
    from bench.scenario import Scenario  # MuJoCo and the bench load only now
    from bench.system import run_system

    if method not in METHODS:
        raise UmarmError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if clock == "virtual" and method == "global":
        raise UmarmError("--clock virtual: the global baseline's update rate is its DE worker's wall-clock "
                         "solve time; run it with --clock realtime (or --methods iterative)")
    cfg = HostConfig()
    if clock == "realtime":
        # Relaxed for the wall clock of a shared machine, as the demo's real-time mode: a node lost after
        # 30 silent cycles, and no residual monitor -- its static torque balance is off by the arm's
        # inertia on a fast figure-8 (peak 21.4 kPa against its 20 kPa allowance in virtual time at a 3 s
        # period, -23..-30 kPa and a false stop in real time), and a lagging bench makes the pose and
        # the pressures it compares non-simultaneous. summary.json residuals.enabled records it.
        cfg = replace(cfg, supervision=replace(cfg.supervision, lost_after_cycles=REALTIME_LOST_AFTER_CYCLES),
                      residuals=replace(cfg.residuals, enabled=False))
    if mode not in MODES:
        raise UmarmError(f"controller mode {mode!r}: expected one of {', '.join(MODES)}")
    if mode == "paper":
        cfg = replace(cfg, controller=paper_mode(cfg.controller))
    scenario = None
    if mismatch is not None and not mismatch.nominal:
        cfg = replace(cfg, residuals=replace(cfg.residuals, enabled=False))
        scenario = Scenario(name=f"plant {mismatch.preset}, seed {mismatch.seed}", plant=mismatch)
    strategy = (GlobalDeCompliance(arm, solver, margin=cfg.controller.ic.margin).start() if method == "global"
                else None)
    try:
        if strategy is not None:
            cfg = replace(cfg, controller=replace(cfg.controller, compliance_update=strategy))
        report = None if progress is None else (lambda done, total: progress(method, done, total))
        res = run_system(arm, task, out_dir=run_dir, rate_hz=rate_hz, progress=report, host_config=cfg,
                         clock=clock, scenario=scenario)
    finally:
        if strategy is not None:
            strategy.close()
    series = read_series_or_empty(res.state_log)
    # the host's own figures (one definition): over the scored window, or the whole run when it
    # stopped before that window began (a fault)
    m = res.summary["metrics"]
    f, scored = headline(m)
    fig: dict[str, Any] = {
        "position_rmse_mm": f["tip_rmse_mm"], "position_error_max_mm": f["tip_error_max_mm"],
        "compliance_error": f["compliance_error_mean"], "energy_J_mean": f["system_energy_mean_j"],
        "figures_over": f"t >= {m['scored_from_s']:g} s" if scored else "whole run"}
    system = res.summary.get("system", {})
    updates = res.summary.get("compliance_updates")
    cycles = res.summary["metrics"]["control_cycles"]
    loop_hz = system.get("loop_rate_hz") or rate_hz
    fig["update_rate_hz"] = float(updates) / cycles * loop_hz if updates is not None and cycles else None
    fig["updates_per_cycle"] = float(updates) / cycles if updates is not None and cycles else None
    fig["loop_rate_hz"] = loop_hz
    fig["control_cycles"] = cycles
    timing = res.summary.get("timing", {})
    fig["skipped_cycles"] = timing.get("skipped_cycles")  # a loaded machine skips deadlines
    fig["deadline_misses"] = timing.get("deadline_misses")
    fig["bus_load"] = system.get("bus_load")
    fig["exit_code"] = res.exit_code
    fig["clock"] = clock
    fig["controller_mode"] = mode
    fig["plant"] = "nominal" if scenario is None or scenario.plant is None else scenario.plant.describe()
    fig["residual_monitor"] = cfg.residuals.enabled
    fig["supervision_lost_after_cycles"] = cfg.supervision.lost_after_cycles
    fig["run_dir"] = str(res.run_dir)
    if strategy is not None:
        fig.update(strategy.stats.summary())
    fig["stop_cause"] = res.summary.get("stop_cause")
    return MethodRun(method, res.run_dir, res.exit_code, series, res.summary, fig)


def run_label(method: str, mode: str, modes: tuple[str, ...]) -> str:
    """A run's name (and folder): the method alone when one controller mode runs, else ``mode-method``."""
    return method if len(modes) == 1 else f"{mode}-{method}"


def run_figure8(arm: ArmModel, task: Task, out_dir: Path, methods: tuple[str, ...] = METHODS,
                progress: Progress | None = None, solver: SolverConfig | None = None,
                clock: str = "realtime", modes: tuple[str, ...] = ("umarm",),
                mismatch: PlantMismatch | None = None) -> dict[str, MethodRun]:
    """Every (mode, method) one after the other (never at the same time: they would share the two cores).
    A run stopped by a signal (Ctrl-C) ends the benchmark: its figures are kept, the next is not started."""
    runs: dict[str, MethodRun] = {}
    for mode in modes:
        for m in methods:
            label = run_label(m, mode, modes)
            runs[label] = run_method(arm, task, m, out_dir / label, progress, solver, clock=clock, mode=mode,
                                     mismatch=mismatch)
            if str(runs[label].summary.get("stop_cause") or "").endswith(" received"):
                return runs
    return runs


def switch_times(s: Series) -> list[float]:
    """Instants the compliance profile changes (for the plots' dashed lines)."""
    return [float(s.t[k]) for k in range(1, len(s.profile)) if s.profile[k] != s.profile[k - 1]]
