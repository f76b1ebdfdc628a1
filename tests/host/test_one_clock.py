"""One clock: nothing in ``host/`` reads the wall clock or sleeps for a decision, and ``host/`` never
imports the bench. The host reads time only from its event loop (``loop.time()``), which is what lets the
same program run in real time and in the bench's virtual time; a stray ``time.monotonic()`` in a timeout
would make a virtual-time run depend on how fast the machine is.

The modules allowed a clock, and why: a bus driver (the AF_UNIX transport's own frame stamps and its
peer discovery), the run folder's name and the trace header (when a run was recorded, for people), and
the ``umarm perf`` benchmark (it measures CPU time), ``umarm host``'s real-time probe (collector pauses
and thread CPU time, recorded, never deciding), and the pose bridge (a separate program beside the
motion-capture SDK: its clock is the source clock of the datagrams it sends). CPU time of the controller
step is measured only through a ``cpu_clock`` the caller hands to ``HostApp``.
"""

from __future__ import annotations

import ast
from pathlib import Path

HOST = Path(__file__).resolve().parents[2] / "host"
ALLOWED = {
    "unix_bus.py": "a python-can interface: the transport's wall-clock frame stamps and peer refresh",
    "runlog/run_folder.py": "the run folder is named after the UTC time it was made",
    "runlog/can_trace.py": "the ASC header names the wall-clock measurement start",
    "perf.py": "umarm perf measures CPU time",
    "realtime.py": "umarm host's real-time measures: the probe times collector pauses and the loop thread's "
                   "CPU time for summary.json only; what it decides (collect in the slack) reads the loop's "
                   "clock through the scheduler",
    "pose_bridge.py": "a program of its own beside the mocap SDK, never in virtual time: its monotonic "
                      "clock stamps each sample (the datagrams' source clock) and notices a silent mocap",
}
CLOCK_MODULES = {"time", "datetime"}


def _modules() -> list[tuple[str, ast.Module]]:
    return [(str(p.relative_to(HOST)), ast.parse(p.read_text(encoding="utf-8"), str(p)))
            for p in sorted(HOST.rglob("*.py"))]


def test_no_host_module_reads_a_clock_outside_its_event_loop() -> None:
    offenders = []
    for rel, tree in _modules():
        if rel in ALLOWED:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                offenders += [f"{rel}:{node.lineno} import {a.name}" for a in node.names
                              if a.name.split(".")[0] in CLOCK_MODULES]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in CLOCK_MODULES:
                offenders.append(f"{rel}:{node.lineno} from {node.module} import ...")
    assert not offenders, offenders


def test_the_allowance_list_is_not_stale() -> None:
    """Every allowed module still exists and still uses a clock (else the allowance is dead weight)."""
    def clock_import(node: ast.AST) -> bool:
        if isinstance(node, ast.Import):
            return any(a.name.split(".")[0] in CLOCK_MODULES for a in node.names)
        return isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in CLOCK_MODULES

    found = {rel for rel, tree in _modules() for node in ast.walk(tree) if clock_import(node)}
    assert set(ALLOWED) <= found, set(ALLOWED) - found


def test_host_never_imports_the_bench() -> None:
    """Also part of the import contract (tests/test_import_contract.py); kept for hil_tests, outside it."""
    bench_side = ("bench", "node_emulator", "plant", "hil_tests", "tools", "experiments")
    offenders = []
    for rel, tree in _modules():
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{rel}:{node.lineno} {n}" for n in names if n.split(".")[0] in bench_side]
    assert not offenders, offenders
