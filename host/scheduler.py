"""Absolute-deadline cycle scheduler on the event loop's clock: deadline k is t0 + k * period, whatever
happened before.

Why absolute deadlines: sleeping "period minus compute time" accumulates every wake-up error, so a
150 Hz loop drifts against the nodes' 6.667 ms status period. Here a late cycle is counted (lateness,
miss) and the next deadline is still on the grid; cycles whose deadline already passed by more than one
period are skipped (counted as misses), never run back-to-back to catch up, because a burst of stale
SYNC frames would be worse for the nodes than one missing.

Why the loop's clock (``loop.time()``) and a timer (``loop.call_at``) rather than ``time.sleep``: the
host is one asyncio program; frames and pose datagrams are handled by callbacks on the same loop while
the cycle task waits, and a loop whose clock is simulated (the bench's lock-step runner) then runs the
very same host in virtual time. Nothing here reads ``time.*``.

Why the spin (``spin_s``, real time only): epoll's timeout has a 1 ms granularity, so a bare
``call_at`` wakes about 0.6 ms late (p50, DESIGN.md). The scheduler therefore wakes ``spin_s`` early
and yields to the loop (``asyncio.sleep(0)``: frames arriving meanwhile are still handled) until the
deadline. A clock that does not move while we yield is not the wall clock but a simulated one; there
the scheduler waits for the deadline itself instead of spinning forever.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field

from host.rates import MAX_RATE_HZ
from host.realtime import CycleProbe
from host.streaming import Quantiles

TIMING_LO_NS, TIMING_HI_NS = 1e3, 1e11  # cycle timing percentiles to 0.1 % between 1 us and 100 s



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
    """Per-cycle compute time and lateness as bounded-memory percentiles (host.streaming: exact for the
    first 4096 cycles, to 0.1 % after), so an hour or a week of cycles costs the same memory."""

    compute_ns: Quantiles = field(default_factory=lambda: Quantiles(TIMING_LO_NS, TIMING_HI_NS))
    lateness_ns: Quantiles = field(default_factory=lambda: Quantiles(TIMING_LO_NS, TIMING_HI_NS))
    misses: int = 0
    skipped: int = 0
    cycles: int = 0

    def summary(self) -> dict[str, float | int]:
        c, lat = self.compute_ns, self.lateness_ns
        return {
            "cycles": self.cycles,
            "deadline_misses": self.misses,
            "skipped_cycles": self.skipped,
            "compute_us_p50": c.percentile(50) / 1e3,
            "compute_us_p99": c.percentile(99) / 1e3,
            "compute_us_p999": c.percentile(99.9) / 1e3,
            "compute_us_max": float(c.max) / 1e3 if c.count else 0.0,
            "lateness_us_p50": lat.percentile(50) / 1e3,
            "lateness_us_p99": lat.percentile(99) / 1e3,
            "lateness_us_p999": lat.percentile(99.9) / 1e3,
            "lateness_us_max": float(lat.max) / 1e3 if lat.count else 0.0,
        }


def to_ns(t_s: float) -> int:
    return round(t_s * 1e9)


class Scheduler:
    """Yields :class:`Tick` at absolute deadlines (``await wait()``); call :meth:`done` when a cycle's
    work is finished. ``clock``: seconds, the running loop's ``time`` (default).

    A cycle misses its deadline when its work ends after the next deadline (it overran its slot).
    """

    def __init__(self, rate_hz: float, clock: Callable[[], float] | None = None, spin_s: float = 0.0,
                 probe: CycleProbe | None = None) -> None:
        if not (0.0 < rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"rate {rate_hz} Hz outside (0, {MAX_RATE_HZ:g}]")
        if spin_s < 0.0:
            raise ValueError(f"spin {spin_s} s: expected >= 0")
        self.rate_hz = float(rate_hz)
        self.period_ns = round(1e9 / rate_hz)  # nominal; the grid itself is exact (grid_ns)
        self._clock = clock
        self.spin_ns = min(to_ns(spin_s), self.period_ns // 2)  # at fast rates at most half the period
        self.stats = TimingStats()
        self.t0_ns: int | None = None
        self._next = 0
        self._current: Tick | None = None
        self.probe = probe  # host.realtime: records each cycle's disturbances, decides nothing

    @property
    def next_cycle(self) -> int:
        return self._next

    @property
    def period_s(self) -> float:
        return self.period_ns * 1e-9

    def clock_ns(self) -> int:
        clock = self._clock or asyncio.get_running_loop().time
        return to_ns(clock())

    def grid_ns(self, k: int) -> int:
        """Deadline k relative to the start: k / rate exactly (to the ns), so 150 Hz is 150 Hz, not the
        149.99999 Hz of a rounded period."""
        return round(k * 1e9 / self.rate_hz)

    def start(self, t0_ns: int | None = None) -> None:
        self.t0_ns = self.clock_ns() if t0_ns is None else t0_ns
        self._next = 0

    def next_deadline(self) -> tuple[int, int]:
        """(cycle, deadline ns) of the next slot to run at the current time: skipped slots counted."""
        if self.t0_ns is None:
            self.start()
        assert self.t0_ns is not None
        now = self.clock_ns()
        k = self._next
        deadline = self.t0_ns + self.grid_ns(k)
        if now - deadline >= self.period_ns:
            # More than a whole period late: skip the stale slots and land on the latest one that started.
            latest = int((now - self.t0_ns) * self.rate_hz // 1e9)
            while self.t0_ns + self.grid_ns(latest) > now:  # float rounding at a slot boundary
                latest -= 1
            behind = latest - k
            self.stats.skipped += behind
            self.stats.misses += behind
            k = latest
            deadline = self.t0_ns + self.grid_ns(k)
        return k, deadline

    async def wait(self) -> Tick:
        """Wait until the next deadline on the grid and return its tick."""
        k, deadline = self.next_deadline()
        now = self.clock_ns()
        if deadline - now > self.spin_ns:
            await _until(deadline - self.spin_ns)
            now = self.clock_ns()
        while now < deadline:  # the last spin_ns: yield to the loop until the deadline
            await asyncio.sleep(0)
            moved = self.clock_ns()
            if moved == now:  # a simulated clock: it only moves when the loop waits for a timer
                await _until(deadline)
                moved = self.clock_ns()
            now = moved
        self._next = k + 1
        tick = Tick(cycle=k, deadline_ns=deadline, wake_ns=now, t_s=self.grid_ns(k) * 1e-9)
        self._current = tick
        if self.probe is not None:
            self.probe.woke(k, tick.lateness_ns)
        return tick

    def done(self) -> int:
        """Record the finished cycle; returns its compute time in ns."""
        tick = self._current
        if tick is None:
            return 0
        end = self.clock_ns()
        compute = end - tick.wake_ns
        self.stats.compute_ns.add(compute)
        self.stats.lateness_ns.add(tick.lateness_ns)
        self.stats.cycles += 1
        if end > self.t0_ns + self.grid_ns(tick.cycle + 1):  # ended after the next slot began
            self.stats.misses += 1
        self._current = None
        if self.probe is not None:
            self.probe.done(compute)
        return compute

    def slack_s(self) -> float:
        """Time left now before the next wake-up (the next deadline less the spin), seconds; negative
        when the cycle overran. What the work after the send may still spend (host.realtime)."""
        if self.t0_ns is None:
            return 0.0
        return (self.t0_ns + self.grid_ns(self._next) - self.spin_ns - self.clock_ns()) * 1e-9


async def _until(t_ns: int) -> None:
    """Sleep on a loop timer until the loop's clock reads ``t_ns`` (absolute, not relative)."""
    loop = asyncio.get_running_loop()
    fut = loop.create_future()
    handle = loop.call_at(t_ns * 1e-9, _wake, fut)
    try:
        await fut
    finally:
        handle.cancel()


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
