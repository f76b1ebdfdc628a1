"""The umarm CAN protocol at run time: load ``dbc/umarm.dbc`` once, then encode and decode through it.

Everything that touches a frame goes through here, so the rule "no hand-packed bytes" holds by
construction: signals are packed and unpacked only by cantools from the DBC, and this module adds
only the end-to-end protection (alive counter + CRC-8, see :mod:`dbc.e2e`) and the receive-side checks
(:mod:`dbc.receiver`).

Usage::

    proto = load_protocol()                      # packaged dbc/umarm.dbc, validated
    sync = proto.sender("HOST_SYNC")             # one sender per message: it owns the alive counter
    bus.send(sync.encode({"cycle": n, "host_time_us": t}))
    targets = proto.targets_sender()
    for frame in proto.encode_targets(targets, pressures_kpa):   # 24 values -> 5 frames
        bus.send(frame)
    rx = proto.receiver()                        # or accept=[...] for a node's acceptance filter
    frame = rx.receive(msg)                      # DecodedFrame, or None when dropped (and counted)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np

from dbc import e2e
from dbc.codec import MessageCodec
from dbc.names import N_NODES, N_TARGET_FRAMES, TARGET_SIGNALS, TARGETS_PER_FRAME, split_name, targets_name
from dbc.receiver import REASONS, DecodedFrame, FrameCheck, FrameChecker, Receiver
from dbc.schema import validate
from dbc.table import BITRATE, CONTROL_RATE_HZ
from umarm_errors import ConfigError, UmarmError

DEFAULT_DBC = Path(__file__).resolve().with_name("umarm.dbc")

__all__ = [
    "CRC_CHUNK_BITS", "DEFAULT_DBC", "FRAME_MEMO_SIZE", "REASONS", "CrcLayout", "DecodedFrame", "FrameCheck",
    "FrameChecker", "Protocol", "ProtocolError", "Receiver", "Sender", "TargetsSender", "load_dbc",
    "load_protocol",
]


class ProtocolError(UmarmError, ValueError):
    """A value the code asked to send cannot be represented by the DBC (unknown message, out of range)."""


CRC_CHUNK_BITS = 12
"""Signals longer than this get one CRC contribution table per 12-bit chunk (4096 entries each)."""
_CHUNK_MASK = (1 << CRC_CHUNK_BITS) - 1
FRAME_MEMO_SIZE = 1024
"""Encoded payloads a message keeps per raw-value tuple before the memo starts afresh (bounded memory)."""


class CrcLayout:
    """One message's single-encode path: CRC contributions per signal value, and a memo of payloads.

    Why: the CRC is defined over the payload as cantools encodes it with ``crc`` = 0. Encoding that
    payload only to learn its CRC and then encoding the frame again with the CRC cost two cantools
    encodes per frame. Because the CRC is linear (dbc.e2e) and cantools packs each signal's raw bits
    into their own positions, the CRC of that payload is the XOR of per-signal contributions, each
    looked up from a table built once from cantools encodes of single-bit values. Every frame is then
    encoded once, by cantools, with its CRC in place; no byte is packed or patched by hand.

    The per-cycle traffic repeats itself (a held target, a settled pressure: the same raw values with
    the same alive counter come round again), so the payload cantools produced for a raw-value tuple is
    kept and reused for the identical tuple. One layout per message, shared by every Sender of it.
    """

    __slots__ = ("_codec", "_encode", "_low", "_masks", "_names", "_upper", "conversions", "crc0", "memo",
                 "name")

    def __init__(self, message: cantools.database.can.Message) -> None:
        self.name: str = message.name
        self._encode = message.encode
        self._codec = MessageCodec(message)
        zero = {sig.name: 0 for sig in message.signals}
        zeros = message.encode(zero, scaling=False, strict=False)
        if zeros != bytes(message.length):
            raise ConfigError(f"message {message.name}: all-zero raw signals must encode to zero bytes "
                              f"(got {zeros.hex()}); the CRC layout assumes it")
        # Register after the ID prefix and the all-zero payload, xor-out applied: a frame's CRC is this
        # XOR the contribution of every signal's raw value.
        self.crc0: int = e2e.crc8_update(e2e.id_prefix_state(message.frame_id), zeros) ^ e2e.CRC_XOR_OUT
        sigs = [sig for sig in message.signals if sig.name not in ("crc", "alive")]
        alive = [sig for sig in message.signals if sig.name == "alive"]
        if len(alive) != 1 or alive[0].length != 4 or alive[0].is_signed:
            raise ConfigError(f"message {message.name}: signal alive must be 4 bit unsigned")
        sigs += alive  # the payload signals in DBC order, then alive (raw value = the Sender's counter)
        names, conversions, masks, low, upper = [], [], [], [], []
        for i, sig in enumerate(sigs):
            if sig.is_float:
                raise ConfigError(f"message {message.name}: float signal {sig.name} (the CRC layout needs "
                                  f"integer raw values)")
            bits = []
            for k in range(sig.length):
                raw = -(1 << k) if sig.is_signed and k == sig.length - 1 else 1 << k  # two's complement
                bits.append(e2e.contribution(message.encode({**zero, sig.name: raw}, scaling=False,
                                                            strict=False)))
            mask = (1 << sig.length) - 1
            for shift in range(0, sig.length, CRC_CHUNK_BITS):
                n = min(CRC_CHUNK_BITS, sig.length - shift)
                table = [0] * (1 << n)
                for u in range(1, 1 << n):  # XOR of the single-bit contributions (linearity)
                    table[u] = table[u & (u - 1)] ^ bits[shift + (u & -u).bit_length() - 1]
                if shift == 0:
                    low.append(tuple(table))
                else:
                    upper.append((i, mask, shift, tuple(table)))
            names.append(sig.name)
            conversions.append(sig.conversion)
            masks.append(mask & _CHUNK_MASK)
        self._names: tuple[str, ...] = tuple(names)
        self.conversions: tuple[Any, ...] = tuple(conversions[:-1])
        """cantools conversion of each payload signal, in the key order (alive excluded)."""
        self._masks: tuple[int, ...] = tuple(masks)  # raw value -> index into its low-chunk table
        self._low: tuple[tuple[int, ...], ...] = tuple(low)
        # Signals longer than one chunk: (key index, raw mask, shift, table of that chunk).
        self._upper: tuple[tuple[int, int, int, tuple[int, ...]], ...] = tuple(upper)
        self.memo: dict[tuple[int, ...], bytes] = {}

    @property
    def names(self) -> tuple[str, ...]:
        """The payload signals in key order (DBC order), without crc and alive."""
        return self._names[:-1]

    def payload(self, key: tuple[int, ...]) -> bytes:
        """The payload for raw values ``key`` (payload signals in ``names`` order, then alive), CRC
        included: one cantools encode; kept in the memo."""
        crc = self.crc0
        # strict=False: the key is built by Sender in exactly this order and length (and it is faster).
        for r, mask, table in zip(key, self._masks, self._low, strict=False):
            crc ^= table[r & mask]
        for i, mask, shift, table in self._upper:
            crc ^= table[((key[i] & mask) >> shift) & _CHUNK_MASK]
        raw = dict(zip(self._names, key, strict=False))
        raw["crc"] = crc
        data = self._codec.encode_raw(raw)  # = message.encode(raw, scaling=False, strict=False)
        memo = self.memo
        if len(memo) >= FRAME_MEMO_SIZE:
            memo.clear()
        memo[key] = data
        return data


def _raw_value(conversion: Any, value: Any) -> int:
    """Physical -> raw exactly as cantools' encode does it (numbers scaled, choice names looked up)."""
    if isinstance(value, (int, float)):
        return conversion.numeric_scaled_to_raw(value)
    if isinstance(value, str):
        return conversion.choice_to_number(value)
    return value.value  # a NamedSignalValue (validated by assert_signals_encodable)


