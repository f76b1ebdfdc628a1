"""The absolute-deadline scheduler on a deterministic clock: deadlines stay on the grid whatever the
sleep error and compute time, overruns are counted, stale slots are skipped rather than burst."""

from __future__ import annotations

import numpy as np
import pytest

from host.scheduler import Scheduler


class FakeClock:
    """Time advances only by sleeping (with a configurable oversleep) or by 'computing'."""

    def __init__(self, oversleep_ns: int = 0, rng: np.random.Generator | None = None) -> None:
        self.now = 1_000_000_000
        self.oversleep_ns = oversleep_ns
        self.rng = rng

    def clock(self) -> int:
        return self.now

    def sleep(self, s: float) -> None:
        extra = self.oversleep_ns if self.rng is None else int(self.rng.integers(0, self.oversleep_ns + 1))
        self.now += int(s * 1e9) + extra

    def compute(self, ns: int) -> None:
        self.now += ns


def test_deadlines_never_drift_with_jittery_sleep() -> None:
    clk = FakeClock(oversleep_ns=400_000, rng=np.random.default_rng(1))  # up to 0.4 ms late wake-ups
    s = Scheduler(150.0, clock_ns=clk.clock, sleep_s=clk.sleep)
    s.start()
    t0 = s.t0_ns
    for k in range(10_000):
        tick = s.wait()
        assert tick.cycle == k
        assert tick.deadline_ns == t0 + k * s.period_ns  # on the grid, not relative to the last wake-up
        assert 0 <= tick.lateness_ns <= 400_000
        clk.compute(1_000_000)
        s.done()
    st = s.stats.summary()
    assert st["deadline_misses"] == 0 and st["cycles"] == 10_000
    assert st["compute_us_p50"] == pytest.approx(1000.0)  # compute is measured from the wake-up
    # after 10 000 cycles the last deadline is exactly 10 000 periods after the first
    assert tick.deadline_ns - t0 == 9_999 * s.period_ns


def test_overrun_is_a_miss_and_stale_slots_are_skipped() -> None:
    clk = FakeClock()
    s = Scheduler(100.0, clock_ns=clk.clock, sleep_s=clk.sleep)  # 10 ms
    s.start()
    s.wait()
    clk.compute(12_000_000)  # overruns into the next slot
    s.done()
    assert s.stats.misses == 1
    tick = s.wait()  # slot 1 started 2 ms ago: run it now, late, rather than skip
    assert tick.cycle == 1 and tick.lateness_ns == 2_000_000
    s.done()
    clk.compute(35_000_000)  # a long stall: slots 2, 3, 4 are stale
    tick = s.wait()
    assert tick.cycle == 4  # the newest slot that already started, no burst of catch-up cycles
    assert s.stats.skipped == 2
    assert tick.deadline_ns == s.t0_ns + 4 * s.period_ns


@pytest.mark.parametrize("rate", [0.0, -5.0, 1000.5])
def test_rate_is_bounded(rate: float) -> None:
    with pytest.raises(ValueError, match="Hz"):
        Scheduler(rate)


def test_1khz_grid() -> None:
    clk = FakeClock(oversleep_ns=50_000)
    s = Scheduler(1000.0, clock_ns=clk.clock, sleep_s=clk.sleep)
    s.start()
    for _ in range(2000):
        s.wait()
        clk.compute(300_000)
        s.done()
    assert s.stats.misses == 0
    assert s.period_ns == 1_000_000
