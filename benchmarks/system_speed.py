"""Whole-system speed and timing: the demo's figure-8 in virtual time and in real time.

Run: ``python -m benchmarks.system_speed [--seconds 10] [--repeat 2] [--clock virtual,realtime]``. Each run is
the shipped figure-8 (one 8 s loop) through ``bench.system.run_system`` for ``--seconds`` of control and
prints one JSON line: clock, exit code, control cycles, deadline misses, skipped cycles, host compute and
lateness p99, achieved loop rate, wire load, simulated seconds per wall second (virtual time: ``sim_speed``,
the lock-step loop's; ``sim_per_cpu_s`` per CPU second of the whole run, start-up included;
``loop_sim_per_cpu_s`` per CPU second of the loop alone, what a shared machine does not blur) or the
bench's busy fraction and worst lag (real time), and the load average before the run. Figures only, no
assertions: real-time ones depend on the machine and on whatever else runs on it (docs/bench.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace


def main() -> int:
    from bench.system import run_system
    from experiments.figure8 import figure8_task
    from host.config import HostConfig
    from tools.cmd_demo import REALTIME_LOST_AFTER_CYCLES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="control-phase length per run (default 10)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per clock (default 2)")
    ap.add_argument("--clock", default="virtual,realtime", help="clocks to run (default virtual,realtime)")
    args = ap.parse_args()
    task = figure8_task(1, 8.0)
    for k in range(args.repeat):
        for clock in args.clock.split(","):
            cfg = HostConfig()
            if clock == "realtime":
                cfg = replace(cfg, supervision=replace(cfg.supervision,
                                                       lost_after_cycles=REALTIME_LOST_AFTER_CYCLES))
            load = os.getloadavg()[0]
            print(f"run {k + 1}/{args.repeat}, {clock} time ...", file=sys.stderr)
            cpu0 = time.process_time()
            with tempfile.TemporaryDirectory() as tmp:
                r = run_system("baseline", task, tmp, host_config=cfg, duration_s=args.seconds, clock=clock)
            cpu_s = time.process_time() - cpu0
            t, sy = r.summary["timing"], r.summary["system"]
            pc = sy["bench_pacing"]
            row = {"clock": clock, "loadavg_1min": round(load, 2), "exit": r.exit_code,
                   "cycles": t["cycles"], "deadline_misses": t["deadline_misses"],
                   "skipped": t["skipped_cycles"], "compute_us_p50": round(t["compute_us_p50"]),
                   "lateness_us_p99": round(t["lateness_us_p99"]),
                   "controller_step_us_p50": round(t["controller_step_us_p50"] or 0),
                   "loop_rate_hz": sy["loop_rate_hz"], "bus_load": round(sy["bus_load"], 3),
                   "wall_s": round(r.wall_time_s, 2), "stop": (r.summary["stop_cause"] or "")[:70]}
            if clock == "virtual":
                row["sim_speed"] = round(pc["sim_time_s"] / pc["wall_s"], 3)
                # per CPU second of this process (start-up included): what a shared machine does not blur
                row["sim_per_cpu_s"] = round(pc["sim_time_s"] / cpu_s, 3)
                # the lock-step loop alone (start-up, reports and plots excluded), per its CPU second
                row["loop_sim_per_cpu_s"] = round(pc["sim_time_s"] / max(pc.get("cpu_s", 0.0), 1e-9), 3)
            else:
                row["bench_busy"] = round(pc.get("busy_s", 0.0) / max(pc.get("sim_time_s", 0.0), 1e-9), 3)
                row["bench_max_lag_ms"] = round(pc.get("max_lag_ms", 0.0), 1)
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
