"""Run folders for tools: a thin alias of ``host.logging.run_folder.RunFolder.create`` (the one helper).

Kept so existing ``make_run_dir`` callers keep working; new code calls ``RunFolder.create`` directly.
"""

from __future__ import annotations

from pathlib import Path

from host.logging.run_folder import RunFolder


def make_run_dir(command: str, out: str | Path | None = None) -> Path:
    """Create and return the run folder (``out`` when given, else ``runs/<command>-<UTC time>``)."""
    return RunFolder.create(out, command=command).root
