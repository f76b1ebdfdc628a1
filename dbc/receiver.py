"""Receive-side checks: every frame is accepted, filtered, or rejected for exactly one counted reason.

Checks run in this order and the first failure names the reason (so the per-reason counts add up to
the number of rejected frames):

``frame_type``
    error, remote, CAN FD or (when no acceptance filter is set) extended-ID frames: the protocol has none.
``unknown_id``
    an 11-bit ID the DBC does not define (only without an acceptance filter; with one, the frame is
    *filtered*, as the CAN controller's hardware filter would never deliver it).
``dlc``
    payload length differs from the DBC's DLC.
``crc``
    CRC-8 over ID and payload (crc byte zeroed) differs from the ``crc`` signal.
``counter_repeat`` / ``counter_skip``
    the alive counter policy, per message (frame ID):

    - the first CRC-valid frame after start (or after :meth:`Receiver.forget`) sets the reference;
    - delta = (alive - reference) mod 16; 1 is fresh (AUTOSAR E2E ``OK``); 2..max_delta is fresh after
      delta - 1 lost frames (``OK_SOME_LOST``: accepted, counted in :attr:`Receiver.frames_lost` and
      :attr:`Receiver.some_lost`); 0 is a repeat (``REPEATED``); anything else is a skip
      (``WRONG_SEQUENCE``). ``max_delta`` is each message's ``E2EMaxDeltaCounter`` from the DBC
      (3 for the cyclic messages, 14 for the event ones) unless the caller fixes one for all;
    - a repeat is dropped and leaves the reference unchanged;
    - a skip is dropped *and resynchronises* the reference to the received counter, so one lost frame
      costs exactly one extra dropped frame instead of blocking the stream until the counter wraps;
    - frames failing the CRC never touch the reference (their counter cannot be trusted); frames
      that pass the CRC but are out of range do advance it (the sender did count them);
    - a node's boot-up heartbeat (``NODE_HEARTBEAT_nn`` with state BOOT and alive counter 0, sent
      once at power-on as CANopen does) is the first frame of a node whose RAM, and with it every
      alive counter it keeps, just restarted: it is accepted and resets the references of all of that
      node's messages, whatever its step from the old reference (neither a skip nor a gap; counted
      under :attr:`Receiver.restarts`).
``out_of_range``
    a decoded value outside the signal's [min, max] or, for enumerations, not in its value table.

A frame that passes returns a :class:`DecodedFrame` with physical values (enums as plain ints).

Everything but the acceptance filter and the counter policy depends on the frame alone, so it lives in
:class:`FrameChecker` (one per protocol, stateless): a caller feeding one frame to many receivers
(the node bank: every SYNC reaches 24 nodes) checks it once and passes the :class:`FrameCheck` to each
``Receiver.receive``; every receiver still counts in the order above, exactly as if alone.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, NamedTuple

import can

from dbc import e2e
from dbc.codec import MessageCodec
from dbc.names import NodeState, split_name

if TYPE_CHECKING:
    from dbc.protocol import Protocol

# the names rejections of frames that are no message are counted under (bounded: see FrameCheck.name)
ERROR_FRAME, EXTENDED_ID, INVALID_ID = "error_frame", "extended_id", "invalid_id"

REASONS: tuple[str, ...] = (
    "frame_type", "unknown_id", "dlc", "crc", "counter_repeat", "counter_skip", "out_of_range",
)


class DecodedFrame(NamedTuple):
    """An accepted frame: ``node`` is nn for NODE_* messages, ``index`` is k for HOST_TARGETS_k.

    One DecodedFrame may be handed to several receivers (the node bank checks a frame once for all
    nodes that accept it), so consumers treat it, ``signals`` included, as read-only.
    """

    name: str
    frame_id: int
    kind: str
    node: int | None
    index: int | None
    signals: dict[str, float | int]
    timestamp: float


class FrameCheck(NamedTuple):
    """The frame-intrinsic part of the receive checks (:meth:`FrameChecker.check`).

    Why split: frame type, ID, DLC, CRC and value ranges depend only on the frame, while the alive
    counter and the counts belong to each receiver. The node bank runs this part once per frame and
    hands the result to every accepting node's receiver, which still applies its own counter policy
    and counts, in the documented order, as if it had checked the frame alone.
    """

    reason: str | None
    """``frame_type`` / ``unknown_id`` / ``dlc`` / ``crc`` when one of the checks before the counter
    failed (for a receiver without an acceptance filter), None when the frame passed them."""
    name: str
    """What a rejection is counted under: the message name, ``0x123`` for an 11-bit ID the DBC lacks,
    or one name per kind for the rest (``error_frame``, ``extended_id``, ``invalid_id``): a bounded set,
    so a device babbling random IDs cannot grow the counts without limit."""
    alive: int
    in_range: bool
    """Every signal within its [min, max] and value table (the check after the counter)."""
    frame: DecodedFrame | None
    """The decoded frame when every frame-intrinsic check passed, else None."""


class _Entry:
    """Everything the per-frame path needs about one message, looked up once per protocol."""

    __slots__ = ("checks", "crc_index", "decode", "dlc", "frame_id", "index", "kind", "name", "node",
                 "prefix", "prefix_crc0")

    def __init__(self, proto: Protocol, name: str) -> None:
        msg = proto.message(name)
        self.name, self.frame_id, self.dlc = name, msg.frame_id, msg.length
        self.kind, num = split_name(name)
        self.node = num if self.kind.startswith("NODE_") else None
        self.index = num if self.kind == "HOST_TARGETS" else None
        self.prefix = e2e.id_prefix_state(msg.frame_id)
        self.crc_index = proto.crc_index[name]
        self.prefix_crc0 = e2e.crc8_update(self.prefix, b"\0")  # register after the ID and a zero crc byte
        self.decode = MessageCodec(msg).decode  # = msg.decode_simple(data, decode_choices=False)
        checks = []
        for s in msg.signals:
            scale = float(s.scale)
            raw_lo = -(1 << (s.length - 1)) if s.is_signed else 0
            raw_hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            full_lo, full_hi = sorted((raw_lo * scale + s.offset, raw_hi * scale + s.offset))
            half = abs(scale) / 2  # tolerance: physical values are raw*scale+offset in floating point
            lo = -float("inf") if s.minimum is None else float(s.minimum) - half
            hi = float("inf") if s.maximum is None else float(s.maximum) + half
            allowed = frozenset(int(v) for v in s.choices) if s.choices else None
            if lo > full_lo or hi < full_hi or allowed is not None:
                checks.append((s.name, lo, hi, allowed))
        self.checks = tuple(checks)


# Building the result tuples directly skips NamedTuple's Python-level __new__ (about 0.2 us each on the
# per-frame path); the field order is the class definition's.
_new = tuple.__new__


class FrameChecker:
    """The stateless checks of every message of one protocol (shared: it holds no frame state)."""

    def __init__(self, proto: Protocol) -> None:
        self.table: dict[int, _Entry] = {m.frame_id: _Entry(proto, m.name) for m in proto.messages}
        by_node: dict[int, list[int]] = {}
        for e in self.table.values():
            if e.node is not None:
                by_node.setdefault(e.node, []).append(e.frame_id)
        # boot-up heartbeat frame ID -> the IDs of every message of that node (their counters restart)
        self.bootup_siblings: dict[int, tuple[int, ...]] = {
            e.frame_id: tuple(by_node[e.node]) for e in self.table.values() if e.kind == "NODE_HEARTBEAT"}

    def check(self, msg: can.Message) -> FrameCheck:
        """Frame type, ID, DLC, CRC, decode and range check of one frame (no receiver state touched).

        Error frames are rejected by each receiver before it looks at this result; they are reported
        as ``frame_type`` here too, so the result is complete on its own.
        """
        fid = msg.arbitration_id
        if msg.is_error_frame:
            return _new(FrameCheck, ("frame_type", ERROR_FRAME, 0, False, None))
        entry = None if msg.is_extended_id else self.table.get(fid)
        if entry is None:
            if msg.is_extended_id:
                return _new(FrameCheck, ("frame_type", EXTENDED_ID, 0, False, None))
            return _new(FrameCheck, ("unknown_id", f"0x{fid:03X}" if fid <= 0x7FF else INVALID_ID, 0, False,
                                     None))
        name = entry.name
        if msg.is_remote_frame or msg.is_fd:
            return _new(FrameCheck, ("frame_type", name, 0, False, None))
        data = msg.data
        if len(data) != entry.dlc or msg.dlc != entry.dlc:
            return _new(FrameCheck, ("dlc", name, 0, False, None))
        data = bytes(data)
        signals = entry.decode(data)
        i = entry.crc_index
        if i == 0:  # the umarm layout: feed the zeroed crc byte into the precomputed register
            state = e2e.crc8_update(entry.prefix_crc0, data[1:])
        else:
            zeroed = bytearray(data)
            zeroed[i] = 0
            state = e2e.crc8_update(entry.prefix, zeroed)
        if state ^ e2e.CRC_XOR_OUT != signals["crc"]:
            return _new(FrameCheck, ("crc", name, 0, False, None))
        for sig, lo, hi, allowed in entry.checks:
            v = signals[sig]
            if v < lo or v > hi or (allowed is not None and v not in allowed):
                return _new(FrameCheck, (None, name, signals["alive"], False, None))
        frame = _new(DecodedFrame, (name, fid, entry.kind, entry.node, entry.index, signals, msg.timestamp))
        return _new(FrameCheck, (None, name, signals["alive"], True, frame))


class Receiver:
    """Checks and decodes received frames for one consumer (the host, or one node), counting drops."""

    def __init__(
        self, proto: Protocol, accept: Iterable[str | int] | None = None, max_delta: int | None = None
    ) -> None:
        if max_delta is not None and not 1 <= max_delta <= 14:
            raise ValueError(f"max_delta must be 1..14, got {max_delta}")
        self.proto = proto
        self.max_delta = max_delta  # None: per message, from the DBC
        self._max_delta: dict[int, int] = {
            m.frame_id: max_delta if max_delta is not None else proto.max_delta_counter(m.frame_id)
            for m in proto.messages}
        self.some_lost = 0  # frames accepted after a counter gap within max_delta (OK_SOME_LOST)
        self.frames_lost = 0  # the frames those gaps stand for (delta - 1 each)
        self._lost_by_message: dict[str, int] = {}
        self._check = proto.frame_checker.check
        self._bootup = proto.frame_checker.bootup_siblings
        self.restarts = 0  # boot-up heartbeats that reset a node's counter references
        if accept is None:
            self._accept: frozenset[int] | None = None
        else:
            self._accept = frozenset(proto.message(a).frame_id for a in accept)
        self._last: dict[int, int] = {}
        self._rejected: dict[tuple[str, str], int] = {}
        self._n_rejected = 0
        self.last_rejection: tuple[str, str] | None = None  # (name, reason) of the latest rejected frame
        self.received = 0
        self.accepted = 0
        self.filtered = 0

    # -- counters -------------------------------------------------------------------------------
    @property
    def rejected(self) -> dict[tuple[str, str], int]:
        """(message name, or '0x123' for an unknown ID, reason) -> count."""
        return dict(self._rejected)

    @property
    def rejected_total(self) -> int:
        """All rejected frames (kept as a running count: callers poll it every cycle)."""
        return self._n_rejected

    def rejected_by_reason(self) -> dict[str, int]:
        out = dict.fromkeys(REASONS, 0)
        for (_name, reason), n in self._rejected.items():
            out[reason] += n
        return out

    @property
    def lost_by_message(self) -> dict[str, int]:
        """Message name -> frames lost before an accepted one (OK_SOME_LOST gaps, delta - 1 each)."""
        return dict(self._lost_by_message)

    def rejected_by_message(self, name: str) -> dict[str, int]:
        return {reason: n for (msg, reason), n in self._rejected.items() if msg == name}

    def forget(self, name: str | None = None) -> None:
        """Drop the counter reference (all messages, or one), e.g. after commanding a node RESET."""
        if name is None:
            self._last.clear()
        else:
            self._last.pop(self.proto.message(name).frame_id, None)

    def _is_bootup(self, fid: int, chk: FrameCheck) -> bool:
        return (chk.alive == 0 and fid in self._bootup and chk.frame is not None
                and chk.frame.signals["state"] == NodeState.BOOT)

    def _reject(self, name: str, reason: str) -> None:
        self.last_rejection = key = (name, reason)
        self._rejected[key] = self._rejected.get(key, 0) + 1
        self._n_rejected += 1

    # -- the per-frame path -------------------------------------------------------------------------
    def receive(self, msg: can.Message, checked: FrameCheck | None = None) -> DecodedFrame | None:
        """Check and decode one frame; None when it was filtered or rejected (and counted).

        ``checked``: the result of ``FrameChecker.check(msg)`` for this very frame when the caller
        already has it (the node bank checks once for all nodes); this receiver then applies only its
        own filter, counter policy and counts. Without it the frame is checked here.
        """
        self.received += 1
        fid = msg.arbitration_id
        if msg.is_error_frame:
            self._reject(ERROR_FRAME, "frame_type")
            return None
        accept = self._accept
        if accept is not None and (msg.is_extended_id or fid not in accept):
            self.filtered += 1
            return None
        chk = self._check(msg) if checked is None else checked
        if chk.reason is not None:
            self._reject(chk.name, chk.reason)
            return None
        alive = chk.alive
        last = self._last.get(fid)
        self._last[fid] = alive
        gap = 0
        if last is not None:
            delta = (alive - last) % e2e.ALIVE_MODULO
            max_delta = self._max_delta.get(fid, 1)
            # the boot-up heartbeat restarts the node's references whatever its step: a restarted
            # counter that happens to land 1..max_delta ahead is no gap, and its siblings restart too
            if self._is_bootup(fid, chk):
                for sibling in self._bootup[fid]:
                    self._last.pop(sibling, None)
                self._last[fid] = alive
                self.restarts += 1
            elif delta == 0:
                self._reject(chk.name, "counter_repeat")
                return None
            elif delta > max_delta:
                self._reject(chk.name, "counter_skip")
                return None
            else:
                gap = delta - 1
        if not chk.in_range:
            self._reject(chk.name, "out_of_range")
            return None
        if gap:
            self.some_lost += 1
            self.frames_lost += gap
            self._lost_by_message[chk.name] = self._lost_by_message.get(chk.name, 0) + gap
        self.accepted += 1
        return chk.frame
