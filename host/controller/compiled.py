"""Lazy access to the compiled controller kernels (host/controller/kernels.py).

Why lazy: ``import numba`` costs 0.4-0.8 s, which commands that never step a controller (``--help``,
the bench, the reports) should not pay. The switch is the model's (host.model.fused.compiled_kernels):
no numba or ``UMARM_NO_JIT=1`` means the numpy bodies run everywhere, model and controller alike.
"""

from __future__ import annotations

from types import ModuleType

from host.model import jit
from host.model.fused import compiled_kernels


def kernels() -> ModuleType | None:
    """host.controller.kernels once numba has loaded it, else None (use the numpy body)."""
    return jit.compiled("host.controller.kernels") if compiled_kernels() is not None else None


def warm_up() -> bool:
    """Compile (or load from numba's cache) every kernel the host's cycle uses; whether they are compiled.

    A fresh checkout has no cache: the first process that builds a Controller compiles for 10-25 s on
    the 2-core machine. Calling this once ahead of runs that have a deadline avoids that (the root
    conftest.py does at the start of every pytest session, so no real-time test pays it inside its
    start-up budget). No clock is read here
    (host/ has one clock, tests/host/test_one_clock.py)."""
    from dbc.table import CONTROL_RATE_HZ
    from host.controller.config import ControllerConfig
    from host.controller.core import Controller
    from host.model.arm import load_arm
    from host.tasks.spec import load_task

    # warms in __init__
    Controller(load_arm("baseline"), load_task("figure8"), ControllerConfig(), CONTROL_RATE_HZ)
    return kernels() is not None

