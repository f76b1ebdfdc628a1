"""Whole-system timing in one process: the real host at 150 Hz and the bench thread, per GIL switch interval.

Run: ``python tools/bench_system.py [--seconds 10] [--repeat 2] [--lost-after 3] [--nice -10]
[--processes 1|2]`` (2: the bench in a child process on a ``unix:`` bus; the switch interval then only
affects the host's process). For each
switch interval (0.5 ms, the ``bench.system`` default, and Python's 5 ms) it runs the shipped figure-8
(one 8 s loop) through ``bench.system.run_system`` and prints one JSON line: exit code, control cycles,
deadline misses, skipped cycles, host compute and lateness p99, achieved loop rate, wire load, the
bench's busy fraction and worst lag, and the load average before the run. Figures only, no assertions:
they depend on the machine and on whatever else runs on it (docs/bench.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import replace


def main() -> int:
    from bench.system import raised_priority, run_system
    from experiments.figure8 import figure8_task
    from host.config import HostConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="control-phase length per run (default 10)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per switch interval (default 2)")
    ap.add_argument("--lost-after", type=int, default=3, help="supervision lost_after_cycles (default 3)")
    ap.add_argument("--nice", type=int, default=0, help="nice value for the runs (default 0 = unchanged)")
    ap.add_argument("--processes", type=int, choices=(1, 2), default=1,
                    help="1: bench in a thread (default); 2: bench in a child process on a unix: bus")
    args = ap.parse_args()
    base = HostConfig()
    cfg = replace(base, supervision=replace(base.supervision, lost_after_cycles=args.lost_after))
    task = figure8_task(1, 8.0)
    for k in range(args.repeat):
        for sw in (0.0005, 0.005):
            load = os.getloadavg()[0]
            print(f"run {k + 1}/{args.repeat}, switch interval {sw * 1e3:g} ms ...", file=sys.stderr)
            with tempfile.TemporaryDirectory() as tmp, raised_priority(args.nice) as nice:
                r = run_system("baseline", task, tmp, host_config=cfg, duration_s=args.seconds,
                               switch_interval_s=sw, processes=args.processes)
            t, sy = r.summary["timing"], r.summary["system"]
            pc = sy["bench_pacing"]
            print(json.dumps({
                "processes": args.processes,
                "switch_ms": sw * 1e3, "nice": nice, "loadavg_1min": round(load, 2), "exit": r.exit_code,
                "cycles": t["cycles"], "deadline_misses": t["deadline_misses"],
                "skipped": t["skipped_cycles"],
                "compute_us_p50": round(t["compute_us_p50"]), "compute_us_p99": round(t["compute_us_p99"]),
                "lateness_us_p99": round(t["lateness_us_p99"]),
                "loop_rate_hz": None if sy["loop_rate_hz"] is None else round(sy["loop_rate_hz"], 1),
                "bus_load": round(sy["bus_load"], 3),
                "bench_busy": round(pc.get("busy_s", 0.0) / max(pc.get("sim_time_s", 0.0), 1e-9), 3),
                "bench_max_lag_ms": round(pc.get("max_lag_ms", 0.0), 1),
                "host_cpu": round(sy["host_thread_cpu_s"] / max(sy["host_wall_s"], 1e-9), 3),
                "bench_cpu": round(pc.get("thread_cpu_s", 0.0) / max(pc.get("sim_time_s", 0.0), 1e-9), 3),
                "stop": (r.summary["stop_cause"] or "")[:70]}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
