"""What the ``--plot DIR`` options of the experiment commands share.

``--plot`` means the same for every command that has it: a folder the command writes its PNG(s) into,
created if missing. It is checked (and created) before the computation, so a typo fails in a second
with one line, not after minutes of simulation. Figures are saved at :data:`DPI` (fit for a report).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from umarm_errors import UmarmError

DPI = 150  # every figure the CLI writes


def add_plot_option(parser: argparse.ArgumentParser, file_name: str, contents: str) -> None:
    """The one ``--plot DIR`` option: every command words it alike, only the file and its contents differ."""
    parser.add_argument("--plot", metavar="DIR", type=Path,
                        help=f"write {file_name} ({contents}) into this folder (created if missing; "
                             "checked before the computation starts)")


def plot_folder(folder: Path) -> Path:
    """Create ``--plot``'s folder (and its parents) if needed and return it; UmarmError if it is not a
    writable folder. Called before the computation, and again (harmlessly) before saving."""
    folder = Path(folder)
    if folder.suffix.lower() in (".png", ".pdf", ".svg"):
        raise UmarmError(f"--plot {folder}: expected a folder, not a file name (--plot DIR writes the "
                         "command's PNG into DIR)")
    if folder.exists() and not folder.is_dir():
        raise UmarmError(f"--plot {folder}: expected a folder to write the figure into, "
                         "found a file (--plot takes a folder)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UmarmError(f"--plot {folder}: cannot create the folder ({exc.strerror})") from exc
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UmarmError(f"--plot {folder}: the folder is not writable")
    return folder


def save_figure(fig: Any, path: Path) -> Path:
    """Save at :data:`DPI` and close; an unwritable file is a one-line UmarmError naming it."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=DPI)
    except OSError as exc:
        raise UmarmError(f"--plot: cannot write {path} ({exc.strerror})") from exc
    finally:
        plt.close(fig)
    return path
