"""cantools' own compiled codec of one message, called without the per-call layers around it.

Why: a lock-step run encodes ~30 and decodes ~55 frames per 6.67 ms host cycle. cantools compiles every
message of the DBC into bitstruct formats once (``Message._codecs``); ``Message.encode``/``decode_simple``
then wrap each call in container, strictness, length, multiplexer and per-signal type dispatch that
the per-frame paths here have already settled (no container or multiplexed message in the DBC, the DLC
checked before decoding, raw integer values built by ``dbc.protocol.Sender``). ``MessageCodec`` keeps
the compiled formats and each signal's cantools conversion and runs exactly the steps cantools runs
for that case (``cantools.database.utils.encode_data``/``decode_data``), so the bytes and the decoded
values are cantools' own -- nothing is packed by hand (tests/protocol/test_codec.py compares every
message against ``Message.encode``/``decode_simple``). A message the shortcut does not cover
(multiplexed) falls back to cantools' public calls.
"""

from __future__ import annotations

from typing import Any

import cantools
from cantools.database.conversion import IdentityConversion, NamedSignalConversion


class MessageCodec:
    """Raw-value encode and scaled decode of one message through its compiled cantools formats."""

    __slots__ = ("_be_pack", "_be_unpack", "_le_pack", "_le_unpack", "_length", "_message",
                 "_names", "_scaled")

    def __init__(self, message: cantools.database.can.Message) -> None:
        self._message = message
        self._length: int = message.length
        codecs = message._codecs  # compiled by cantools from the DBC when the database was loaded
        plain = codecs is not None and not codecs["multiplexers"] and not message.is_container
        if plain:
            formats = codecs["formats"]
            big = any(s.byte_order == "big_endian" for s in codecs["signals"])
            self._be_pack = formats.big_endian.pack if big else None
            self._be_unpack = formats.big_endian.unpack if big else None
            self._le_pack = formats.little_endian.pack
            self._le_unpack = formats.little_endian.unpack
            # decode_data's order: the codec's signals, each through its conversion
            self._names: tuple[str, ...] = tuple(s.name for s in codecs["signals"])
            # Only the conversions that change a value: with decode_choices=False a value table's
            # conversion is its base conversion's, and an identity conversion returns the raw value.
            self._scaled: tuple[tuple[str, Any], ...] = tuple(
                (s.name, conv.raw_to_scaled) for s in codecs["signals"]
                if not isinstance(conv := _base(s.conversion), IdentityConversion))
        else:
            self._be_pack = self._be_unpack = self._le_pack = self._le_unpack = None
            self._names, self._scaled = (), ()

    def encode_raw(self, raw: dict[str, int]) -> bytes:
        """``message.encode(raw, scaling=False, strict=False)`` for integer raw values of every signal."""
        if self._le_pack is None:
            return self._message.encode(raw, scaling=False, strict=False)
        packed = int.from_bytes(self._le_pack(raw), "little")
        if self._be_pack is not None:
            packed |= int.from_bytes(self._be_pack(raw), "big")
        return packed.to_bytes(self._length, "big")

    def decode(self, data: bytes) -> dict[str, Any]:
        """``message.decode_simple(data, decode_choices=False)`` for ``data`` of the message's length."""
        if self._le_unpack is None or len(data) != self._length:
            return self._message.decode_simple(data, decode_choices=False)
        unpacked = self._le_unpack(data[::-1])
        if self._be_unpack is not None:
            unpacked = {**self._be_unpack(data), **unpacked}
        out = {name: unpacked[name] for name in self._names}
        for name, conv in self._scaled:
            out[name] = conv(out[name], False)
        return out


def _base(conversion: Any) -> Any:
    """The conversion ``raw_to_scaled(raw, decode_choices=False)`` ends in (a value table's base one)."""
    while isinstance(conversion, NamedSignalConversion):
        conversion = conversion._conversion
    return conversion
