"""Run folders: every command that records something writes into one folder per run.

One helper so that every command names and creates its folder the same way (``runs/<command>-<UTC time>``
under the current directory unless ``--out`` says otherwise), and so a second run never overwrites a first.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from host.errors import UmarmError


def make_run_dir(command: str, out: str | Path | None = None) -> Path:
    """Create and return the run folder; ``out`` wins when given (created if missing)."""
    if out is not None:
        path = Path(out)
    else:
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")
        path = Path("runs") / f"{command}-{stamp}"
        n = 1
        while path.exists():
            n += 1
            path = Path("runs") / f"{command}-{stamp}-{n}"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UmarmError(f"cannot create run folder {path}: {exc.strerror}") from exc
    return path
