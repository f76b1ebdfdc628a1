"""The progress bar of the long-running commands (``demo``, ``host``, ``hil``, ``campaign``) on stderr.

Redrawn in place at most 5 times a second on a terminal; plain lines at every tenth when stderr is a
file (a CI log, a harness), so a log is neither flooded nor silent.
"""

from __future__ import annotations

import sys
import time
from typing import Any


class ProgressBar:
    """A one-line bar on stderr (redrawn at most 5 times a second); plain lines when stderr is a file."""

    def __init__(self, label: str, stream: Any = None, unit: str = "s", eta: bool = False) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.unit = unit
        self.eta = eta
        self._last = -1.0
        self._last_decile = -1
        self._start: tuple[float, float] | None = None  # (time, done) of the first call: the ETA's base

    def _eta(self, done: float, total: float, now: float) -> str:
        """Time left at the rate since the first call (the work done before it, e.g. resumed, excluded)."""
        if not self.eta:
            return ""
        if self._start is None:
            self._start = (now, done)
        t0, d0 = self._start
        if done <= d0 or done >= total:
            return "" if done < total else f", {now - t0:.0f} s"
        left = (now - t0) / (done - d0) * (total - done)
        return f", ETA {int(left // 60)}:{int(left % 60):02d}"

    def _amount(self, done: float, total: float) -> str:
        if self.unit == "s":
            return f"{done:5.1f}/{total:.1f} s"
        return f"{done:g}/{total:g} {self.unit}"

    def __call__(self, done: float, total: float) -> None:
        frac = min(max(done / total, 0.0), 1.0) if total > 0 else 1.0
        now = time.monotonic()
        eta = self._eta(done, total, now)
        if self.tty:
            if now - self._last < 0.2 and frac < 1.0:
                return
            self._last = now
            n = int(frac * 30)
            self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {self._amount(done, total)}{eta}"
                              "\033[K")
            self.stream.flush()
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            amount = self._amount(done, total).strip()
            self.stream.write(f"{self.label}: {amount} ({frac * 100:.0f} %){eta}\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty and self._last >= 0:
            self.stream.write("\n")
            self.stream.flush()
