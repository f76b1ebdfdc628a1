"""The figure-8 global baseline: differential evolution re-solving the compliance as fast as it can,
each solution applied when it is ready, plugged into the host Controller as its compliance update.

Why a separate process: one DE solve (``experiments.ic_solvers.de_leading_pressures``, the same
solver and effort caps as the static benchmark) takes tens of milliseconds, several control periods.
Run inside the 150 Hz loop it would make the loop miss its deadlines; in a thread it would hold the
GIL against the loop and the bench. So a worker process solves, and the loop only polls a pipe: when a
solution has arrived it becomes the reference's leading pressures (the paper's "wait and jump"), and
the next problem (the posture and the target of *that* cycle) is sent at once. Between solutions the
leading pressures are held; the IK keeps moving the posture, and the trailing pressures follow from the
torque balance at the new posture as in the iterative path.

The worker is started, and has imported and loaded the arm, before the run begins (``start``), so its
start-up never falls into the measured run.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from experiments.ic_solvers import SolverConfig
from host.controller.ic import IcConfig
from host.controller.reference_model import ReferenceState
from host.model import ArmModel
from umarm_errors import UmarmError

WORKER_NICE = 10
READY_TIMEOUT_S = 120.0  # spawning imports numpy/scipy/the model afresh; a loaded machine is slow


def _worker(conn: Connection, arm_source: str, cfg: SolverConfig, gravity: bool) -> None:
    """Solve (q, C_d, weights, lo, hi) problems until None arrives; send (u, solve s, generations)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops the run, then us
    # Background work: the 150 Hz loop (and, on the bench, the emulated arm) must never queue behind the
    # solver for a core; it gets what they leave (on 2 cores a full-speed worker starved the bench 200 ms).
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICE)
    try:
        from experiments.ic_solvers import de_leading_pressures
        from host.model import load_arm

        arm = load_arm(arm_source)
        conn.send(("ready", None))
    except Exception as exc:  # reported by start(), never a traceback in the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    seed = 0
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        q, C_d, w, lo, hi = job
        t0 = time.perf_counter()
        try:
            u, generations = de_leading_pressures(arm, q, C_d, lo, hi, cfg, seed, weights=w, gravity=gravity)
            reply: tuple = ("solution", (u, time.perf_counter() - t0, generations))
        except Exception as exc:
            reply = ("error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send(reply)
        except (BrokenPipeError, EOFError):  # the host stopped while this solve ran: nobody to answer
            return
        if reply[0] == "error":
            return
        seed += 1


@dataclass
class GlobalStats:
    """What the baseline did: solutions applied, their solve times (s) and DE generations."""

    requests: int = 0
    solutions: int = 0
    solve_s: list[float] = field(default_factory=list)
    generations: list[int] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        s = np.asarray(self.solve_s)
        return {
            "de_requests": self.requests,
            "de_solutions": self.solutions,
            "de_solve_ms_median": float(np.median(s) * 1e3) if s.size else None,
            "de_solve_ms_max": float(s.max() * 1e3) if s.size else None,
            "de_generations_mean": float(np.mean(self.generations)) if self.generations else None,
        }


class GlobalDeCompliance:
    """``ControllerConfig.compliance_update`` for the global baseline; use as a context manager."""

    def __init__(self, arm: ArmModel, cfg: SolverConfig | None = None, gravity: bool = True,
                 margin: float = IcConfig.margin) -> None:
        """``margin``: the fraction of each pressure range kept free inside the controller's limits (the
        IC step's own margin, so both methods search the same band)."""
        self.arm_source = str(arm.morph.source)
        self.margin = float(margin)
        self.cfg = cfg or SolverConfig()
        self.gravity = gravity
        self.stats = GlobalStats()
        self._conn: Connection | None = None
        self._proc: Any = None
        self._pending = False

    def start(self) -> GlobalDeCompliance:
        """Spawn the worker and wait until it has loaded the arm (spawn, not fork: the caller has threads)."""
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_worker, args=(child, self.arm_source, self.cfg, self.gravity),
                                 name="umarm-de-worker", daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent
        if not parent.poll(READY_TIMEOUT_S):
            self.close()
            raise UmarmError(f"global baseline: the DE worker did not start within {READY_TIMEOUT_S:g} s")
        kind, detail = parent.recv()
        if kind != "ready":
            self.close()
            raise UmarmError(f"global baseline: the DE worker failed to start: {detail}")
        return self

    def __enter__(self) -> GlobalDeCompliance:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __call__(self, ref: ReferenceState, C_d: np.ndarray, weights: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray) -> np.ndarray | None:
        """Non-blocking: the newest solution if one arrived (else None); a new problem whenever idle,
        in the band ``margin`` inside the limits [lo, hi]."""
        conn = self._conn
        if conn is None:
            raise UmarmError("global baseline: compliance update called before start()")
        u = None
        if self._pending and conn.poll():
            kind, detail = conn.recv()
            if kind != "solution":
                raise UmarmError(f"global baseline: the DE worker failed: {detail}")
            u, solve_s, generations = detail
            self._pending = False
            self.stats.solutions += 1
            self.stats.solve_s.append(float(solve_s))
            self.stats.generations.append(int(generations))
        if not self._pending:
            inset = self.margin * (hi - lo)
            conn.send((ref.q.copy(), np.array(C_d, float), np.array(weights, float), lo + inset, hi - inset))
            self._pending = True
            self.stats.requests += 1
        return u

    def close(self) -> None:
        """Stop the worker (a solve in progress is abandoned); safe to call twice."""
        conn, proc = self._conn, self._proc
        self._conn = self._proc = None
        if conn is not None:
            with contextlib.suppress(OSError, ValueError):  # the worker may have gone already
                conn.send(None)
            conn.close()
        if proc is not None:
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.terminate()  # mid-solve: DE only reads its pipe between problems
                proc.join(timeout=2.0)
