"""Real-time wake-up lateness of a 150 Hz cycle: the old blocking host loop against the asyncio host's.

Run: ``python -m benchmarks.wakeup [--seconds 5] [--rate-hz 150]``. Three loops on absolute deadlines,
each for ``--seconds``, one JSON line each: lateness p50 / p99 / max in microseconds and the CPU share of
one core the loop used:

* ``time.sleep``: the blocking loop the host had before it became an asyncio program;
* ``asyncio call_at``: a bare loop timer per deadline (epoll counts its timeout in whole milliseconds);
* ``asyncio scheduler``: ``host.scheduler.Scheduler`` as the host runs it -- wake ``spin_s`` (1 ms)
  early on a timer, then yield to the loop until the deadline.

Figures only: they depend on the machine and its load (docs/bench.md has the measured ones).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time

import numpy as np


def _figures(name: str, late_ns: list[int], cpu_s: float, wall_s: float) -> dict[str, object]:
    a = np.asarray(late_ns, float) / 1e3
    return {
        "loop": name,
        "cycles": len(late_ns),
        "lateness_us_p50": round(float(np.percentile(a, 50)), 1),
        "lateness_us_p99": round(float(np.percentile(a, 99)), 1),
        "lateness_us_max": round(float(a.max()), 1),
        "cpu_share": round(cpu_s / wall_s, 3),
    }


def sleep_loop(rate: float, seconds: float) -> dict[str, object]:
    period = round(1e9 / rate)
    t0 = time.monotonic_ns()
    late = []
    c0 = time.process_time()
    for k in range(1, int(seconds * rate)):
        deadline = t0 + k * period
        now = time.monotonic_ns()
        if deadline > now:
            time.sleep((deadline - now) * 1e-9)
        late.append(time.monotonic_ns() - deadline)
    return _figures("time.sleep", late, time.process_time() - c0, (time.monotonic_ns() - t0) * 1e-9)


async def _call_at_loop(rate: float, seconds: float) -> dict[str, object]:
    loop = asyncio.get_running_loop()
    period = 1.0 / rate
    t0 = loop.time()
    late = []
    c0 = time.process_time()
    for k in range(1, int(seconds * rate)):
        deadline = t0 + k * period
        fut = loop.create_future()
        loop.call_at(deadline, fut.set_result, None)
        await fut
        late.append(round((loop.time() - deadline) * 1e9))
    return _figures("asyncio call_at", late, time.process_time() - c0, loop.time() - t0)


async def _scheduler_loop(rate: float, seconds: float, spin_s: float) -> dict[str, object]:
    from host.scheduler import Scheduler

    loop = asyncio.get_running_loop()
    s = Scheduler(rate, spin_s=spin_s)
    s.start()
    late = []
    t0, c0 = loop.time(), time.process_time()
    for _ in range(int(seconds * rate)):
        late.append((await s.wait()).lateness_ns)
        s.done()
    return _figures(
        f"asyncio scheduler, spin {spin_s * 1e3:g} ms", late[1:], time.process_time() - c0, loop.time() - t0
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate-hz", type=float, default=150.0)
    args = ap.parse_args()
    for row in (
        sleep_loop(args.rate_hz, args.seconds),
        asyncio.run(_call_at_loop(args.rate_hz, args.seconds)),
        asyncio.run(_scheduler_loop(args.rate_hz, args.seconds, 0.0)),
        asyncio.run(_scheduler_loop(args.rate_hz, args.seconds, 0.001)),
    ):
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
