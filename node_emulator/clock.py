"""Per-node firmware clocks: each node's crystal runs at its own rate with its own phase.

Real nodes are not synchronised: their 1 kHz regulator ticks are spread over the millisecond and
drift apart at tens of ppm, and their watchdog and heartbeat timers measure time on that clock. The
bank keeps global (plant) time; node i's local time is ``offset_i + rate_i * t`` and its ticks fall
where local time crosses a multiple of the nominal tick. Vectorised, pure maths.
"""

from __future__ import annotations

import numpy as np

from node_emulator.config import ClockParams


class NodeClocks:
    def __init__(self, params: ClockParams, n: int) -> None:
        rng = np.random.default_rng(params.seed)
        self.tick_s = 1.0 / params.regulator_hz
        self.rate = 1.0 + rng.normal(0.0, params.drift_ppm_sigma, n) * 1e-6
        # Local time at global t = 0, uniformly over one tick: the phase of each node's tick train.
        self.offset = rng.uniform(0.0, self.tick_s, n)
        self.period_global = self.tick_s / self.rate
        self.next_tick = (self.tick_s - self.offset) / self.rate  # first local multiple of tick_s

    def local_time(self, t: float) -> np.ndarray:
        return self.offset + self.rate * t

    def local_time_of(self, i: int, t: float) -> float:
        return float(self.offset[i] + self.rate[i] * t)