class Sender:
    """Encodes one message: fills ``alive`` (+1 mod 16 per frame) and ``crc``; returns a can.Message.

    Keep one Sender per message per transmitting node for the life of the process: the receiver drops
    a frame whose counter repeats or skips, so a fresh Sender per frame would look like a replay.
    """

    __slots__ = ("_convs", "_layout", "_memo", "_msg", "alive", "dlc", "frame_id", "name")

    def __init__(self, message: cantools.database.can.Message, alive: int = 0,
                 layout: CrcLayout | None = None) -> None:
        self._msg = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.dlc: int = message.length
        self._layout = layout if layout is not None else CrcLayout(message)
        self._memo = self._layout.memo
        # (signal, cantools physical -> raw) of the payload signals, in the layout's key order
        self._convs = tuple((name, conv.numeric_scaled_to_raw)
                            for name, conv in zip(self._layout.names, self._layout.conversions, strict=True))
        self.alive: int = alive % e2e.ALIVE_MODULO

    def encode(self, signals: Mapping[str, float | int], timestamp: float = 0.0) -> can.Message:
        """Encode the payload signals (all of them except alive and crc); range-checked by cantools."""
        values = dict(signals)
        values["alive"] = self.alive
        values["crc"] = 0
        try:
            # What cantools' encode(strict=True) checks: every signal given, known, within range.
            self._msg.assert_signals_encodable(values, scaling=True)
            layout = self._layout
            raws = [_raw_value(conv, values[name])
                    for name, conv in zip(layout.names, layout.conversions, strict=True)]
            return self._emit(raws, timestamp)
        except (cantools.database.EncodeError, KeyError, ValueError, TypeError) as exc:
            raise ProtocolError(f"cannot encode {self.name} from {dict(signals)!r}: {exc}") from None

    def _encode_trusted(self, values: Mapping[str, float | int], timestamp: float) -> can.Message:
        """Per-cycle path for numbers already clipped to the signal ranges (skips cantools' strict check)."""
        return self._emit([conv(values[name]) for name, conv in self._convs], timestamp)

    def _emit(self, raws: list[int], timestamp: float) -> can.Message:
        """Raw payload values (layout order, without alive) -> the frame; the counter advances on success."""
        alive = self.alive
        raws.append(alive)
        key = tuple(raws)
        data = self._memo.get(key)
        if data is None:
            data = self._layout.payload(key)
        self.alive = (alive + 1) % e2e.ALIVE_MODULO
        return can.Message(arbitration_id=self.frame_id, is_extended_id=False, data=data, dlc=self.dlc,
                           timestamp=timestamp)


