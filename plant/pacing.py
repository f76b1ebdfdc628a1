"""Two ways to drive a simulation: lock-step (as fast as it goes) and real-time (paced to the wall clock).

Why both: lock-step runs are deterministic for a seed, so tests and experiments are repeatable and fast;
real-time runs let a separately running host (its own 150 Hz loop, its own clock) talk to the bench as it
would to the arm. Both report the real-time factor, the real-time mode also its lag behind the wall clock.
Pacing works in chunks (default one host cycle) because sleeping per 1 ms physics step costs more than it
keeps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from dbc.table import CONTROL_RATE_HZ
from umarm_errors import UmarmError


@dataclass(frozen=True)
class PacingReport:
    mode: str
    steps: int
    sim_time_s: float
    wall_time_s: float
    busy_time_s: float  # wall time spent stepping (not sleeping)
    max_lag_s: float = 0.0  # worst delay of a chunk end behind its wall-clock deadline (real-time only)
    late_chunks: int = 0  # chunks that finished after their deadline

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall second; in real-time mode ~1.0 unless the simulation falls behind."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    @property
    def headroom(self) -> float:
        """How much faster than real time the stepping itself is (sim time / busy time)."""
        return self.sim_time_s / self.busy_time_s if self.busy_time_s > 0 else float("inf")

    def summary(self) -> str:
        text = (f"{self.mode}: {self.steps} steps, {self.sim_time_s:.3f} s simulated in "
                f"{self.wall_time_s:.3f} s wall, real-time factor {self.real_time_factor:.2f}x, "
                f"headroom {self.headroom:.2f}x")
        if self.mode == "real-time":
            text += f", max lag {self.max_lag_s * 1e3:.2f} ms, {self.late_chunks} late chunks"
        return text


def run_lockstep(step: Callable[[], None], dt: float, n_steps: int,
                 clock: Callable[[], float] = time.perf_counter) -> PacingReport:
    """Call step() n_steps times back to back; each call advances the simulation by dt."""
    if n_steps < 0 or dt <= 0:
        raise UmarmError(f"lock-step run: n_steps = {n_steps}, dt = {dt}; expected n_steps >= 0, dt > 0")
    t0 = clock()
    for _ in range(n_steps):
        step()
    wall = clock() - t0
    return PacingReport("lock-step", n_steps, n_steps * dt, wall, wall)


def run_realtime(step: Callable[[], None], dt: float, duration_s: float,
                 chunk_s: float = 1.0 / CONTROL_RATE_HZ,
                 speed: float = 1.0, on_chunk: Callable[[float], None] | None = None,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> PacingReport:
    """Step so that simulated time keeps pace with speed x wall time.

    After each chunk of simulated time the loop sleeps until the wall clock reaches that chunk's deadline.
    When stepping is too slow it does not sleep, and the lag (how late the chunk ended) is recorded; the
    simulation never skips physics to catch up, because skipping would change the result.
    """
    if dt <= 0 or duration_s < 0 or chunk_s < dt or speed <= 0:
        raise UmarmError(f"real-time run: dt = {dt}, duration = {duration_s}, chunk = {chunk_s}, speed = "
                         f"{speed}; expected dt > 0, duration >= 0, chunk >= dt, speed > 0")
    steps_per_chunk = max(1, round(chunk_s / dt))
    n_total = round(duration_s / dt)
    steps = 0
    busy = 0.0
    max_lag = 0.0
    late = 0
    t0 = clock()
    while steps < n_total:
        b0 = clock()
        for _ in range(min(steps_per_chunk, n_total - steps)):
            step()
            steps += 1
        if on_chunk is not None:
            on_chunk(steps * dt)
        now = clock()
        busy += now - b0
        deadline = t0 + steps * dt / speed
        if now < deadline:
            sleep(deadline - now)
        else:
            lag = now - deadline
            if lag > 0.5e-3:
                late += 1
            max_lag = max(max_lag, lag)
    wall = clock() - t0
    return PacingReport("real-time", steps, steps * dt, wall, busy, max_lag, late)
