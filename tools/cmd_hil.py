"""``umarm hil``: one HIL scenario from the command line, the way a test engineer runs one CANoe test module.

    umarm hil bench/scenarios/hil/node_dropout.toml [--json]
    umarm hil SCENARIO.toml --task figure8 --arm baseline --clock realtime --seed 3 --out runs/x

The scenario file is a complete test case (``bench.hil_case``): the faults, the task the host runs
meanwhile (``[hil]``) and the expectations (``[expect]``). ``--clock virtual`` (default) runs the
deployed host and the emulated arm in lock-step virtual time (``bench.cosim``): exactly ``--rate-hz``
with the deployed supervision, deterministic (same command, same ``trace_sha256``); ``realtime`` runs the
same host against the bench in a child process on the wall clock (``bench.system``).

Exit code: 0 every expectation holds, 1 one failed (the JSON's ``expectations`` say which), 2 bad input.
The run folder holds the host's files, ``bench_report.json``, ``bench_trace.asc`` (virtual time: every
frame the wire carried) and ``hil.json`` (what ``--json`` prints).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

KEYS = ("exit_code", "stop_cause", "estop_reason", "rate_hz", "cycles", "deadline_misses", "loop_rate_hz",
        "supervision_lost_after_cycles", "detections", "max_chamber_kpa", "limit_violations",
        "frames_unaccounted", "faults", "tip_rmse_mm", "trace_sha256", "sim_time_s", "wall_time_s", "run_dir",
        "expectations")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML (bench/scenarios/hil/*.toml): faults, [hil] and [expect]")
    p.add_argument("--task", help="task name or TOML path (default: the scenario's [hil] task)")
    p.add_argument("--arm", help="arm morphology (default: the scenario's, else baseline)")
    p.add_argument("--clock", choices=("virtual", "realtime"), default="virtual",
                   help="virtual: lock-step, deterministic (default); realtime: bench process, wall clock")
    p.add_argument("--rate-hz", type=float, help="host control rate (default: the scenario's, else 150)")
    p.add_argument("--seed", type=int, help="replaces the scenario's seed (faults, noise, clock drift)")
    p.add_argument("--out", help="run folder (default runs/hil-<UTC time>)")
    p.add_argument("--json", action="store_true", help=f"print one JSON object ({', '.join(KEYS[:6])}, ...)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from bench.hil_case import parse_case
    from bench.scenario import load_scenario
    from bench.system import run_system
    from host.errors import UmarmError
    from host.logging.run_folder import RunFolder
    from host.model.arm import load_arm
    from host.scheduler import MAX_RATE_HZ
    from host.tasks.spec import load_task
    from tools.cmd_demo import ProgressBar

    sc = load_scenario(args.scenario)
    case = parse_case(sc, args.scenario)
    if args.task:
        case = replace(case, task=load_task(args.task))
    if args.rate_hz is not None:
        if not 0 < args.rate_hz <= MAX_RATE_HZ:
            raise UmarmError(f"--rate-hz {args.rate_hz:g}: expected a rate in (0, {MAX_RATE_HZ:g}] Hz")
        case = replace(case, rate_hz=args.rate_hz)
    arm = load_arm(args.arm or case.arm)
    folder = RunFolder.create(args.out, command="hil")
    bar = ProgressBar(f"umarm hil: {sc.name}")
    print(f"umarm hil: {sc.name!r}, task {case.task.name!r}, {case.rate_hz:g} Hz, {args.clock} time; run "
          f"folder {folder.root}", file=sys.stderr)
    try:
        res = run_system(arm, case.task, folder.root, rate_hz=case.rate_hz, scenario=sc, progress=bar,
                         host_config=case.host_config, duration_s=case.duration_s, linger_s=case.linger_s,
                         clock=args.clock, seed=args.seed, keep_transmissions=args.clock == "virtual")
    finally:
        bar.close()
    out = figures(res, sc if args.seed is None else replace(sc, seed=args.seed), case)
    from bench.hil_case import check

    out["expectations"] = check(case, out)
    from host.logging.summary import write_summary

    write_summary(folder.root / "hil.json", out)
    if args.json:
        print(json.dumps(out))
    else:
        print(_text(out))
    return 0 if all(e["ok"] for e in out["expectations"]) else 1


def figures(res: Any, sc: Any, case: Any) -> dict[str, Any]:
    """The figures of ``KEYS`` (less the expectations) from a finished ``SystemRun``."""
    import numpy as np

    from bench.hil_case import detections, limit_violations
    from bench.traces import read_trace
    from host.logging.can_trace import trace_digest
    from host.model.arm import load_arm

    s = res.summary
    bench = json.loads(Path(res.bench_report).read_text(encoding="utf-8"))
    m = load_arm(case.arm).morph
    lo, hi = np.asarray(m.p_min_pa) * 1e-3, np.asarray(m.p_max_pa) * 1e-3
    frames = read_trace(res.trace)
    can = s["can"]
    cosim = bench.get("cosim")
    unaccounted = int(bench["frames"].get("unaccounted", 0))
    if cosim is not None:  # lock-step: every frame is counted on both sides, exactly
        unaccounted += abs(can["frames_tx"] - cosim["host_frames"])
        unaccounted += abs(cosim["frames_to_host"] - can["frames_rx"] - cosim["dropped_after_host_stop"]
                           - cosim["undelivered_at_end"])
    else:  # real time: what the host sent reached the bench (its later frames the host no longer reads)
        unaccounted += abs(can["frames_tx"] - bench["bus"]["frames_from_bus"])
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
        "tip_rmse_mm": s["metrics"]["tip_rmse_mm"],
        "trace_sha256": trace_digest(res.trace),
        "sim_time_s": bench["sim_time_s"],
        "wall_time_s": round(res.wall_time_s, 3),
        "run_dir": str(res.run_dir),
    }


def _text(out: dict[str, Any]) -> str:
    lines = [f"result       exit {out['exit_code']}: {out['stop_cause']}",
             f"timing       {out['rate_hz']:g} Hz ({out['clock']} time), {out['cycles']} cycles, loop rate "
             f"{out['loop_rate_hz']} Hz, deadline misses {out['deadline_misses']}, node lost after "
             f"{out['supervision_lost_after_cycles']} silent cycles",
             f"safety       highest chamber {max(out['max_chamber_kpa']):.1f} kPa, limit violations "
             f"{out['limit_violations']}, frames unaccounted {out['frames_unaccounted']}"]
    for d in out["detections"]:
        when = "not stopped for" if d["detect_ms"] is None else (
            f"stop {d['detect_ms']:.1f} ms = {d['detect_cycles']:.2f} cycles after its start")
        lines.append(f"detection    {d['fault']}: {when}")
    lines.append(f"run          {out['sim_time_s']:.2f} s simulated in {out['wall_time_s']:.2f} s; trace "
                 f"sha256 {out['trace_sha256'][:16]}...; {out['run_dir']}")
    for e in out["expectations"]:
        verdict = "ok  " if e["ok"] else "FAIL"
        lines.append(f"{verdict}         {e['name']} = {e['expected']!r} (got {e['actual']!r})")
    return "\n".join(lines)
