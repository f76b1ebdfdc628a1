"""Statistics of an unbounded stream in bounded memory: percentiles and running sums.

Why: a host (and a bench) that keeps every cycle's figure in a list grows by the hour -- the soak
(benchmarks/soak.py) measured about 280 MB per simulated hour at 150 Hz with 32 frames a cycle, on a
300 MB process, before these replaced the lists. A deployed host may run for days.

``Quantiles`` keeps the first ``exact_cap`` samples as they are, so short runs (every test, every
HIL case) report exact percentiles (numpy's linear interpolation), and folds everything into a
log-spaced histogram past that: relative resolution ``rel_res`` (0.1 %) from ``lo`` to ``hi``, samples
below ``lo`` in the first bin, above ``hi`` in the last; the maximum and minimum stay exact. Pure maths.
"""

from __future__ import annotations

import math
from array import array

import numpy as np


class Quantiles:
    """Percentiles of a stream: exact up to ``exact_cap`` samples, then to ``rel_res`` in fixed memory."""

    __slots__ = ("_counts", "_exact", "_hi", "_inv_log", "_lo", "_nbins", "cap", "count", "max", "min",
                 "total")

    def __init__(self, lo: float, hi: float, rel_res: float = 1e-3, exact_cap: int = 4096) -> None:
        if not 0 < lo < hi or not 0 < rel_res < 1:
            raise ValueError(f"Quantiles: need 0 < lo < hi and 0 < rel_res < 1, got {lo}, {hi}, {rel_res}")
        self._lo, self._hi = float(lo), float(hi)
        self._inv_log = 1.0 / math.log1p(rel_res)
        self._nbins = int(math.log(hi / lo) * self._inv_log) + 2  # bin 0: below lo
        self._exact: array | None = array("d")
        self._counts: np.ndarray | None = None
        self.cap = int(exact_cap)
        self.count = 0
        self.total = 0.0
        self.max = -math.inf
        self.min = math.inf

    def add(self, v: float) -> None:
        self.count += 1
        self.total += v
        if v > self.max:
            self.max = v
        if v < self.min:
            self.min = v
        if self._exact is not None:
            self._exact.append(v)
            if len(self._exact) > self.cap:
                self._fold()
            return
        self._counts[self._bin(v)] += 1  # type: ignore[index]

    def _bin(self, v: float) -> int:
        if v < self._lo:
            return 0
        return min(int(math.log(v / self._lo) * self._inv_log) + 1, self._nbins - 1)

    def _fold(self) -> None:
        counts = np.zeros(self._nbins, np.int64)
        for v in self._exact or ():
            counts[self._bin(v)] += 1
        self._counts, self._exact = counts, None

    def _edge(self, i: int) -> float:
        """Lower edge of bin i (bin 0 starts at 0)."""
        return 0.0 if i == 0 else self._lo * math.exp((i - 1) / self._inv_log)

    def percentile(self, q: float) -> float:
        """The q-th percentile (0..100); 0.0 for an empty stream."""
        if self.count == 0:
            return 0.0
        if self._exact is not None:
            return float(np.percentile(np.frombuffer(self._exact, dtype=float), q))
        if q <= 0.0 or q >= 100.0:
            return self.min if q <= 0.0 else self.max
        rank = max(1, math.ceil(q / 100.0 * self.count))
        i = int(np.searchsorted(np.cumsum(self._counts), rank))
        if i >= self._nbins - 1:  # above ``hi``: nothing finer is known than the maximum
            return self.max
        # the middle of the bin, kept within what was seen
        mid = self._edge(i) if i == 0 else math.sqrt(self._edge(i) * self._edge(i + 1))
        return min(max(mid, self.min), self.max)

    def median(self) -> float:
        return self.percentile(50.0)

    def mean(self) -> float:
        return self.total / self.count if self.count else 0.0


class Moments:
    """Count, sum, sum of squares and maximum of a stream (means and RMS without keeping it)."""

    __slots__ = ("count", "max", "sum", "sum_sq")

    def __init__(self) -> None:
        self.count = 0
        self.sum = 0.0
        self.sum_sq = 0.0
        self.max = -math.inf

    def add(self, v: float) -> None:
        self.count += 1
        self.sum += v
        self.sum_sq += v * v
        if v > self.max:
            self.max = v

    def mean(self) -> float | None:
        return self.sum / self.count if self.count else None

    def rms(self) -> float | None:
        return math.sqrt(self.sum_sq / self.count) if self.count else None

    def peak(self) -> float | None:
        return self.max if self.count else None
