"""``umarm step-response``: the node regulator's step response into a fixed volume.

Reports, for the standard and the high-flow node, the 10-90 % rise time, the overshoot (goal <= 5 %)
and the steady-state error (goal <= 1 kPa) of the true chamber pressure. Exit status 1 when a goal
is missed. The simulation is in node_emulator/step_response.py.
"""

from __future__ import annotations

import argparse
import json

from node_emulator.config import load_config
from node_emulator.step_response import OVERSHOOT_GOAL, SS_ERROR_GOAL_KPA, step_response
from tools.argtypes import positive_float
from umarm_errors import UmarmError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, help="node parameter TOML (default: the packaged one)")
    parser.add_argument("--from-kpa", type=float, default=50.0, help="initial target, gauge kPa")
    parser.add_argument("--to-kpa", type=float, default=250.0, help="step target, gauge kPa")
    parser.add_argument("--volume-ml", type=positive_float, default=None,
                        help="fixed chamber volume (default: the arm muscle volume, [chamber] arm)")
    parser.add_argument("--nodes", default="1,9",
                        help="comma-separated node numbers (default 1,9: high-flow, standard)")
    parser.add_argument("--duration-s", type=positive_float, default=1.5,
                        help="simulated time after the step")
    parser.add_argument("--json", action="store_true", help="machine-readable output")


def _nodes(text: str) -> tuple[int, ...]:
    try:
        nodes = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UmarmError(f"--nodes {text!r}: expected comma-separated node numbers 1..24") from None
    if not nodes or not all(1 <= n <= 24 for n in nodes):
        raise UmarmError(f"--nodes {text!r}: expected comma-separated node numbers 1..24")
    return nodes


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    lim = cfg.limits
    for name, value in (("--from-kpa", args.from_kpa), ("--to-kpa", args.to_kpa)):
        if not lim.min_kpa <= value <= lim.max_kpa:
            raise UmarmError(f"{name} {value}: expected a target within the node limits "
                             f"[{lim.min_kpa}, {lim.max_kpa}] kPa")
    if args.from_kpa == args.to_kpa:
        raise UmarmError(f"--from-kpa and --to-kpa are both {args.to_kpa}: "
                         "a step needs two different targets")
    if args.volume_ml is not None and not args.volume_ml > 0:
        raise UmarmError(f"--volume-ml {args.volume_ml}: expected a volume > 0 ml")
    if not 0.5 <= args.duration_s <= 60:
        raise UmarmError(f"--duration-s {args.duration_s}: expected 0.5 .. 60 s")
    results = step_response(cfg, args.from_kpa, args.to_kpa, _nodes(args.nodes), args.volume_ml,
                            args.duration_s)
    ok = all(m.meets_goals for m in results)
    if args.json:
        print(json.dumps({"overshoot_goal": OVERSHOOT_GOAL, "steady_state_error_goal_kpa": SS_ERROR_GOAL_KPA,
                          "meets_goals": ok, "nodes": [m.as_dict() for m in results]}, indent=2))
    else:
        m0 = results[0]
        print(f"regulator step {m0.from_kpa:g} -> {m0.to_kpa:g} kPa into a fixed chamber volume")
        print(f"{'node':>4} {'variant':<10} {'volume':>8} {'rise 10-90':>11} {'overshoot':>10} "
              f"{'ss error':>10} {'settle 2%':>10}  goals")
        for m in results:
            print(f"{m.node:>4} {m.variant:<10} {m.volume_ml:>5.1f} ml {m.rise_time_s * 1e3:>8.1f} ms "
                  f"{m.overshoot * 100:>8.2f} % {m.steady_state_error_kpa:>6.2f} kPa "
                  f"{m.settle_time_2pct_s * 1e3:>7.0f} ms  {'ok' if m.meets_goals else 'MISSED'}")
        print(f"goals: overshoot <= {OVERSHOOT_GOAL * 100:g} %, "
              f"steady-state error <= {SS_ERROR_GOAL_KPA:g} kPa")
    return 0 if ok else 1
