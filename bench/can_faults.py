"""CAN-level fault injectors: they act on frames on their way into the wire model.

Every frame the bench moves (host -> nodes and nodes -> host) passes ``CanFaults.on_frame`` before it
is submitted to the ``Wire``. A matching, active fault may

- lose it (``frame_loss``: independent per frame; ``burst_loss``: Gilbert-Elliott, a burst begins with
  ``enter_probability`` per frame and lasts a geometric number of frames with mean
  ``mean_burst_frames``). A lost frame never reaches the bus -- it is lost in the sender's driver or
  transceiver -- and is counted in the fault log, so nothing disappears uncounted;
- corrupt it (``corrupt_crc``): mode ``crc`` decodes the encoded frame with cantools and re-encodes it
  with a wrong ``crc`` value (every other bit intact: what the receivers' CRC check must catch); mode
  ``bitflip`` flips one random bit of ``msg.data`` as a physical bit error that escaped the CAN CRC-15
  would (it may land in any signal, the crc byte included);
- corrupt its counter (``corrupt_counter``): re-encoded through cantools with the alive counter of the
  previous frame *as transmitted* (``repeat``: a counter that does not advance) or two ahead of it
  (``skip``) and a *valid* CRC recomputed the way ``dbc.protocol.Sender`` does, so only the counter
  check can catch it (a replaying or buggy sender); every corrupted frame is one receiver rejection;
- delay it (``latency``): ready time + latency_s + U(0, jitter_s). Per frame ID the ready times stay
  monotonic (a sender's queue is FIFO per message), so jitter never reorders one message's frames.

``babbling_node`` generates frames instead: the node's own sender floods its message (default its
``NODE_EMCY_nn``, ID 0x080+nn, which beats every target and status frame) back to back or at
``rate_hz``. It shares the node's transmit queue in the wire, so the node's own status frames starve.

No byte is ever set by hand except the ``bitflip`` mode's single flipped bit, which is the point.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Callable

import can
import numpy as np

from bench.frames import FrameInfo, FrameTable
from bench.scenario import FaultSpec
from dbc import e2e
from dbc.protocol import Protocol, Sender

MIN_FRAME_BITS = 47  # the shortest classic data frame (DLC 0), no stuffing


class FaultLog:
    """What every fault did: per-fault action counts and the start/end events, in time order."""

    def __init__(self) -> None:
        self.counts: dict[str, dict[str, int]] = {}
        self.events: list[tuple[float, str, str]] = []

    def count(self, label: str, action: str, n: int = 1) -> None:
        d = self.counts.setdefault(label, {})
        d[action] = d.get(action, 0) + n

    def event(self, t: float, label: str, what: str) -> None:
        self.events.append((float(t), label, what))

    def as_dict(self) -> dict[str, object]:
        return {"counts": {k: dict(v) for k, v in self.counts.items()},
                "events": [{"t_s": t, "fault": label, "event": what} for t, label, what in self.events]}


def _matcher(spec: FaultSpec) -> Callable[[FrameInfo], bool]:
    patterns, nodes, direction = spec.messages, set(spec.nodes), spec.direction

    def match(info: FrameInfo) -> bool:
        if direction != "both" and info.direction != direction:
            return False
        if nodes and info.node not in nodes:
            return False
        return not patterns or any(fnmatch.fnmatchcase(info.name, p) for p in patterns)

    return match


class _FrameFault:
    """One scheduled CAN fault with its own seeded generator and a per-ID match cache."""

    def __init__(self, spec: FaultSpec, seed: int) -> None:
        self.spec = spec
        self.label = spec.label
        self.rng = np.random.default_rng([seed, spec.index])
        self._match = _matcher(spec)
        self._cache: dict[int, bool] = {}
        self.in_burst = False

    def matches(self, frame_id: int, info: FrameInfo) -> bool:
        hit = self._cache.get(frame_id)
        if hit is None:
            hit = self._cache[frame_id] = self._match(info)
        return hit


class CanFaults:
    """The CAN-level faults of a scenario; ``on_frame`` decides each frame's fate."""

    LOSS = ("frame_loss", "burst_loss")

    def __init__(self, specs: list[FaultSpec], protocol: Protocol, frames: FrameTable, log: FaultLog,
                 seed: int = 0) -> None:
        self.protocol = protocol
        self.frames = frames
        self.log = log
        self.faults = [_FrameFault(s, seed) for s in specs if s.type != "babbling_node"]
        self.babblers = [_Babbler(s, protocol) for s in specs if s.type == "babbling_node"]
        self._last_ready: dict[int, float] = {}
        self._last_alive: dict[int, int] = {}
        self._known_ids = {m.frame_id for m in protocol.messages}  # frames cantools can re-encode

    def on_frame(self, msg: can.Message, t: float) -> tuple[can.Message, float] | None:
        """The frame to submit and its ready time, or None if it is lost (counted in the log)."""
        if not self.faults:
            return msg, t
        fid = msg.arbitration_id
        info = self.frames.info(fid)
        delay = 0.0
        for f in self.faults:
            spec = f.spec
            if not spec.active(t) or not f.matches(fid, info):
                continue
            kind, p = spec.type, spec.params
            if kind == "frame_loss":
                if f.rng.random() < p["probability"]:
                    self.log.count(f.label, f"lost {info.name}")
                    return None
            elif kind == "burst_loss":
                if f.in_burst:
                    f.in_burst = f.rng.random() >= 1.0 / p["mean_burst_frames"]
                else:
                    f.in_burst = f.rng.random() < p["enter_probability"]
                if f.in_burst:
                    self.log.count(f.label, f"lost {info.name}")
                    return None
            elif kind == "corrupt_crc":
                if f.rng.random() < p["probability"]:
                    msg = self._corrupt_crc(msg, p["mode"], f.rng)
                    self.log.count(f.label, f"{p['mode']} {info.name}")
            elif kind == "corrupt_counter":
                corrupt = f.rng.random() < p["probability"]
                msg = self._counter(msg, p["mode"] if corrupt else None)
                if corrupt:
                    self.log.count(f.label, f"counter {p['mode']} {info.name}")
            elif kind == "latency":
                delay += p["latency_s"] + (f.rng.uniform(0.0, p["jitter_s"]) if p["jitter_s"] > 0 else 0.0)
                self.log.count(f.label, f"delayed {info.name}")
        ready = max(t + delay, self._last_ready.get(fid, t))
        self._last_ready[fid] = ready
        return msg, ready

    # -- corruption through cantools ----------------------------------------------------------------
    def _raw(self, msg: can.Message) -> tuple[object, dict[str, int]]:
        m = self.protocol.message(msg.arbitration_id)
        raw = m.decode(bytes(msg.data), decode_choices=False, scaling=False)
        return m, {k: int(v) for k, v in raw.items()}

    def _copy(self, msg: can.Message, data: bytes) -> can.Message:
        return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id, data=data,
                           dlc=msg.dlc, timestamp=msg.timestamp)

    def _corrupt_crc(self, msg: can.Message, mode: str, rng: np.random.Generator) -> can.Message:
        if mode == "bitflip" or msg.arbitration_id not in self._known_ids:
            data = bytearray(msg.data)
            if not data:
                return msg
            bit = int(rng.integers(0, 8 * len(data)))
            data[bit // 8] ^= 1 << (bit % 8)  # a physical bit error, not an encoding
            return self._copy(msg, bytes(data))
        m, raw = self._raw(msg)
        raw["crc"] ^= int(rng.integers(1, 256))  # any non-zero error pattern changes the crc value
        return self._copy(msg, m.encode(raw, scaling=False, strict=False))

    def _counter(self, msg: can.Message, mode: str | None) -> can.Message:
        """Track the alive counter each message last went out with; with ``mode``, rewrite it."""
        fid = msg.arbitration_id
        if fid not in self._known_ids:
            return msg
        m, raw = self._raw(msg)
        last = self._last_alive.get(fid)
        if mode is None or last is None:
            self._last_alive[fid] = raw["alive"]
            if mode is None:
                return msg
            last = (raw["alive"] - 1) % e2e.ALIVE_MODULO
        raw["alive"] = last if mode == "repeat" else (last + 2) % e2e.ALIVE_MODULO
        self._last_alive[fid] = raw["alive"]
        raw["crc"] = 0
        data0 = m.encode(raw, scaling=False, strict=False)
        raw["crc"] = e2e.frame_crc(fid, data0)
        return self._copy(msg, m.encode(raw, scaling=False, strict=False))

    # -- babbling ------------------------------------------------------------------------------------
    def babble(self, t0: float, t1: float, queued: Callable[[str], int], bitrate: float,
               limit: int) -> list[tuple[can.Message, float, str]]:
        """Frames the babbling nodes send in [t0, t1): (frame, ready time, wire source)."""
        out: list[tuple[can.Message, float, str]] = []
        for b in self.babblers:
            frames = b.frames(t0, t1, queued(b.source), bitrate, limit)
            if frames:
                self.log.count(b.spec.label, f"babbled {b.name}", len(frames))
                out += [(m, ready, b.source) for m, ready in frames]
        return out


class _Babbler:
    def __init__(self, spec: FaultSpec, protocol: Protocol) -> None:
        self.spec = spec
        self.name = str(spec.params["message"])
        self.rate = float(spec.params["rate_hz"])
        self.source = f"node:{spec.nodes[0]:02d}"
        m = protocol.message(self.name)
        # Every payload signal at its minimum (0 where allowed): a valid, boring frame, repeated.
        self.values = {s.name: (s.minimum if s.minimum is not None and s.minimum > 0 else 0)
                       for s in m.signals if s.name not in ("alive", "crc")}
        self.sender: Sender = protocol.sender(self.name)
        self._next = spec.start_s

    def frames(self, t0: float, t1: float, queued: int, bitrate: float,
               limit: int) -> list[tuple[can.Message, float]]:
        spec = self.spec
        lo, hi = max(t0, spec.start_s), min(t1, spec.end_s)
        if lo >= hi:
            return []
        if self.rate <= 0:  # back to back: keep the transmit queue full enough to own the bus until t1
            n = min(math.ceil((t1 - lo) * bitrate / MIN_FRAME_BITS) + 2, limit) - queued
            return [(self.sender.encode(self.values, lo), lo) for _ in range(max(n, 0))]
        out = []
        while self._next < hi:
            ready = max(self._next, lo)  # a late call catches up at lo, never in the past
            out.append((self.sender.encode(self.values, ready), ready))
            self._next += 1.0 / self.rate
        return out
