"""A scenario file as a complete HIL test case: the host side (``[hil]``) and what must hold (``[expect]``).

Why in the scenario file: a CANoe test module or a SIL Kit scenario is one artefact a reviewer reads --
the faults, the task the host runs meanwhile and the verdicts -- and ``umarm hil FILE`` runs it. So::

    [hil]
    task = "hold"                  # a shipped task name, a path relative to this file, or [hil.task]
    duration_s = 4.0               # the host's run (default: the task's length)
    linger_s = 1.0                 # the bench runs on after the host stopped (watchdogs, venting)
    arm = "baseline"
    rate_hz = 150.0
    [hil.host]                     # optional host configuration, the host.toml layout ([supervision] ...)

    [expect]
    exit_code = 3
    stop_cause_contains = "VALVE_07"
    estop_reason = "COMM_LOSS"     # or "none"
    detect_cycles_min = 3          # of faults[detect_fault] (default 0): cycles from its start to the stop
    detect_cycles_max = 4
    lost_nodes = [7]               # exactly the nodes the host marked lost
    node_faults = ["lost VALVE_07"]  # exactly the host's node-fault lines (summary node_faults.degraded)
    residual_faults = ["VALVE_03 sensor bias"]  # the residual monitor's findings, in order: each line
                                   # contains its string (summary residuals.faults[].cause); [] = none
    residual_detect_cycles_min = 5 # cycles from faults[detect_fault] starting to the first finding
    residual_detect_cycles_max = 30
    tip_rmse_mm_max = 15.0
    deadline_misses = 0
    limit_violations = 0           # checked in every case unless given (no pressure beyond its limits)
    frames_unaccounted = 0         # likewise (nothing lost without being counted)

Every field is checked at load (the file, the field, the value and what was expected). ``result``
computes the figures ``umarm hil --json`` prints from a finished run and ``check`` evaluates the
expectations on them; both are pure functions of the run folder and the run's reports.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench.scenario import Scenario
from dbc.names import CONTROL_RATE_HZ
from host.config import HostConfig, parse_host_config
from host.tasks.spec import Task, load_task, parse_task, resolve_task_path
from umarm_config import Fields
from umarm_errors import ConfigError

KEYS = ("exit_code", "stop_cause", "estop_reason", "rate_hz", "cycles", "deadline_misses", "loop_rate_hz",
        "supervision_lost_after_cycles", "detections", "max_chamber_kpa", "limit_violations",
        "frames_unaccounted", "faults", "node_faults", "residuals", "tip_rmse_mm", "trace_sha256",
        "sim_time_s", "wall_time_s", "run_dir", "expectations")
DEFAULT_TASK = {"task": {"name": "hil-hold"}, "trajectory": {"kind": "hold", "duration_s": 4.0}}
ALWAYS = {"limit_violations": 0, "frames_unaccounted": 0}  # safety invariants of every case


@dataclass(frozen=True)
class HilCase:
    task: Task
    duration_s: float | None = None
    linger_s: float = 1.0
    arm: str = "baseline"
    rate_hz: float = CONTROL_RATE_HZ
    host_config: HostConfig = field(default_factory=HostConfig)
    expect: dict[str, Any] = field(default_factory=dict)
    detect_fault: int = 0


_EXPECT: dict[str, tuple[type, ...]] = {
    "exit_code": (int,), "stop_cause_contains": (str,), "estop_reason": (str,),
    "detect_cycles_min": (int, float), "detect_cycles_max": (int, float), "detect_fault": (int,),
    "lost_nodes": (list,), "tip_rmse_mm_max": (int, float), "deadline_misses": (int,),
    "limit_violations": (int,), "frames_unaccounted": (int,), "node_faults": (list,),
    "residual_faults": (list,), "residual_detect_cycles_min": (int, float),
    "residual_detect_cycles_max": (int, float),
}


def parse_case(sc: Scenario, source: str) -> HilCase:
    """The test case of a scenario (its [hil] and [expect]; defaults: a 4 s posture hold)."""
    hil = Fields(dict(sc.hil), source, "hil")
    hil.reject_unknown(["task", "duration_s", "linger_s", "arm", "rate_hz", "host"])
    base = Path(source).parent
    raw_task = hil.table.get("task")
    if raw_task is None:
        task = parse_task(DEFAULT_TASK, f"{source} (default hold)")
    elif isinstance(raw_task, dict):
        task = parse_task(raw_task, f"{source} [hil.task]")
    elif isinstance(raw_task, str):
        near = base / raw_task
        try:
            task = load_task(near if near.suffix == ".toml" and near.exists()
                             else resolve_task_path(raw_task))
        except ConfigError as exc:
            raise ConfigError(f"{source}: hil.task = {raw_task!r}: {exc}") from None
    else:
        raise hil.fail("task", raw_task, "a task name, a path or a [hil.task] table")
    duration = hil.number("duration_s", default=0.0, lo=0.0) or None
    host_cfg = parse_host_config(hil.sub("host").table, f"{source} [hil.host]")
    exp = Fields(dict(sc.expect), source, "expect")
    exp.reject_unknown(list(_EXPECT))
    expect: dict[str, Any] = {}
    for key, value in exp.table.items():
        kinds = _EXPECT[key]
        if isinstance(value, bool) or not isinstance(value, kinds):
            raise exp.fail(key, value, " or ".join(k.__name__ for k in kinds))
        if key == "lost_nodes" and not all(isinstance(n, int) and 1 <= n <= 24 for n in value):
            raise exp.fail(key, value, "a list of node numbers 1..24")
        if key == "residual_faults" and not all(isinstance(n, str) for n in value):
            raise exp.fail(key, value, "a list of strings, one per finding of the residual monitor")
        if key == "node_faults" and not all(isinstance(n, str) for n in value):
            raise exp.fail(key, value, "a list of the host's node-fault lines (summary node_faults.degraded)")
        if key == "estop_reason" and value not in ("none", "UNSPECIFIED", "OPERATOR", "SUPERVISION",
                                                   "HOST_FAULT", "COMM_LOSS"):
            raise exp.fail(key, value, "an EstopReason name or \"none\"")
        expect[key] = value
    detect_fault = int(expect.pop("detect_fault", 0))
    if any(k.startswith(("detect_cycles", "residual_detect")) for k in expect) and not (
            0 <= detect_fault < len(sc.faults)):
        raise ConfigError(f"{source}: expect.detect_fault = {detect_fault}: the scenario has "
                          f"{len(sc.faults)} fault(s) to detect")
    linger = hil.number("linger_s", default=1.0, lo=0.0, hi=10.0)
    return HilCase(task=task, duration_s=duration, linger_s=linger,
                   arm=hil.string("arm", default="baseline"),
                   rate_hz=hil.number("rate_hz", default=CONTROL_RATE_HZ, lo=0.0, hi=1000.0, lo_open=True),
                   host_config=host_cfg, expect={**ALWAYS, **expect}, detect_fault=detect_fault)


# -- figures of a finished run ------------------------------------------------------------------------
def limit_violations(frames: list[Any], lo: np.ndarray, hi: np.ndarray, true_violations: int) -> int:
    """Samples beyond a muscle's limits: commanded (HOST_TARGETS the host sent), measured (status frames
    it accepted) and true (the bench's chamber pressure, per plant step, counted by ``EmulatedArm``)."""
    from dbc.names import slot_muscle

    n = int(true_violations)
    for f in frames:
        if f.signals is None:
            continue
        if not f.rx and f.kind == "HOST_TARGETS":
            for key, v in f.signals.items():
                i = slot_muscle(f.name, key) if key.startswith("target_") else None
                if i is not None and not lo[i] <= float(v) <= hi[i]:
                    n += 1
        elif f.rx and f.kind == "NODE_STATUS" and f.accepted and f.node:
            v = float(f.signals["pressure"])
            if not lo[f.node - 1] <= v <= hi[f.node - 1]:
                n += 1
    return n


def detections(sc: Scenario, summary: dict[str, Any], rate_hz: float) -> list[dict[str, Any]]:
    """Per fault: how long after its start the host decided to stop (None: it did not stop for it)."""
    stop_at = summary.get("stop_at_s")
    decided = summary.get("exit_code") == 3 and stop_at is not None
    out = []
    for f in sc.faults:
        item: dict[str, Any] = {"fault": f.label, "node": list(f.nodes) if f.nodes else None,
                                "start_s": f.start_s, "detect_ms": None, "detect_cycles": None}
        if decided and stop_at >= f.start_s:
            dt = stop_at - f.start_s
            item["detect_ms"] = round(dt * 1e3, 3)
            item["detect_cycles"] = round(dt * rate_hz, 3)
        out.append(item)
    return out


def residual_figures(sc: Scenario, case: HilCase, summary: dict[str, Any], rate_hz: float) -> dict[str, Any]:
    """The residual monitor's findings and how long after faults[detect_fault] started the first came
    (cycles; None without a finding or a fault)."""
    res = summary.get("residuals") or {"enabled": False}
    faults = list(res.get("faults", []))
    cycles = None
    if faults and sc.faults and 0 <= case.detect_fault < len(sc.faults):
        cycles = round((faults[0]["t_s"] - sc.faults[case.detect_fault].start_s) * rate_hz, 3)
    return {"enabled": bool(res.get("enabled")), "faults": faults, "detect_cycles": cycles,
            "peak_kpa": res.get("peak_kpa")}


def check(case: HilCase, figures: dict[str, Any]) -> list[dict[str, Any]]:
    """Each expectation with the figure it was checked on and ``ok``."""
    out = []
    det = figures["detections"][case.detect_fault] if figures["detections"] else {}
    for key, want in case.expect.items():
        if key == "stop_cause_contains":
            got: Any = figures["stop_cause"]
            ok = isinstance(got, str) and want in got
        elif key == "estop_reason":
            got = figures["estop_reason"] or "none"
            ok = got == want
        elif key in ("detect_cycles_min", "detect_cycles_max"):
            got = det.get("detect_cycles")
            ok = got is not None and (got >= want if key.endswith("min") else got <= want)
        elif key in ("residual_detect_cycles_min", "residual_detect_cycles_max"):
            got = figures["residuals"]["detect_cycles"]
            ok = got is not None and (got >= want if key.endswith("min") else got <= want)
        elif key == "residual_faults":
            got = [f["cause"] for f in figures["residuals"]["faults"]]
            ok = len(got) == len(want) and all(w in g for w, g in zip(want, got, strict=True))
        elif key in ("lost_nodes", "node_faults"):
            got = figures[key]
            ok = sorted(got) == sorted(want)
        elif key == "tip_rmse_mm_max":
            got = figures["tip_rmse_mm"]
            ok = got is not None and math.isfinite(got) and got <= want
        else:
            got = figures[key]
            ok = got == want
        out.append({"name": key, "expected": want, "actual": got, "ok": bool(ok)})
    return out


# -- running a case ------------------------------------------------------------------------------------
@dataclass
class CaseResult:
    scenario: Scenario
    case: HilCase
    run: Any  # bench.system.SystemRun
    figures: dict[str, Any]  # KEYS, as umarm hil --json prints them

    @property
    def ok(self) -> bool:
        return all(e["ok"] for e in self.figures["expectations"])

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [e for e in self.figures["expectations"] if not e["ok"]]


def run_case(path: str | Path, out_dir: str | Path | None = None, clock: str = "virtual",
             seed: int | None = None, task: str | None = None, arm: str | None = None,
             rate_hz: float | None = None, progress: Callable[[float, float], None] | None = None,
             announce: Callable[[str], None] | None = None) -> CaseResult:
    """Run the test case of scenario file ``path`` (``umarm hil``); its figures and expectations, also
    written to ``hil.json`` in the run folder. The options replace the file's choices."""
    from bench.scenario import load_scenario

    sc = load_scenario(path)
    case = parse_case(sc, str(path))
    if task is not None:
        case = replace(case, task=load_task(task))
    if rate_hz is not None:
        case = replace(case, rate_hz=float(rate_hz))
    if arm is not None:
        case = replace(case, arm=arm)
    if seed is not None:
        sc = replace(sc, seed=int(seed))
    return run_parsed(sc, case, out_dir, clock=clock, progress=progress, announce=announce)


def run_parsed(sc: Scenario, case: HilCase, out_dir: str | Path | None = None, clock: str = "virtual",
               progress: Callable[[float, float], None] | None = None,
               announce: Callable[[str], None] | None = None) -> CaseResult:
    """Run an already parsed case: what ``run_case`` does after reading the file. A campaign
    (``bench.campaign``) builds each point's scenario in memory and runs it through here, so a point and
    ``umarm hil`` on the same inputs are the same run."""
    from bench.system import run_system
    from host.model.arm import load_arm
    from host.runlog.run_folder import RunFolder
    from host.runlog.summary import write_summary

    arm_model = load_arm(case.arm)
    folder = RunFolder.create(out_dir, command="hil")
    if announce is not None:
        announce(f"{sc.name!r}, task {case.task.name!r}, {case.rate_hz:g} Hz, {clock} time; run folder "
                 f"{folder.root}")
    res = run_system(arm_model, case.task, folder.root, rate_hz=case.rate_hz, scenario=sc, progress=progress,
                     host_config=case.host_config, duration_s=case.duration_s, linger_s=case.linger_s,
                     clock=clock, keep_transmissions=clock == "virtual")
    out = figures(res, sc, case)
    out["expectations"] = check(case, out)
    write_summary(folder.root / "hil.json", out)
    return CaseResult(sc, case, res, out)


def frames_unaccounted(summary: dict[str, Any], bench: dict[str, Any]) -> int:
    """Frames sent but neither delivered nor counted lost, from a run's summary.json and bench_report.json:
    the bench's own balance plus, in lock-step, the host's side of it (every frame counted on both sides,
    exactly); in real time, what the host sent against what reached the bench."""
    can = summary["can"]
    cosim = bench.get("cosim")
    unaccounted = int(bench["frames"].get("unaccounted", 0))
    if cosim is not None:
        unaccounted += abs(can["frames_tx"] - cosim["host_frames"])
        unaccounted += abs(cosim["frames_to_host"] - can["frames_rx"] - cosim["dropped_after_host_stop"]
                           - cosim["dropped_host_bus_off"] - cosim["undelivered_at_end"])
    else:  # the host's later frames (after it stopped reading) are not the bench's to count
        unaccounted += abs(can["frames_tx"] - bench["bus"]["frames_from_bus"])
    return unaccounted


def figures(res: Any, sc: Scenario, case: HilCase) -> dict[str, Any]:
    """The figures of ``KEYS`` (less the expectations) from a finished ``SystemRun``."""
    from bench.traces import read_trace
    from host.model.arm import load_arm
    from host.runlog.can_trace import trace_digest

    s = res.summary
    bench = json.loads(Path(res.bench_report).read_text(encoding="utf-8"))
    m = load_arm(case.arm).morph
    lo, hi = np.asarray(m.p_min_pa) * 1e-3, np.asarray(m.p_max_pa) * 1e-3
    frames = read_trace(res.trace)
    unaccounted = frames_unaccounted(s, bench)
    rate = float(s["rate_hz"])
    return {
        "exit_code": res.exit_code,
        "stop_cause": s["stop_cause"],
        "estop_reason": s["estop_reason"],
        "rate_hz": rate,
        "clock": res.clock,
        "cycles": s["timing"]["cycles"],
        "deadline_misses": s["timing"]["deadline_misses"],
        "loop_rate_hz": s["system"]["loop_rate_hz"],
        "supervision_lost_after_cycles": s["supervision"]["lost_after_cycles"],
        "detections": detections(sc, s, rate),
        "lost_nodes": [r["node"] for r in s["nodes"] if r["lost"]],
        "max_chamber_kpa": bench["max_chamber_kpa"],
        "limit_violations": limit_violations(frames, lo, hi, bench.get("true_limit_violations", 0)),
        "frames_unaccounted": unaccounted,
        "faults": bench["faults"]["counts"],
        "node_faults": s["node_faults"]["degraded"],
        "residuals": residual_figures(sc, case, s, rate),
        "tip_rmse_mm": s["metrics"]["tip_rmse_mm"],
        "trace_sha256": trace_digest(res.trace),
        "sim_time_s": bench["sim_time_s"],
        "wall_time_s": round(res.wall_time_s, 3),
        "run_dir": str(res.run_dir),
    }
