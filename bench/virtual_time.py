"""An asyncio event loop whose clock is a simulation's: lock-step co-simulation without a second program.

Why: the host is one asyncio program whose every time reading is ``loop.time()`` and whose every wait is
a loop timer (``host.scheduler``) or I/O on the loop. Give it a loop whose ``time()`` is simulated time
and which, instead of sleeping until the next timer, advances the simulation to it, and the deployed
host runs unchanged in virtual time -- as CANoe's simulated mode, SIL Kit's virtual time synchronisation
or ros2_control's ``use_sim_time`` do, and as the ``looptime`` pytest plugin fast-forwards a loop.

How: the loop keeps integer nanoseconds (floats would drift over a long run) and replaces its selector's
``select(timeout)``. When the loop would wait, ``World.advance(now, limit)`` moves the simulation forward
and returns where it stopped: at ``limit`` (the next timer), or earlier, at the first instant at which it
made something ready for the loop -- a frame on a bus whose file descriptor the loop watches, a datagram
on a socket. The real selector is then polled without waiting, so I/O is handled through the ordinary
asyncio machinery (``add_reader``, datagram endpoints, python-can's ``Notifier``) at the simulated
instant it happened. Nothing sleeps; a run takes as long as its computation.

Without a world the clock simply jumps to the next timer (a test of timing logic alone).
"""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Coroutine
from typing import Any, Protocol, TypeVar

T = TypeVar("T")


class World(Protocol):
    def advance(self, now_ns: int, limit_ns: int | None) -> int:
        """Advance the simulation from ``now_ns`` to at most ``limit_ns`` (None: no timer pending, run
        until something happens); return the time reached. Stop early at the first instant at which
        something became ready for the loop (written to a file descriptor it watches)."""


class VirtualTimeError(RuntimeError):
    """The loop would wait for ever: no timer pending and the world produced nothing."""


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """``time()`` is simulated; waiting advances ``world`` (or, without one, jumps to the next timer)."""

    def __init__(self, world: World | None = None, start_ns: int = 0) -> None:
        super().__init__(selectors.DefaultSelector())
        self._now_ns = int(start_ns)
        self.world = world
        self._real_select = self._selector.select
        self._selector.select = self._select  # type: ignore[method-assign]
        self.waits = 0  # how often the loop would have slept (each one a world advance)

    def time(self) -> float:
        return self._now_ns * 1e-9

    @property
    def now_ns(self) -> int:
        return self._now_ns

    def _select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = self._real_select(0)
        if ready or timeout == 0:
            return ready
        limit = None if timeout is None else self._now_ns + max(round(timeout * 1e9), 0)
        self.waits += 1
        if self.world is None:
            if limit is None:
                raise VirtualTimeError("virtual time: nothing scheduled and no world to advance")
            self._now_ns = limit
        else:
            reached = self.world.advance(self._now_ns, limit)
            if reached < self._now_ns:
                raise VirtualTimeError(f"virtual time went backwards: {reached} ns after {self._now_ns} ns")
            self._now_ns = reached
        return self._real_select(0)


def run_virtual(main: Coroutine[Any, Any, T], world: World | None = None, start_ns: int = 0) -> T:
    """Run ``main`` to completion on a fresh ``VirtualTimeLoop`` (as ``asyncio.run`` does on a real one)."""
    with asyncio.Runner(loop_factory=lambda: VirtualTimeLoop(world, start_ns)) as runner:
        return runner.run(main)
