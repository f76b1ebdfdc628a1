"""The absolute-deadline scheduler on a simulated clock (``bench.virtual_time``): deadlines stay on the
grid whatever the wake-up error and compute time, overruns are counted, stale slots are skipped rather
than burst, and on a clock that only moves when the loop waits the spin turns into a plain wait."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from bench.virtual_time import run_virtual
from host.scheduler import Scheduler


class LateWakeups:
    """A world that wakes the loop up to ``late_ns`` after the timer it waited for (a loaded OS)."""

    def __init__(self, late_ns: int = 0, seed: int = 1) -> None:
        self.late_ns = late_ns
        self.rng = np.random.default_rng(seed)
        self.stall_ns = 0  # added once to the next wait

    def advance(self, now_ns: int, limit_ns: int | None) -> int:
        assert limit_ns is not None
        extra = int(self.rng.integers(0, self.late_ns + 1)) if self.late_ns else 0
        extra, self.stall_ns = extra + self.stall_ns, 0
        return limit_ns + extra


def test_deadlines_never_drift_with_late_wakeups() -> None:
    world = LateWakeups(late_ns=400_000)  # up to 0.4 ms late wake-ups

    async def main() -> None:
        s = Scheduler(150.0)
        s.start()
        t0 = s.t0_ns
        for k in range(5_000):
            tick = await s.wait()
            assert tick.cycle == k
            assert tick.deadline_ns == t0 + round(k * 1e9 / 150.0)  # on the grid, not the last wake-up
            assert 0 <= tick.lateness_ns <= 400_000
            await asyncio.sleep(0.001)  # a cycle's work: 1 ms of loop time
            s.done()
        st = s.stats.summary()
        assert st["deadline_misses"] == 0 and st["cycles"] == 5_000
        assert 1000.0 <= st["compute_us_p50"] <= 1400.0  # measured from the wake-up on the loop's clock
        assert tick.deadline_ns - t0 == round(4_999 * 1e9 / 150.0)  # exactly 150 Hz, no rounded period

    run_virtual(main(), world)


def test_overrun_is_a_miss_and_stale_slots_are_skipped() -> None:
    world = LateWakeups()

    async def main() -> None:
        s = Scheduler(100.0)  # 10 ms
        s.start()
        await s.wait()
        await asyncio.sleep(0.012)  # overruns into the next slot
        s.done()
        assert s.stats.misses == 1
        tick = await s.wait()  # slot 1 started 2 ms ago: run it now, late, rather than skip
        assert tick.cycle == 1 and tick.lateness_ns == 2_000_000
        s.done()
        world.stall_ns = 35_000_000  # a long stall before the next wake-up: slots 2, 3 and 4 go stale
        await asyncio.sleep(0.001)
        tick = await s.wait()
        assert tick.cycle == 4  # the newest slot that already started, no burst of catch-up cycles
        assert s.stats.skipped == 2
        assert tick.deadline_ns == s.t0_ns + 4 * 10_000_000

    run_virtual(main(), world)


def test_spin_on_a_simulated_clock_waits_for_the_deadline_exactly() -> None:
    """With the deployed 1 ms spin the wake-up on a simulated clock is the deadline itself: yielding to a
    loop whose clock does not move cannot reach it, so the scheduler waits on a timer instead."""

    async def main() -> list[int]:
        s = Scheduler(150.0, spin_s=0.001)
        s.start()
        lateness = []
        for _ in range(300):
            lateness.append((await s.wait()).lateness_ns)
            s.done()
        return lateness

    assert set(run_virtual(main())) == {0}


def test_spin_on_the_real_clock_wakes_within_the_spin() -> None:
    """On the wall clock the spin ends at the deadline (never before it)."""

    async def main() -> list[int]:
        s = Scheduler(150.0, spin_s=0.001)
        s.start()
        out = []
        for _ in range(30):
            out.append((await s.wait()).lateness_ns)
            s.done()
        return out

    assert min(asyncio.run(main())) >= 0


@pytest.mark.parametrize("rate", [0.0, -5.0, 1000.5])
def test_rate_is_bounded(rate: float) -> None:
    with pytest.raises(ValueError, match="Hz"):
        Scheduler(rate)


def test_1khz_grid() -> None:
    async def main() -> Scheduler:
        s = Scheduler(1000.0, spin_s=0.001)  # the spin is capped at half the period
        s.start()
        for _ in range(2000):
            await s.wait()
            await asyncio.sleep(0.0003)
            s.done()
        return s

    s = run_virtual(main(), LateWakeups(late_ns=50_000))
    assert s.stats.misses == 0
    assert s.period_ns == 1_000_000 and s.spin_ns == 500_000
