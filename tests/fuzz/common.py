"""What the frame fuzz tests share: the budget per hypothesis profile, an independent model of what a
checking receiver must do with a frame, and the fuzz frames themselves.

The expectation model (:class:`ReceiveModel`) is written from docs/protocol.md, not from
``dbc.receiver``: frame type, ID, DLC and the CRC-8 over ID + payload (computed with ``dbc.e2e``),
the value ranges from the DBC, and only the parts of the counter policy that any E2E state machine
keeps (the next counter after a known reference is fresh, the same counter again is a repeat). A
frame it cannot predict (a skip: AUTOSAR's OK_SOME_LOST may accept it) is "either"; after such a frame
the model forgets the reference until a frame is accepted again. Every fuzz frame is built by the
project's encoders (``Sender.encode`` for in-range values, ``Sender._encode_trusted`` for raw values
outside the DBC ranges) or by mutating an encoded frame; no byte is packed by hand.
"""

from __future__ import annotations

import math
import os
import random
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import can

from dbc import e2e
from dbc.names import NodeState
from dbc.protocol import Protocol, Sender

PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")


@dataclass(frozen=True)
class Budget:
    """Sizes of the fuzz tests under one profile (the examples multiply the per-example work)."""

    frame_sessions: int  # examples of each frame fuzz test (each >= session_s of simulated time)
    session_s: float  # simulated time per example
    toml_examples: int  # per TOML reader
    cli_examples: int  # per subcommand


BUDGETS = {
    "ci": Budget(frame_sessions=3, session_s=1.2, toml_examples=40, cli_examples=25),
    "dev": Budget(frame_sessions=5, session_s=1.2, toml_examples=100, cli_examples=60),
    "long": Budget(frame_sessions=25, session_s=2.0, toml_examples=1000, cli_examples=400),
}
BUDGET = BUDGETS[PROFILE]

ACCEPT, REJECT, EITHER = "accept", "reject", "either"
FIRST = -1  # reference value of a receiver that has none: the next in-range frame is accepted


class Facts(NamedTuple):
    """What the documentation says about one frame, whoever receives it."""

    ok: bool  # frame type, ID, DLC and CRC all as the DBC and the E2E profile require
    fid: int
    name: str | None
    alive: int
    in_range: bool
    signals: dict | None  # physical values (enums as ints) when ok
    bootup: bool  # a NODE_HEARTBEAT with state BOOT and alive 0 (docs/protocol.md, "boot-up")


