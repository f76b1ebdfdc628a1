"""``umarm perf``: how long one control cycle's work takes on this machine (printed, never asserted).

umarm perf --json            # controller_step_us_p50 / _p99 (goal p99 <= 300 us), model_eval_us_median
                             # (goal <= 60 us), host_cycle_us_p50 / _p99 (read-to-send, goal p99 <= 1 ms)
"""

from __future__ import annotations

import argparse
import json

from dbc.table import CONTROL_RATE_HZ
from tools.argtypes import positive_float, positive_int


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", default="baseline", help="arm morphology (built-in name or TOML path)")
    p.add_argument("--iterations", type=positive_int, default=3000,
                   help="controller steps to time (default 3000)")
    p.add_argument("--rate-hz", type=positive_float, default=CONTROL_RATE_HZ,
                   help="control rate (default: the DBC's UmarmControlRateHz, %(default)g Hz)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--lockstep",
        metavar="TASK",
        help="also run TASK (e.g. figure8) closed on the "
        "quasi-static model plant and report tip RMSE, compliance error and energy",
    )


def run(args: argparse.Namespace) -> int:
    from host.model.arm import load_arm
    from host.perf import measure
    from umarm_errors import UmarmError

    if args.iterations < 10:
        raise UmarmError(f"--iterations {args.iterations}: expected at least 10")
    arm = load_arm(args.arm)
    result = measure(arm, iterations=args.iterations, rate_hz=args.rate_hz, warmup=min(100, args.iterations))
    if args.lockstep:
        from experiments.figure8 import tracking_start_s
        from host.lockstep import run_quasi_static
        from host.tasks.spec import load_task

        task = load_task(args.lockstep)
        run_ = run_quasi_static(arm, task, rate_hz=args.rate_hz)
        after = tracking_start_s(task)
        result["lockstep"] = {"task": task.name, "after_s": after, **run_.figures(after)}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            print(f"{k:34s} {v:.1f}" if isinstance(v, float) else f"{k:34s} {v}")
    return 0
