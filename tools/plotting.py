"""What the ``--plot FOLDER`` options of the experiment commands share."""

from __future__ import annotations

from pathlib import Path

from host.errors import UmarmError


def plot_folder(folder: Path) -> Path:
    """Create ``--plot``'s folder (and its parents) if needed and return it; UmarmError if it cannot be."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UmarmError(f"--plot {folder}: cannot create the folder ({exc.strerror})") from exc
    return folder
