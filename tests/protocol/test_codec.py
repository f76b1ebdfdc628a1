"""dbc.codec.MessageCodec against cantools' public encode and decode, for every message of the DBC.

The codec calls cantools' compiled formats without the layers around them; it must give cantools'
bytes for every raw-value combination and cantools' decoded values (same types, same dict order) for
every payload, including value-table signals, signed signals and the all-ones and all-zero extremes.
"""

from __future__ import annotations

import numpy as np
import pytest

from dbc.codec import MessageCodec
from dbc.protocol import load_protocol

PROTO = load_protocol()


def _raw_range(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


@pytest.mark.parametrize("name", [m.name for m in PROTO.messages])
def test_codec_matches_cantools(name: str) -> None:
    msg = PROTO.message(name)
    codec = MessageCodec(msg)
    rng = np.random.default_rng(len(name))
    cases = [{s.name: _raw_range(s)[k] for s in msg.signals} for k in (0, 1)]
    cases += [{s.name: int(rng.integers(*_raw_range(s), endpoint=True)) for s in msg.signals}
              for _ in range(300)]
    for raw in cases:
        data = codec.encode_raw(dict(raw))
        assert data == msg.encode(dict(raw), scaling=False, strict=False), raw
        ours, ref = codec.decode(data), msg.decode_simple(data, decode_choices=False)
        assert ours == ref and list(ours) == list(ref)
        assert [type(v) for v in ours.values()] == [type(v) for v in ref.values()]
    for data in (bytes(msg.length), b"\xff" * msg.length, rng.bytes(msg.length)):
        assert codec.decode(data) == msg.decode_simple(data, decode_choices=False)
