"""The run folder layout, in one place so tools and docs agree on file names."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from umarm_errors import UmarmError

# Run folders RunFolder.create made in this process (not ones that already existed), oldest first:
# tools.cli removes those a failed command left empty (remove_empty_since).
_created: list[Path] = []


def created_mark() -> int:
    """Where the list of created folders stands now; pass it to :func:`remove_empty_since`."""
    return len(_created)


def remove_empty_since(mark: int) -> list[Path]:
    """Remove the run folders created after ``mark`` that are still empty (a command that failed
    before writing anything); a folder with anything in it, or one that existed before, stays."""
    removed = []
    for root in reversed(_created[mark:]):
        try:
            root.rmdir()  # only an empty directory
        except OSError:
            continue
        removed.append(root)
    del _created[mark:]
    return removed


@dataclass(frozen=True)
class RunFolder:
    root: Path

    @classmethod
    def create(cls, out: str | Path | None, command: str = "host") -> RunFolder:
        """``out`` (created if missing; its parent must exist, so a typo in a path is an error and not
        a new tree of folders), else a new ``runs/<command>-<UTC time>[-n]`` that never overwrites an
        earlier run. One helper for every command that records something."""
        if out:
            root = Path(out)
            if not root.parent.is_dir():
                raise UmarmError(f"--out {str(root)!r}: the parent folder {str(root.parent)!r} does not "
                                 "exist; expected a folder inside an existing one")
        else:
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
            root = Path("runs") / f"{command}-{stamp}"
            n = 1
            while root.exists():
                n += 1
                root = Path("runs") / f"{command}-{stamp}-{n}"
        existed = root.exists()
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UmarmError(
                f"--out {str(root)!r}: cannot create the run folder: {exc.strerror or exc}"
            ) from None
        if not existed:
            _created.append(root)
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
