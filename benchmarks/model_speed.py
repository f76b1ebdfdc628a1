"""Benchmark: median time of one evaluation of K_q, C_x and J_c (the host's per-cycle model cost).

Run: ``python -m benchmarks.model_speed [--n 3000] [--arm baseline]``. Prints figures; asserts nothing:
wall-clock speed on a shared 2-core machine is a measurement, not a test. The goal in issue #2 is a
median of at most 200 us for ``ArmModel.evaluate`` (FK, J, K_q with gravity, C_q, C_x, J_c, principal
compliances and energies together).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from host.model import ArmModel, load_arm


def median_us(fn: Callable[[], object], n: int) -> float:
    for _ in range(min(200, n)):  # warm caches and numpy dispatch
        fn()
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    return statistics.median(samples) / 1e3


def _cases(arm: ArmModel, rng: np.random.Generator) -> list[tuple[str, Callable[[], object]]]:
    q0, p0 = arm.default_state()
    q = rng.uniform(0.5 * arm.q_min, 0.5 * arm.q_max)
    p = arm.trailing_pressures(q, rng.uniform(0.4 * arm.p_max, 0.6 * arm.p_max)[:12])
    u = arm.leading(p)
    return [
        ("evaluate(q=0, default p)  [K_q, C_x, J_c]", lambda: arm.evaluate(q0, p0)),
        ("evaluate(random q, p)     [K_q, C_x, J_c]", lambda: arm.evaluate(q, p)),
        ("evaluate(random q, p, gravity=False)", lambda: arm.evaluate(q, p, gravity=False)),
        ("evaluate_leading(q, u)  (+ trailing solve)", lambda: arm.evaluate_leading(q, u)),
        ("stiffness(q, p)  K_q only", lambda: arm.stiffness(q, p)),
        ("fk(q)", lambda: arm.fk(q)),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=3000, help="timed calls per figure")
    parser.add_argument("--arm", action="append",
                        help="morphology (repeatable); default baseline and s_curve")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"{'arm':10s} {'call':44s} {'median us':>10s}")
    for name in args.arm or ["baseline", "s_curve"]:
        for label, fn in _cases(load_arm(name), rng):
            print(f"{name:10s} {label:44s} {median_us(fn, args.n):10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
