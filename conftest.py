"""Session start for the whole suite (tests/ and hil_tests/): compile the numba kernels once.

Why here and not in .ci/run: the README's test command is what CI runs, unchanged, so a fresh clone's
``python3 -m pytest`` must itself warm numba's cache (10-25 s of compiling on a 2-core machine) before
any test with a start-up deadline builds a Controller and would pay it inside its budget. With a warm
cache this is under a second.
"""

from __future__ import annotations


def pytest_sessionstart(session: object) -> None:
    from host.controller.compiled import warm_up
    from node_emulator.hardware import warm_up as warm_up_nodes

    warm_up()
    warm_up_nodes()
