"""The bus timing model: one shared classic-CAN wire with bit-time occupancy and ID arbitration.

Why: python-can's ``virtual`` and ``udp_multicast`` buses deliver every frame instantly and never
contend, so queueing delay, load and the priority effects the bus budget (``umarm bus-report``) predicts
would never show up on the bench. Every frame the bench moves -- host to nodes and nodes to host -- goes
through one ``Wire``:

- a frame that is submitted at time ``t_ready`` waits until the bus is idle;
- when the bus goes idle, the lowest ID among the frames ready at that instant wins arbitration (ties:
  earlier ready time, then submission order) -- i.e. every controller keeps a priority-ordered
  transmit buffer, as CAN controllers with several TX mailboxes do;
- the winner occupies the bus for its frame length in bits / bitrate (interframe space included) and is
  delivered at the end of that time; a frame already on the wire is never pre-empted.

Frame length (``stuffing``): ``"worst"`` uses the worst-case stuffed length of
``dbc.frame_length.frame_bits`` (the same bound the budget uses, so measured load can be compared with
``bus-report`` line by line); ``"actual"`` counts the stuff bits of the frame's real bit pattern
(``bench.bitstuff``), which is what a bus analyser would measure.

Time is whatever the caller passes (``advance(t)``): the simulation time in lock-step runs (fully
deterministic), or ``time.monotonic()`` minus a start time in real-time runs. Causality contract:
frames are submitted with ``t_ready`` no earlier than the last ``advance`` time, so an arbitration
decided at time s <= t can no longer be changed by a later submission.

Each source (``"host"``, ``"node:07"``, ...) has a bounded transmit queue (``tx_queue_limit``); a frame
that finds it full is dropped and counted (``tx_overflow``), as a driver with a full TX ring would.

Pure logic, no I/O.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from bench.bitstuff import actual_frame_bits
from dbc.frame_length import frame_bits
from host.streaming import Quantiles

LATENCY_LO_S, LATENCY_HI_S = 1e-6, 10.0  # latency percentiles to 0.1 % between these (host.streaming)

STUFFING_MODES = ("worst", "actual")
ERROR_FRAME_BITS = 20  # error flag 6 + error delimiter 8 + worst superposition 6 (IFS follows the frame)


@dataclass(frozen=True, slots=True)
class Transmission:
    """One frame that went over the wire: when it was queued, started and finished (s), its length."""

    msg: can.Message
    source: str
    name: str
    submitted: float  # ready for the bus
    start: float
    end: float
    bits: int
    offered: float  # handed to the sender's driver (before a latency fault's delay; = submitted without)

    @property
    def latency(self) -> float:
        """Queueing plus transmission time: what the receiving side sees as delay after submission."""
        return self.end - self.submitted

    @property
    def delay(self) -> float:
        """From the sender handing the frame over to its delivery: ``latency`` plus any injected delay."""
        return self.end - self.offered


@dataclass(frozen=True, slots=True)
class LatencySummary:
    count: int
    p50_s: float
    p99_s: float
    max_s: float
    mean_s: float

    def as_dict(self) -> dict[str, float | int]:
        return {"count": self.count, "p50_ms": self.p50_s * 1e3, "p99_ms": self.p99_s * 1e3,
                "max_ms": self.max_s * 1e3, "mean_ms": self.mean_s * 1e3}


@dataclass(frozen=True)
class WireStats:
    """Load and latency over the measured interval (from ``start_time`` to the last ``advance``)."""

    bitrate: float
    stuffing: str
    elapsed_s: float
    busy_s: float
    frames: int
    tx_overflow: dict[str, int]
    latency: dict[str, LatencySummary]

    @property
    def load(self) -> float:
        return self.busy_s / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def as_dict(self) -> dict[str, object]:
        return {"bitrate": self.bitrate, "stuffing": self.stuffing, "elapsed_s": self.elapsed_s,
                "busy_s": self.busy_s, "load": self.load, "frames": self.frames,
                "tx_overflow": dict(self.tx_overflow),
                "latency": {name: s.as_dict() for name, s in sorted(self.latency.items())}}


def _default_name(frame_id: int) -> str:
    return f"0x{frame_id:03X}"


class Wire:
    """One CAN bus: submit frames, advance time, collect the frames whose transmission has ended."""

    def __init__(self, bitrate: float = 1_000_000.0, stuffing: str = "worst",
                 name_of: Callable[[int], str] | None = None, tx_queue_limit: int = 64,
                 start_time: float = 0.0) -> None:
        if not (np.isfinite(bitrate) and bitrate > 0):
            raise ValueError(f"wire bitrate must be a positive number of bit/s, got {bitrate!r}")
        if stuffing not in STUFFING_MODES:
            raise ValueError(f"wire stuffing must be one of {STUFFING_MODES}, got {stuffing!r}")
        if tx_queue_limit < 1:
            raise ValueError(f"tx_queue_limit must be >= 1, got {tx_queue_limit!r}")
        self.bitrate = float(bitrate)
        self.tau = 1.0 / self.bitrate
        self.stuffing = stuffing
        self.tx_queue_limit = int(tx_queue_limit)
        self._name_of = name_of or _default_name
        self._names: dict[int, str] = {}
        self._seq = itertools.count()
        # future: (t_ready, seq, ...) not yet ready at the last arbitration; ready: (id, t_ready, seq, ...)
        self._future: list[tuple[float, int, int, can.Message, str, float]] = []
        self._ready: list[tuple[int, float, int, can.Message, str, float]] = []
        self._queued: dict[str, int] = {}
        self._in_flight: Transmission | None = None
        self.bus_free_at = float(start_time)
        self.start_time = float(start_time)
        self.now = float(start_time)
        self.busy_s = 0.0
        self.frames = 0
        self.carried = 0  # every frame transmitted since construction (not reset with the statistics)
        self.tx_overflow: dict[str, int] = {}
        self._latencies: dict[str, Quantiles] = {}

    # -- frame length --------------------------------------------------------------------------------
    def bits_of(self, msg: can.Message) -> int:
        """Bits ``msg`` occupies on this wire (interframe space included)."""
        if msg.is_error_frame:
            return ERROR_FRAME_BITS
        if self.stuffing == "actual" and not msg.is_extended_id:
            return actual_frame_bits(msg.arbitration_id, bytes(msg.data[: msg.dlc]))
        return frame_bits(msg.dlc, msg.is_extended_id)

    def name(self, frame_id: int) -> str:
        name = self._names.get(frame_id)
        if name is None:
            name = self._names[frame_id] = self._name_of(frame_id)
        return name

    # -- queueing ------------------------------------------------------------------------------------
    def submit(self, msg: can.Message, t_ready: float, source: str = "host",
               offered: float | None = None) -> bool:
        """Queue ``msg`` for transmission from ``t_ready`` on; False if ``source``'s queue was full.
        ``offered``: when the sender handed it over, if earlier (a delay injected on the way)."""
        if t_ready < self.now - 1e-12:
            raise ValueError(f"frame 0x{msg.arbitration_id:03X} submitted at t={t_ready:.6f} s, before the "
                             f"wire's current time {self.now:.6f} s (frames cannot be sent into the past)")
        queued = self._queued.get(source, 0)
        if queued >= self.tx_queue_limit:
            self.tx_overflow[source] = self.tx_overflow.get(source, 0) + 1
            return False
        self._queued[source] = queued + 1
        seq = next(self._seq)
        heapq.heappush(self._future, (float(t_ready), seq, msg.arbitration_id, msg, source,
                                      float(t_ready if offered is None else offered)))
        return True

    def queued_by(self, source: str) -> int:
        return self._queued.get(source, 0)

    def pending(self) -> int:
        """Frames queued or on the wire, not delivered yet."""
        return sum(self._queued.values()) + (self._in_flight is not None)

    def next_event(self) -> float | None:
        """Earliest time at which ``advance`` would change something (a delivery or an arbitration)."""
        if self._in_flight is not None:
            return self._in_flight.end
        if self._ready:
            return self.bus_free_at
        if self._future:
            return max(self.bus_free_at, self._future[0][0])
        return None

    # -- time ----------------------------------------------------------------------------------------
    def advance(self, t: float) -> list[Transmission]:
        """Run the bus up to time ``t``; return the transmissions that ended by then, in bus order."""
        if t < self.now - 1e-12:
            raise ValueError(f"wire time cannot go backwards: advance({t:.6f}) after {self.now:.6f}")
        self.now = max(self.now, float(t))
        done: list[Transmission] = []
        future, ready = self._future, self._ready
        while True:
            flight = self._in_flight
            if flight is not None:
                if flight.end > t:
                    break
                done.append(flight)
                self._record(flight)
                self._in_flight = None
                self.bus_free_at = flight.end
            if ready:
                start = self.bus_free_at
            elif future:
                start = max(self.bus_free_at, future[0][0])
            else:
                break
            if start > t:
                break
            while future and future[0][0] <= start:
                t_ready, seq, fid, msg, source, offered = heapq.heappop(future)
                heapq.heappush(ready, (fid, t_ready, seq, msg, source, offered))
            fid, t_ready, _seq, msg, source, offered = heapq.heappop(ready)
            self._queued[source] -= 1
            bits = self.bits_of(msg)
            self._in_flight = Transmission(msg, source, self.name(fid), t_ready, start,
                                           start + bits * self.tau, bits, offered)
        return done

    def _record(self, tx: Transmission) -> None:
        self.frames += 1
        self.carried += 1
        self.busy_s += tx.end - tx.start
        lat = self._latencies.get(tx.name)
        if lat is None:  # bounded memory however long the run (host.streaming)
            lat = self._latencies[tx.name] = Quantiles(LATENCY_LO_S, LATENCY_HI_S)
        lat.add(tx.latency)

    # -- statistics ----------------------------------------------------------------------------------
    def stats(self) -> WireStats:
        """Load = busy time / elapsed time since ``start_time``; latency percentiles per message name."""
        summaries = {}
        for name, q in self._latencies.items():
            if q.count:
                summaries[name] = LatencySummary(q.count, q.percentile(50.0), q.percentile(99.0),
                                                 float(q.max), q.mean())
        return WireStats(self.bitrate, self.stuffing, self.now - self.start_time, self.busy_s, self.frames,
                         dict(self.tx_overflow), summaries)

    def reset_stats(self, t: float | None = None) -> None:
        """Start a new measurement interval at ``t`` (default: now); queued frames are kept."""
        self.start_time = self.now if t is None else float(t)
        self.busy_s = 0.0
        self.frames = 0
        self.tx_overflow.clear()
        self._latencies.clear()
