"""The one-encode sender path produces exactly the frames of the defining two-encode recipe.

The CRC is defined over the payload as cantools encodes it with ``crc`` = 0 (docs/protocol.md). Senders
get it from per-signal CRC contributions and keep payloads per raw-value tuple (dbc.protocol.CrcLayout);
these tests pin that both shortcuts reproduce the recipe bit for bit, and that the node bank's
check-once path counts exactly like a receiver checking alone.
"""

from __future__ import annotations

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import e2e
from dbc.names import TARGET_SIGNALS
from dbc.protocol import FRAME_MEMO_SIZE


def _recipe(msg, raw: dict[str, int]) -> bytes:
    """The definition: encode with crc = 0, CRC over ID + that payload, encode again with the CRC."""
    values = {**raw, "crc": 0}
    data0 = msg.encode(values, scaling=False, strict=False)
    values["crc"] = e2e.frame_crc(msg.frame_id, data0)
    return msg.encode(values, scaling=False, strict=False)


def _raw_range(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


@st.composite
def raw_frames(draw, proto):
    """Any message, any raw value of every signal (the whole bit range, in range or not), any counter."""
    msg = draw(st.sampled_from(proto.messages))
    raw = {s.name: draw(st.integers(*_raw_range(s))) for s in msg.signals if s.name not in ("crc", "alive")}
    return msg, raw, draw(st.integers(0, 15))


def test_every_frame_equals_the_two_encode_recipe(proto) -> None:
    @settings(max_examples=600, deadline=None, derandomize=True)
    @given(raw_frames(proto))
    def check(case):
        msg, raw, alive = case
        phys = {s.name: raw[s.name] * s.scale + s.offset for s in msg.signals if s.name in raw}
        tx = proto.sender(msg.name, alive=alive)
        for _ in range(2):  # the second frame with the same values and counter comes from the memo
            tx.alive = alive
            frame = tx._encode_trusted(phys, 0.0)
            assert bytes(frame.data) == _recipe(msg, {**raw, "alive": alive}), (msg.name, raw, alive)
            assert tx.alive == (alive + 1) % 16

    check()


def test_strict_encode_equals_the_recipe_and_the_memo_stays_bounded(proto) -> None:
    msg = proto.message("HOST_SYNC")
    tx = proto.sender("HOST_SYNC")
    for c in range(FRAME_MEMO_SIZE + 40):  # every frame distinct: the memo refills instead of growing
        alive = tx.alive
        frame = tx.encode({"cycle": c, "host_time_us": 7919 * c})
        assert bytes(frame.data) == _recipe(msg, {"cycle": c, "host_time_us": 7919 * c, "alive": alive})
    layout = proto._layouts["HOST_SYNC"]
    assert 0 < len(layout.memo) <= FRAME_MEMO_SIZE


def test_targets_equal_the_recipe(proto) -> None:
    tx = proto.targets_sender()
    rng = np.random.default_rng(5)
    for _ in range(50):
        p = rng.uniform(-20.0, 600.0, 24)
        alive = [s.alive for s in tx.senders]
        clipped = np.append(np.clip(p, 0.0, 511.5), 0.0)
        for k, frame in enumerate(tx.encode(p)):
            msg = proto.message(f"HOST_TARGETS_{k + 1}")
            raw = {sig: round(clipped[5 * k + j] / 0.5) for j, sig in enumerate(TARGET_SIGNALS)}
            assert bytes(frame.data) == _recipe(msg, {**raw, "alive": alive[k]})


def test_one_check_for_many_receivers_counts_like_each_alone(proto) -> None:
    """A FrameCheck shared by several receivers leaves every counter as if each had checked alone."""
    tx = proto.sender("HOST_TARGETS_3")
    good = [tx.encode(dict.fromkeys(TARGET_SIGNALS, 10.0)) for _ in range(6)]
    bad = can.Message(arbitration_id=good[0].arbitration_id, is_extended_id=False,
                      data=bytes([good[0].data[0] ^ 1]) + bytes(good[0].data[1:]))
    sequence = [good[0], good[0], bad, good[2], good[3], can.Message(is_error_frame=True), good[5]]
    accept = ["HOST_SYNC", "HOST_TARGETS_3"]
    alone = [proto.receiver(accept=accept), proto.receiver()]
    shared = [proto.receiver(accept=accept), proto.receiver()]
    for m in sequence:
        checked = None if m.is_error_frame else proto.frame_checker.check(m)
        for a, b in zip(alone, shared, strict=True):
            assert (a.receive(m) is None) == (b.receive(m, checked) is None)
    for a, b in zip(alone, shared, strict=True):
        assert (a.received, a.accepted, a.filtered, a.rejected) == (b.received, b.accepted, b.filtered,
                                                                   b.rejected)