class ReceiveModel:
    """Expected outcome of a frame at one receiver, from the frame and the receiver's last reference.

    ``ref[(key, fid)]``: the alive counter the receiver keeps as its reference for message ``fid``,
    FIRST when it has none, absent when the model cannot know it.
    """

    def __init__(self, proto: Protocol) -> None:
        self.proto = proto
        self.by_id = {m.frame_id: m for m in proto.messages}
        self.crc_byte = {}
        self.raw_bounds = {}
        self.node_ids: dict[int, tuple[int, ...]] = {}
        for m in proto.messages:
            crc = m.get_signal_by_name("crc")
            self.crc_byte[m.frame_id] = crc.start // 8
            bounds = []
            for s in m.signals:
                if s.name in ("crc", "alive"):
                    continue
                lo = -math.inf if s.minimum is None else math.ceil((s.minimum - s.offset) / s.scale - 1e-9)
                hi = math.inf if s.maximum is None else math.floor((s.maximum - s.offset) / s.scale + 1e-9)
                bounds.append((s.name, lo, hi, frozenset(s.choices) if s.choices else None))
            self.raw_bounds[m.frame_id] = tuple(bounds)
        for m in proto.messages:
            kind, nn = proto.kind_and_index(m.name)
            if kind.startswith("NODE_"):
                self.node_ids.setdefault(nn, ())
                self.node_ids[nn] += (m.frame_id,)
        self.ref: dict[tuple[object, int], int] = {}

    # -- the frame alone ----------------------------------------------------------------------------
    def facts(self, msg: can.Message) -> Facts:
        fid = msg.arbitration_id
        bad = Facts(False, fid, None, -1, False, None, False)
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd or msg.is_extended_id:
            return bad
        m = self.by_id.get(fid)
        if m is None:
            return bad
        data = bytes(msg.data)
        if len(data) != m.length or msg.dlc != m.length:
            return bad._replace(name=m.name)
        i = self.crc_byte[fid]
        zeroed = data[:i] + b"\0" + data[i + 1:]
        if data[i] != e2e.frame_crc(fid, zeroed):
            return bad._replace(name=m.name)
        raw = m.decode(data, decode_choices=False, scaling=False)
        in_range = all(lo <= raw[name] <= hi and (choices is None or raw[name] in choices)
                       for name, lo, hi, choices in self.raw_bounds[fid])
        signals = m.decode(data, decode_choices=False)
        alive = int(raw["alive"])
        bootup = m.name.startswith("NODE_HEARTBEAT") and alive == 0 and raw["state"] == NodeState.BOOT
        return Facts(True, fid, m.name, alive, in_range, signals, bootup and in_range)

    # -- at one receiver ----------------------------------------------------------------------------
    def expect(self, key: object, f: Facts) -> str:
        if not f.ok:
            return REJECT
        ref = self.ref.get((key, f.fid))
        if ref is None:
            return EITHER
        if ref == FIRST:
            return ACCEPT if f.in_range else REJECT
        delta = (f.alive - ref) % 16
        if f.bootup:
            return ACCEPT  # fresh, or a restart of the node: accepted either way
        if delta == 0:
            return REJECT
        if delta == 1:
            return ACCEPT if f.in_range else REJECT
        return EITHER if f.in_range else REJECT

    def update(self, key: object, f: Facts, accepted: bool) -> None:
        if not f.ok:
            return  # never touches the reference (its counter cannot be trusted)
        k = (key, f.fid)
        ref = self.ref.get(k)
        if accepted:
            if f.bootup and ref not in (None, FIRST) and (f.alive - ref) % 16 != 1:
                # a restart: every message of that node starts afresh (docs/protocol.md)
                for sibling in self.node_ids[self.proto.kind_and_index(f.name)[1]]:
                    self.ref[(key, sibling)] = FIRST
            elif f.bootup:
                for sibling in self.node_ids[self.proto.kind_and_index(f.name)[1]]:
                    if sibling != f.fid:
                        self.ref.pop((key, sibling), None)  # a restart or not: the model cannot tell
            self.ref[k] = f.alive
        elif ref is not None and ref != FIRST and (f.alive - ref) % 16 == 0:
            pass  # a repeat leaves the reference as it was
        else:
            self.ref.pop(k, None)

    def forget(self, key: object, fids: tuple[int, ...] | None = None) -> None:
        """The receiver dropped its references (a node's NMT RESET): the next frames are first ones."""
        for fid in (self.by_id if fids is None else fids):
            self.ref[(key, fid)] = FIRST

    def start(self, key: object, fids: object) -> None:
        for fid in fids:
            self.ref[(key, fid)] = FIRST


# -- fuzz frames --------------------------------------------------------------------------------------
def random_raw_values(rng: random.Random, message, in_range: bool) -> dict[str, float]:
    """Physical values for every payload signal from raw values (in the DBC range, or anywhere the
    signal's bits can hold), for ``Sender._encode_trusted``."""
    values = {}
    for s in message.signals:
        if s.name in ("alive", "crc"):
            continue
        full_lo, full_hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (
            0, (1 << s.length) - 1)
        if in_range:
            lo, hi = full_lo, full_hi
            if s.minimum is not None:
                lo = max(lo, math.ceil((s.minimum - s.offset) / s.scale - 1e-9))
            if s.maximum is not None:
                hi = min(hi, math.floor((s.maximum - s.offset) / s.scale + 1e-9))
            if s.choices and rng.random() < 0.8:
                raw = rng.choice(sorted(int(c) for c in s.choices))
            else:
                raw = rng.randint(lo, hi)
        else:
            raw = rng.randint(full_lo, full_hi)
        values[s.name] = raw * s.scale + s.offset
    return values


