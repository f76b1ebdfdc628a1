"""Soak: a long figure-8 on a lossy, jittery bus at 150 Hz in virtual time, memory sampled every minute.

Run: ``python -m benchmarks.soak [--minutes 60] [--loss 0.01] [--jitter-ms 0.5] [--seed 1] [--out DIR]``.
The real host (deployed supervision, logging, rerun recording) flies the shipped figure-8 against the
emulated arm for ``--minutes`` of simulated control while every message, both directions, loses frames at
random with probability ``--loss`` and is delayed by up to ``--jitter-ms``. Every simulated minute the
process's resident memory is read (/proc/self/statm). At the end one JSON object (also ``soak.json`` in
the run folder): RSS start / end / peak and its slope per minute after the first minute (goal: flat within
5 %), frames unaccounted (goal 0), true chamber pressure samples above a muscle's limit (goal 0),
deadline misses (goal 0 in virtual time), how the run ended, the recording's size and the wall time.

The host runs with ``policy = "hold-others"``: at 1 % independent loss a node misses 3 status frames in
a row about once per 4-5 simulated minutes across the 24 nodes (1e-6 per node and cycle; the 5-minute
soak stopped at 34.5 s under go-safe), so a go-safe soak would end at its first such loss. Under
hold-others that node's pair leaves the loop and rejoins, and the run goes on; the count is reported.

Why a script and not a test: an hour of simulation is an hour and more of CPU; the suite runs the same
code for a few simulated seconds (tests/system/test_soak.py), and ``.ci/run`` runs a 5-minute soak with
``--check`` after the suite. Exit codes: 0 the task finished (and, with ``--check``, every goal held), 1 it
did not finish (a stop, a signal) or, with ``--check``, a goal was missed (each one is named on stderr),
2 bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

SCENARIO = """\
# Written by benchmarks/soak.py: every message, both directions, loses frames and jitters.
[scenario]
name = "soak: {loss:g} loss and {jitter_ms:g} ms jitter everywhere"
seed = {seed}

[[faults]]
type = "frame_loss"
start_s = 0.0
probability = {loss}

