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

from bench.hil_case import KEYS
from tools.argtypes import non_negative_int, positive_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML (bench/scenarios/hil/*.toml): faults, [hil] and [expect]")
    p.add_argument("--task", help="task name or TOML path (default: the scenario's [hil] task)")
    p.add_argument("--arm", help="arm morphology (default: the scenario's, else baseline)")
    p.add_argument("--clock", choices=("virtual", "realtime"), default="virtual",
                   help="virtual: lock-step, deterministic (default); realtime: bench process, wall clock")
    p.add_argument("--rate-hz", type=positive_float,
                   help="host control rate (default: the scenario's, else 150)")
    p.add_argument("--seed", type=non_negative_int,
                   help="replaces the scenario's seed (faults, noise, clock drift)")
    p.add_argument("--out", help="run folder (default runs/hil-<UTC time>)")
    p.add_argument("--json", action="store_true", help=f"print one JSON object ({', '.join(KEYS[:6])}, ...)")


def run(args: argparse.Namespace) -> int:
    from bench.hil_case import run_case
    from host.rates import check_rate_hz
    from tools.progress import ProgressBar

    if args.rate_hz is not None:
        check_rate_hz(args.rate_hz)
    bar = ProgressBar(f"umarm hil: {Path(args.scenario).stem}")
    try:
        result = run_case(args.scenario, args.out, clock=args.clock, seed=args.seed, task=args.task,
                          arm=args.arm, rate_hz=args.rate_hz, progress=bar,
                          announce=lambda text: print(f"umarm hil: {text}", file=sys.stderr))
    finally:
        bar.close()
    out = result.figures
    if args.json:
        print(json.dumps(out))
    else:
        print(_text(out))
    return 0 if result.ok else 1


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
