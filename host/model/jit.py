"""The one switch for the compiled (numba) kernels: import a kernel module on first use, or fall back.

Why one place: the host's model and controller kernels and the node emulators' tick loop all follow the
same rule -- no numba installed, or ``UMARM_NO_JIT=1``, means their numpy bodies run -- and ``import
numba`` (0.4-0.8 s) is paid only by a process that steps one of them.
"""

from __future__ import annotations

import contextlib
import importlib
import os
from types import ModuleType

_LOADED: dict[str, ModuleType | None] = {}


def compiled(module: str) -> ModuleType | None:
    """The kernel module ``module`` (dotted name), imported once; None where numba is missing or disabled."""
    if module not in _LOADED:
        kernel = None
        if not os.environ.get("UMARM_NO_JIT"):
            with contextlib.suppress(ImportError):
                kernel = importlib.import_module(module)
        _LOADED[module] = kernel
    return _LOADED[module]
