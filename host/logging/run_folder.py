"""The run folder layout, in one place so tools and docs agree on file names."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from host.errors import UmarmError


@dataclass(frozen=True)
class RunFolder:
    root: Path

    @classmethod
    def create(cls, out: str | Path | None, command: str = "host") -> RunFolder:
        """``out`` (created if missing), else a new ``runs/<command>-<UTC time>[-n]`` that never
        overwrites an earlier run. One helper for every command that records something."""
        if out:
            root = Path(out)
        else:
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
            root = Path("runs") / f"{command}-{stamp}"
            n = 1
            while root.exists():
                n += 1
                root = Path("runs") / f"{command}-{stamp}-{n}"
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UmarmError(
                f"--out {str(root)!r}: cannot create the run folder: {exc.strerror or exc}"
            ) from None
        return cls(root)

    def can_trace(self, fmt: str = "asc") -> Path:
        """The CAN trace, ``fmt`` = asc | blf (host config logging.trace_format)."""
        return self.root / f"can_trace.{fmt}"

    @property
    def state_log(self) -> Path:
        return self.root / "state.csv"

    @property
    def events_log(self) -> Path:
        return self.root / "events.log"

    @property
    def recording(self) -> Path:
        return self.root / "run.rrd"

    @property
    def summary(self) -> Path:
        return self.root / "summary.json"
