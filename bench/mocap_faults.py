"""Motion-capture fault injectors: they act on mocap frames between the emulator and the UDP emitter.

The plant's ``MocapEmulator`` decides when a sample is taken and released (its own rate, noise,
latency and random loss); the bench then applies the scenario's ``mocap_dropout`` (frames lost with
``probability``; the sequence number was consumed, so the host's reader counts the gap) and
``mocap_latency`` (released ``latency_s`` + U(0, jitter_s) later; jitter may reorder datagrams, as UDP
may, and the reader counts the stale ones). Pure logic: the caller sends what ``filter`` returns.
"""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from bench.can_faults import FaultLog
from bench.scenario import FaultSpec
from host.pose_format import MocapFrame


class MocapFaults:
    def __init__(self, specs: list[FaultSpec], log: FaultLog, seed: int = 0) -> None:
        self.specs = specs
        self.log = log
        self._rng = {s.index: np.random.default_rng([seed, s.index]) for s in specs}
        self._held: list[tuple[float, int, MocapFrame]] = []
        self._seq = itertools.count()

    def filter(self, t: float, frames: list[MocapFrame]) -> list[MocapFrame]:
        """Frames to send now: the ones released at t that survive, plus delayed ones now due."""
        for frame in frames:
            delay, lost = 0.0, False
            for s in self.specs:
                if not s.active(t):
                    continue
                rng, p = self._rng[s.index], s.params
                if s.type == "mocap_dropout" and rng.random() < p["probability"]:
                    self.log.count(s.label, "mocap frames lost")
                    lost = True
                    break
                if s.type == "mocap_latency":
                    delay += p["latency_s"] + (rng.uniform(0.0, p["jitter_s"]) if p["jitter_s"] > 0 else 0.0)
                    self.log.count(s.label, "mocap frames delayed")
            if not lost:
                heapq.heappush(self._held, (t + delay, next(self._seq), frame))
        out = []
        while self._held and self._held[0][0] <= t:
            out.append(heapq.heappop(self._held)[2])
        return out

    @property
    def held(self) -> int:
        return len(self._held)