class TargetsSender:
    """The five HOST_TARGETS_k senders; turns 24 pressures (kPa) into 5 frames, muscle i in frame i//5+1."""

    __slots__ = ("_hi", "_lo", "_slots", "senders")

    def __init__(self, senders: list[Sender], lo: float, hi: float) -> None:
        self.senders = senders
        self._lo, self._hi = lo, hi
        self._slots = [
            [(sig, TARGETS_PER_FRAME * k + j) for j, sig in enumerate(TARGET_SIGNALS)]
            for k in range(N_TARGET_FRAMES)
        ]

    def encode(self, pressures_kpa: Iterable[float], timestamp: float = 0.0) -> list[can.Message]:
        """Clip to the representable 0..511.5 kPa (nodes clamp to their own limits) and encode 5 frames.

        NaN or a wrong length is a host bug, not something to clip: it raises ProtocolError.
        """
        p = np.asarray(pressures_kpa, dtype=float)
        if p.shape != (N_NODES,):
            raise ProtocolError(f"HOST_TARGETS needs {N_NODES} pressures, got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ProtocolError(f"HOST_TARGETS pressures must be finite, got {p.tolist()}")
        p = [*np.clip(p, self._lo, self._hi).tolist(), 0.0]  # the extra 0 fills the unused slot
        out = []
        for sender, slots in zip(self.senders, self._slots, strict=True):
            values = {sig: p[i] for sig, i in slots}
            out.append(sender._encode_trusted(values, timestamp))
        return out


class Protocol:
    """A validated DBC plus what the per-frame path needs precomputed (message objects, CRC positions)."""

    def __init__(self, db: cantools.database.can.Database, path: Path) -> None:
        self.db = db
        self.path = path
        self._by_name = {m.name: m for m in db.messages}
        self._by_id = {m.frame_id: m for m in db.messages}
        self.crc_index: dict[str, int] = {m.name: _crc_byte_index(m, path) for m in db.messages}
        attrs = db.dbc.attributes if db.dbc is not None else {}
        self.bitrate = int(attrs["Baudrate"].value) if "Baudrate" in attrs else BITRATE
        self.control_rate_hz = (
            float(attrs["UmarmControlRateHz"].value) if "UmarmControlRateHz" in attrs else CONTROL_RATE_HZ
        )
        # E2E state machine limit shared by every receiver of node frames (dbc/table.py says why it
        # is the protocol's): CRC failures per node before that node counts as faulted.
        self.e2e_max_crc_errors_per_node = self._network_int(attrs, "E2EMaxCrcErrorsPerNode")
        # The stateless receive checks, built once and shared by every Receiver of this protocol.
        self.frame_checker = FrameChecker(self)
        self._layouts: dict[str, CrcLayout] = {}

    def _network_int(self, attrs: Mapping[str, Any], name: str) -> int:
        """A required network-level INT attribute: its BA_ value, else its BA_DEF_DEF_ default."""
        if name in attrs:
            return int(attrs[name].value)
        definition = self.db.dbc.attribute_definitions.get(name) if self.db.dbc is not None else None
        if definition is None or definition.default_value is None:
            raise ConfigError(f"{self.path}: no network attribute {name!r} (BA_DEF_ / BA_DEF_DEF_), "
                              f"expected the DBC written by tools/gen_dbc.py")
        return int(definition.default_value)

    @property
    def messages(self) -> list[cantools.database.can.Message]:
        return list(self.db.messages)

    def message(self, name_or_id: str | int) -> cantools.database.can.Message:
        """The cantools message by name or frame ID (ProtocolError when the DBC has none)."""
        table = self._by_name if isinstance(name_or_id, str) else self._by_id
        try:
            return table[name_or_id]
        except KeyError:
            shown = name_or_id if isinstance(name_or_id, str) else f"0x{name_or_id:03X}"
            raise ProtocolError(f"{self.path}: no message {shown}") from None

    def sender(self, name: str, alive: int = 0) -> Sender:
        """A Sender for message ``name`` whose first frame carries counter ``alive``."""
        message = self.message(name)
        layout = self._layouts.get(name)
        if layout is None:  # tabulated on first use and shared: 72 node senders, rebuilt on every reboot
            layout = self._layouts[name] = CrcLayout(message)
        return Sender(message, alive, layout)

    def targets_sender(self) -> TargetsSender:
        senders = [self.sender(targets_name(k)) for k in range(1, N_TARGET_FRAMES + 1)]
        sig = senders[0]._msg.get_signal_by_name(TARGET_SIGNALS[0])
        lo = 0.0 if sig.minimum is None else float(sig.minimum)
        hi = float(sig.maximum) if sig.maximum is not None else ((1 << sig.length) - 1) * float(sig.scale)
        return TargetsSender(senders, lo, hi)

    def encode_targets(self, tx: TargetsSender, pressures_kpa: Iterable[float],
                       timestamp: float = 0.0) -> list[can.Message]:
        """The 5 HOST_TARGETS frames for 24 gauge pressures in kPa (see TargetsSender.encode)."""
        return tx.encode(pressures_kpa, timestamp)

    def receiver(self, accept: Iterable[str | int] | None = None, max_delta: int | None = None) -> Receiver:
        """A checking receiver (see dbc.receiver); ``accept`` = names or IDs (a node's acceptance
        filter), None = every frame; ``max_delta`` = largest alive step still taken as fresh, for every
        message (None: each message's ``E2EMaxDeltaCounter`` from the DBC, what host and nodes use)."""
        return Receiver(self, accept=accept, max_delta=max_delta)

    def max_delta_counter(self, name_or_id: str | int) -> int:
        """The DBC's E2E MaxDeltaCounter of a message (attribute ``E2EMaxDeltaCounter``, default 1)."""
        msg = self.message(name_or_id)
        attrs = msg.dbc.attributes if msg.dbc is not None else {}
        if "E2EMaxDeltaCounter" in attrs:
            return int(attrs["E2EMaxDeltaCounter"].value)
        default = self.db.dbc.attribute_definitions.get("E2EMaxDeltaCounter") if self.db.dbc else None
        return int(default.default_value) if default is not None and default.default_value is not None else 1

    def min_interval_s(self, name: str) -> float | None:
        """Minimum spacing (s) an event message's sender must keep (GenMsgDelayTime); None if periodic.

        The bus budget assumes it, so senders should read it from here rather than hard-code it.
        """
        attrs = self.message(name).dbc.attributes
        gap = attrs["GenMsgDelayTime"].value if "GenMsgDelayTime" in attrs else 0
        return float(gap) / 1000.0 if gap else None

    def period_s(self, name: str) -> float | None:
        """Nominal period (s) of a periodic message (GenMsgCycleTime); None for event messages."""
        cycle = self.message(name).cycle_time
        return float(cycle) / 1000.0 if cycle else None

    def kind_and_index(self, name: str) -> tuple[str, int | None]:
        """``NODE_STATUS_07`` -> (``NODE_STATUS``, 7); see dbc.names.split_name."""
        return split_name(name)


def _crc_byte_index(message: cantools.database.can.Message, path: Path) -> int:
    """Which payload byte ``crc`` fills, found by letting cantools encode crc = 0xFF and the rest raw 0."""
    raw = {s.name: 0 for s in message.signals}
    raw["crc"] = 0xFF
    try:
        data = message.encode(raw, scaling=False, strict=False)
    except Exception as exc:  # a DBC cantools cannot encode at all is a config problem
        raise ConfigError(f"{path}: message {message.name} cannot be encoded: {exc}") from None
    full = [i for i, b in enumerate(data) if b == 0xFF]
    if len(full) != 1 or sum(1 for b in data if b) != 1:
        raise ConfigError(f"{path}: signal {message.name}.crc must fill exactly one whole payload byte "
                          f"(8 bit, byte-aligned); cantools packs it as {data.hex()}")
    return full[0]


def load_dbc(path: str | Path | None = None) -> cantools.database.can.Database:
    """Parse a DBC with cantools without checking it against what umarm needs (tools analysing
    alternative layouts use this); ConfigError naming the file when it cannot be read or parsed."""
    p = Path(path) if path is not None else DEFAULT_DBC
    if not p.exists():
        raise ConfigError(f"{p}: cannot read DBC file: no such file")
    if not p.is_file():
        raise ConfigError(f"{p}: expected a DBC file, found a directory or special file")
    try:
        return cantools.database.load_file(str(p), database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises several parser error types; all mean a bad file
        raise ConfigError(f"{p}: not a valid DBC file: {exc}") from None


@lru_cache(maxsize=8)
def _load_cached(path: str, mtime_ns: int, size: int) -> Protocol:
    db = load_dbc(path)
    validate(db, path)
    return Protocol(db, Path(path))


def load_protocol(path: str | Path | None = None) -> Protocol:
    """Load and validate a DBC (default: the packaged dbc/umarm.dbc).

    Cached per file version, so 24 node emulators in one process share one parsed database; Protocol
    holds no per-frame state (Senders and Receivers do), so sharing it is safe.
    """
    p = Path(path) if path is not None else DEFAULT_DBC
    try:
        st = p.resolve().stat()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read DBC file: {exc.strerror or exc}") from None
    if not p.is_file():
        raise ConfigError(f"{p}: expected a DBC file, found a directory or special file")
    return _load_cached(str(p.resolve()), st.st_mtime_ns, st.st_size)