class Fuzz:
    """Makes the fuzz frames of one session from one seeded generator.

    ``names``: the messages whose CRC-valid and corrupted variants it makes (the traffic the receiver
    under test gets: node frames for the host, host frames for the nodes).
    """

    KINDS = ("raw", "crc_valid", "corrupt", "replay")

    def __init__(self, proto: Protocol, rng: random.Random, names: list[str],
                 weights: tuple[float, ...] = (3, 3, 3, 1)) -> None:
        self.proto = proto
        self.rng = rng
        self.names = names
        self.messages = [proto.message(n) for n in names]
        self.ids = [m.frame_id for m in proto.messages]
        self.weights = weights
        self.recent: deque[can.Message] = deque(maxlen=64)  # delivered frames, for replays/corruption
        self.made = dict.fromkeys(self.KINDS, 0)

    def remember(self, msg: can.Message) -> None:
        self.recent.append(msg)

    def frame(self, exclude: frozenset[int] = frozenset(), valid_crc: bool = True) -> can.Message:
        """One fuzz frame; no CRC-valid frame with an ID in ``exclude`` (nor any CRC-valid frame, with
        ``valid_crc`` False: replays and CRC-valid frames are left out)."""
        rng = self.rng
        while True:
            kind = rng.choices(self.KINDS, self.weights)[0]
            if kind == "raw":
                msg = self.raw()
            elif kind == "crc_valid":
                if not valid_crc:
                    continue
                msg = self.crc_valid()
            elif kind == "corrupt":
                if not self.recent:
                    continue
                msg = self.corrupt(rng.choice(self.recent))
            else:
                if not self.recent or not valid_crc:
                    continue
                msg = copy_frame(rng.choice(self.recent))
            if kind in ("crc_valid", "replay") and msg.arbitration_id in exclude:
                continue
            self.made[kind] += 1
            return msg

    def raw(self) -> can.Message:
        """Random ID (mostly the DBC's and their neighbours), DLC, payload and flags."""
        rng = self.rng
        ext = rng.random() < 0.08
        r = rng.random()
        if ext:
            fid = rng.randrange(1 << 29)
        elif r < 0.6:
            fid = (rng.choice(self.ids) + rng.choice((0, 0, 0, 1, -1))) & 0x7FF
        else:
            fid = rng.randrange(0x800)
        known = None if ext else self.proto.frame_checker.table.get(fid)
        dlc = known.dlc if known is not None and rng.random() < 0.6 else rng.randint(0, 8)
        data = bytes(rng.getrandbits(8) for _ in range(dlc))
        return can.Message(arbitration_id=fid, is_extended_id=ext, data=data, dlc=dlc,
                           is_remote_frame=rng.random() < 0.05, is_error_frame=rng.random() < 0.03)

    def crc_valid(self) -> can.Message:
        """A correct CRC, a random alive counter, random raw values (a quarter outside the DBC ranges)."""
        rng = self.rng
        message = rng.choice(self.messages)
        sender: Sender = self.proto.sender(message.name, alive=rng.randrange(16))
        return sender._encode_trusted(random_raw_values(rng, message, rng.random() < 0.75), 0.0)

    def corrupt(self, msg: can.Message) -> can.Message:
        """A delivered frame damaged: bits flipped, DLC changed, moved to another ID, or flags set."""
        rng = self.rng
        out = copy_frame(msg)
        how = rng.randrange(5)
        data = bytearray(out.data)
        if how <= 1 and data:  # a CRC the CAN CRC missed: 1..3 payload bits
            for bit in rng.sample(range(8 * len(data)), min(len(data) * 8, rng.randint(1, 3))):
                data[bit // 8] ^= 1 << (bit % 8)
            out.data = data
        elif how == 2:  # shortened or lengthened
            n = rng.choice([k for k in range(9) if k != len(data)])
            data = (data + bytes(rng.getrandbits(8) for _ in range(8)))[:n]
            out.data, out.dlc = bytearray(data), n
        elif how == 3:  # same payload under another ID of the same length (the CRC covers the ID)
            same = [m.frame_id for m in self.proto.messages if m.length == len(data)
                    and m.frame_id != msg.arbitration_id]
            if same:
                out.arbitration_id = rng.choice(same)
        else:
            flag = rng.randrange(3)
            out.is_remote_frame = flag == 0
            out.is_fd = flag == 1
            out.is_extended_id = flag == 2
        return out


def copy_frame(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       data=bytes(msg.data), dlc=msg.dlc, is_remote_frame=msg.is_remote_frame,
                       is_error_frame=msg.is_error_frame, is_fd=msg.is_fd, timestamp=msg.timestamp)


@dataclass
class Stats:
    """Figures of one fuzz test over all its examples (printed at the end of the session)."""

    examples: int = 0
    frames: int = 0
    deliveries: int = 0
    simulated_s: float = 0.0
    wall_s: float = 0.0
    accepted: int = 0
    rejected: int = 0
    filtered: int = 0
    watchdog: int = 0  # sessions whose watchdog (host: lost node; node: WATCHDOG_SAFE) was reached

    def line(self, name: str) -> str:
        return (f"{name}: {self.examples} examples, {self.frames} frames ({self.deliveries} receiver "
                f"deliveries: {self.accepted} accepted, {self.rejected} rejected, {self.filtered} "
                f"filtered), {self.simulated_s:.1f} s simulated, watchdog reached in {self.watchdog}, "
                f"{self.wall_s:.1f} s wall")


STATS: dict[str, Stats] = {}