[[faults]]
type = "latency"
start_s = 0.0
latency_s = 0.0
jitter_s = {jitter_s}
"""


def rss_mb() -> float:
    """Resident set size of this process now, MB (Linux)."""
    with open("/proc/self/statm", encoding="ascii") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def memory_figures(samples: list[tuple[float, float]]) -> dict[str, Any]:
    """Start (after the first simulated minute: imports, caches and compiled code settled), end, peak,
    least-squares slope per minute and the relative growth from start to end."""
    import numpy as np

    if not samples:
        return {"samples": 0}
    settled = [s for s in samples if s[0] >= 60.0] or samples
    t = np.array([s[0] for s in settled]) / 60.0
    m = np.array([s[1] for s in settled])
    slope = float(np.polyfit(t, m, 1)[0]) if len(settled) >= 2 else 0.0
    return {"samples": len(samples), "rss_start_mb": round(float(m[0]), 1),
            "rss_end_mb": round(float(m[-1]), 1),
            "rss_peak_mb": round(max(s[1] for s in samples), 1), "rss_slope_mb_per_min": round(slope, 3),
            "rss_growth": round(float(m[-1] / m[0] - 1.0), 4),
            "rss_mb_by_minute": [[round(a / 60.0, 2), round(b, 1)] for a, b in samples]}


RSS_GROWTH_GOAL = 0.05  # resident memory from the first simulated minute to the end: flat within 5 %


def finished(fig: dict[str, Any]) -> bool:
    """The host ran its task to the end: exit 0 alone is not that (a SIGTERM'd host exits 0 too)."""
    return fig["exit_code"] == 0 and "finished" in str(fig["stop_cause"])


def missed_goals(fig: dict[str, Any]) -> list[str]:
    """The soak's goals (issue 12) that these figures miss, each as one line; empty when all hold."""
    missed = []
    if not finished(fig):
        missed.append(f"the task did not finish: exit {fig['exit_code']}, stop cause {fig['stop_cause']!r}")
    for key in ("frames_unaccounted", "true_limit_violations", "deadline_misses"):
        if fig[key] != 0:
            missed.append(f"{key} = {fig[key]}, expected 0")
    if fig.get("samples", 0) < 2:
        missed.append(f"{fig.get('samples', 0)} memory sample(s): a slope needs at least 2 simulated minutes")
    elif abs(fig["rss_growth"]) > RSS_GROWTH_GOAL:
        missed.append(f"RSS grew {fig['rss_growth']:+.1%} from {fig['rss_start_mb']} to "
                      f"{fig['rss_end_mb']} MB after the first minute, expected within {RSS_GROWTH_GOAL:.0%}")
    return missed


def run(minutes: float, loss: float, jitter_ms: float, seed: int, out: Path | None,
        log: Any = sys.stderr, rrd: bool = True) -> dict[str, Any]:
    from bench.hil_case import frames_unaccounted
    from bench.scenario import load_scenario
    from bench.system import run_system
    from experiments.figure8 import figure8_task
    from host.config import HostConfig
    from host.runlog.run_folder import RunFolder
    from host.runlog.summary import write_summary

    folder = RunFolder.create(out, command="soak")
    path = folder.root / "scenario.toml"
    path.write_text(SCENARIO.format(loss=loss, jitter_ms=jitter_ms, jitter_s=jitter_ms * 1e-3, seed=seed),
                    encoding="utf-8")
    sc = load_scenario(path)
    duration = minutes * 60.0
    task = figure8_task()
    samples: list[tuple[float, float]] = []
    t0 = time.monotonic()
    next_sample = [0.0]

    def progress(done: float, total: float) -> None:
        if done >= next_sample[0]:
            samples.append((done, rss_mb()))
            next_sample[0] += 60.0
            print(f"soak: {done / 60:5.1f} of {total / 60:g} simulated min, RSS {samples[-1][1]:.1f} MB, "
                  f"{time.monotonic() - t0:.0f} s wall", file=log, flush=True)

    cfg = HostConfig()
    cfg = replace(cfg, supervision=replace(cfg.supervision, policy="hold-others"),
                  logging=replace(cfg.logging, rrd=rrd))
    res = run_system("baseline", task, folder.root, scenario=sc, progress=progress, duration_s=duration,
                     clock="virtual", host_config=cfg)
    after = rss_mb()  # the run's recordings and logs closed: what it held to the end is released by now
    bench = json.loads(Path(res.bench_report).read_text(encoding="utf-8"))
    s = res.summary
    out_fig = {
        "minutes": minutes, "loss": loss, "jitter_ms": jitter_ms, "seed": seed, "rrd": rrd,
        "exit_code": res.exit_code, "stop_cause": s["stop_cause"],
        "cycles": s["timing"]["cycles"], "deadline_misses": s["timing"]["deadline_misses"],
        "frames_unaccounted": frames_unaccounted(s, bench),
        "true_limit_violations": bench["true_limit_violations"],
        "max_chamber_kpa": max(bench["max_chamber_kpa"]),
        "frames_lost_by_fault": sum(n for acts in bench["faults"]["counts"].values() for k, n in acts.items()
                                    if k.startswith("lost")),
        "tip_rmse_mm": s["metrics"]["tip_rmse_mm"],
        "node_losses": s["node_faults"]["lost_total"],  # times a node was lost (its pair held, rejoined)
        **memory_figures(samples), "rss_after_run_mb": round(after, 1),
        "rrd_mb": round(folder.recording.stat().st_size / 1e6, 1) if folder.recording.exists() else None,
        "wall_time_s": round(time.monotonic() - t0, 1), "run_dir": str(folder.root),
    }
    write_summary(folder.root / "soak.json", out_fig)
    return out_fig


def main(argv: list[str] | None = None) -> int:
    from umarm_errors import UmarmError

    ap = argparse.ArgumentParser(prog="python -m benchmarks.soak", description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="simulated minutes of control (default 60)")
    ap.add_argument("--loss", type=float, default=0.01, help="frame loss probability, every message (0.01)")
    ap.add_argument("--jitter-ms", type=float, default=0.5, help="delay 0..this on every frame (0.5)")
    ap.add_argument("--seed", type=int, default=1, help="scenario seed (default 1)")
    ap.add_argument("--out", type=Path, default=None, help="run folder (default runs/soak-<UTC time>)")
    ap.add_argument("--no-rrd", action="store_true", help="no rerun recording (to tell its memory apart)")
    ap.add_argument("--check", action="store_true",
                    help="exit 1 when a goal is missed (RSS flat within 5 %%, 0 frames unaccounted, 0 limit "
                         "violations, 0 deadline misses, task finished), naming each on stderr")
    args = ap.parse_args(argv)
    if not args.minutes > 0:
        print(f"--minutes {args.minutes:g}: expected a positive number of simulated minutes", file=sys.stderr)
        return 2
    try:
        fig = run(args.minutes, args.loss, args.jitter_ms, args.seed, args.out, rrd=not args.no_rrd)
    except UmarmError as exc:
        print(f"soak: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in fig.items() if k != "rss_mb_by_minute"}))
    missed = missed_goals(fig) if args.check else ([] if finished(fig) else missed_goals(fig)[:1])
    for line in missed:
        print(f"soak: goal missed: {line}", file=sys.stderr)
    if args.check and not missed:
        print("soak: every goal held", file=sys.stderr)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
