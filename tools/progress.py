"""The progress bar of the long-running commands (``demo``, ``host``, ``hil``) on stderr.

Redrawn in place at most 5 times a second on a terminal; plain lines at every tenth when stderr is a
file (a CI log, a harness), so a log is neither flooded nor silent.
"""

from __future__ import annotations

import sys
import time
from typing import Any


class ProgressBar:
    """A one-line bar on stderr (redrawn at most 5 times a second); plain lines when stderr is a file."""

    def __init__(self, label: str, stream: Any = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -1.0
        self._last_decile = -1

    def __call__(self, done: float, total: float) -> None:
        frac = min(max(done / total, 0.0), 1.0) if total > 0 else 1.0
        now = time.monotonic()
        if self.tty:
            if now - self._last < 0.2 and frac < 1.0:
                return
            self._last = now
            n = int(frac * 30)
            self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {done:5.1f}/{total:.1f} s")
            self.stream.flush()
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            self.stream.write(f"{self.label}: {done:.1f}/{total:.1f} s ({frac * 100:.0f} %)\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty and self._last >= 0:
            self.stream.write("\n")
            self.stream.flush()
