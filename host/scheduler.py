"""Absolute-deadline cycle scheduler: deadline k is t0 + k * period, whatever happened before.

Why absolute deadlines: sleeping "period minus compute time" accumulates every wake-up error, so a
150 Hz loop drifts against the nodes' 6.667 ms status period. Here a late cycle is counted (lateness,
miss) and the next deadline is still on the grid; cycles whose deadline already passed by more than one
period are skipped (counted as misses), never run back-to-back to catch up, because a burst of stale
SYNC frames would be worse for the nodes than one missing.

The clock and sleep are injectable so tests can drive the scheduler with a deterministic clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

MAX_RATE_HZ = 1000.0


@dataclass(frozen=True)
class Tick:
    cycle: int  # index on the deadline grid (skipped cycles leave gaps)
    deadline_ns: int  # absolute, clock units
    wake_ns: int
    t_s: float  # deadline relative to start, seconds (the controller's time base)

    @property
    def lateness_ns(self) -> int:
        return self.wake_ns - self.deadline_ns


@dataclass
class TimingStats:
    """Per-cycle records kept in preallocated-growth lists; converted to arrays only for reports."""

    compute_ns: list[int] = field(default_factory=list)
    lateness_ns: list[int] = field(default_factory=list)
    misses: int = 0
    skipped: int = 0
    cycles: int = 0

    def summary(self) -> dict[str, float | int]:
        c = np.asarray(self.compute_ns, float) / 1e3
        lat = np.asarray(self.lateness_ns, float) / 1e3

        def pct(a: np.ndarray, q: float) -> float:
            return float(np.percentile(a, q)) if a.size else 0.0

        return {
            "cycles": self.cycles,
            "deadline_misses": self.misses,
            "skipped_cycles": self.skipped,
            "compute_us_p50": pct(c, 50),
            "compute_us_p99": pct(c, 99),
            "compute_us_max": float(c.max()) if c.size else 0.0,
            "lateness_us_p50": pct(lat, 50),
            "lateness_us_p99": pct(lat, 99),
            "lateness_us_max": float(lat.max()) if lat.size else 0.0,
        }


class Scheduler:
    """Yields :class:`Tick` at absolute deadlines; call :meth:`done` when a cycle's work is finished.

    A cycle misses its deadline when its work ends after the next deadline (it overran its slot).
    """

    def __init__(
        self,
        rate_hz: float,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        sleep_s: Callable[[float], None] = time.sleep,
        spin_ns: int = 0,
    ) -> None:
        if not (0.0 < rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"rate {rate_hz} Hz outside (0, {MAX_RATE_HZ:g}]")
        self.period_ns = round(1e9 / rate_hz)
        self.clock_ns = clock_ns
        self.sleep_s = sleep_s
        self.spin_ns = spin_ns  # busy-wait the last spin_ns before a deadline (0: sleep only)
        self.stats = TimingStats()
        self.t0_ns: int | None = None
        self._next = 0
        self._current: Tick | None = None

    @property
    def next_cycle(self) -> int:
        return self._next

    @property
    def period_s(self) -> float:
        return self.period_ns * 1e-9

    def start(self, t0_ns: int | None = None) -> None:
        self.t0_ns = self.clock_ns() if t0_ns is None else t0_ns
        self._next = 0

    def wait(self) -> Tick:
        """Sleep until the next deadline on the grid and return its tick."""
        if self.t0_ns is None:
            self.start()
        assert self.t0_ns is not None
        now = self.clock_ns()
        k = self._next
        deadline = self.t0_ns + k * self.period_ns
        if now - deadline >= self.period_ns:
            # More than a whole period late: skip the stale slots and land on the latest one that started.
            behind = (now - deadline) // self.period_ns
            self.stats.skipped += int(behind)
            self.stats.misses += int(behind)
            k += int(behind)
            deadline = self.t0_ns + k * self.period_ns
        while True:
            remaining = deadline - now
            if remaining <= 0:
                break
            if remaining > self.spin_ns:
                self.sleep_s((remaining - self.spin_ns) * 1e-9)
            now = self.clock_ns()
        self._next = k + 1
        tick = Tick(cycle=k, deadline_ns=deadline, wake_ns=now, t_s=k * self.period_ns * 1e-9)
        self._current = tick
        return tick

    def done(self) -> int:
        """Record the finished cycle; returns its compute time in ns."""
        tick = self._current
        if tick is None:
            return 0
        end = self.clock_ns()
        compute = end - tick.wake_ns
        self.stats.compute_ns.append(compute)
        self.stats.lateness_ns.append(tick.lateness_ns)
        self.stats.cycles += 1
        if end > tick.deadline_ns + self.period_ns:
            self.stats.misses += 1
        self._current = None
        return compute
