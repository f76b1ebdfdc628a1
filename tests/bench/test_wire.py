"""The wire model: bit-time occupancy, arbitration by ID, load and latency, deterministic in sim time."""

from __future__ import annotations

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.bitstuff import actual_frame_bits, crc15, stuffable_bits
from bench.frames import FrameTable
from bench.wire import Wire
from dbc.frame_length import frame_bits
from dbc.names import status_name
from dbc.protocol import Protocol


def _frame(fid: int, dlc: int = 8) -> can.Message:
    return can.Message(arbitration_id=fid, is_extended_id=False, data=bytes(dlc), dlc=dlc)


def _bits_of(data: bytes) -> list[int]:
    return [(b >> k) & 1 for b in data for k in range(7, -1, -1)]


def test_crc15_check_value() -> None:
    assert crc15(_bits_of(b"123456789")) == 0x059E


def test_all_zero_frame_stuff_count() -> None:
    # 34 zero bits (SOF, ID 0, control, DLC 0, CRC of zeros = 0): a stuff bit after every 5 -> 6.
    assert crc15(stuffable_bits(0, b"")[:19]) == 0
    assert actual_frame_bits(0, b"") == 47 + 6


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_actual_length_within_bounds(fid: int, data: bytes) -> None:
    n = len(data)
    assert 8 * n + 47 <= actual_frame_bits(fid, data) <= frame_bits(n)


def test_single_frame_occupies_its_worst_case_time() -> None:
    wire = Wire(1_000_000)
    wire.submit(_frame(0x123), 0.0)
    assert wire.advance(134e-6) == []
    (tx,) = wire.advance(135e-6)
    assert tx.start == 0.0
    assert tx.end == pytest.approx(135e-6)
    assert tx.bits == 135


def test_lowest_id_wins_and_frame_on_wire_is_not_preempted() -> None:
    wire = Wire(1_000_000)
    for fid in (0x300, 0x100, 0x200):
        wire.submit(_frame(fid), 0.0)
    wire.advance(10e-6)  # 0x100 has won and is on the wire
    wire.submit(_frame(0x000, 2), 10e-6)  # higher priority, but arrives during 0x100's frame
    out = wire.advance(1.0)
    assert [tx.msg.arbitration_id for tx in out] == [0x100, 0x000, 0x200, 0x300]
    assert out[1].start == pytest.approx(135e-6)  # waited for 0x100, then beat 0x200 and 0x300
    ends = [tx.end for tx in out]
    assert np.allclose(np.diff([0.0, *ends]), [135e-6, 75e-6, 135e-6, 135e-6])


def test_frame_ready_later_does_not_take_part_in_earlier_arbitration() -> None:
    wire = Wire(1_000_000)
    wire.submit(_frame(0x300), 0.0)
    wire.submit(_frame(0x001), 50e-6)  # ready after 0x300 started: must wait
    out = wire.advance(1.0)
    assert [tx.msg.arbitration_id for tx in out] == [0x300, 0x001]


def _cycle_frames(proto: Protocol, t: float, senders: dict) -> list[tuple[can.Message, str]]:
    out = [(senders["sync"].encode({"cycle": 0, "host_time_us": 0}, t), "host")]
    out += [(m, "host") for m in proto.encode_targets(senders["targets"], np.full(24, 100.0), t)]
    for nn in range(1, 25):
        msg = senders[nn].encode({"pressure": 100.0, "valve_cmd": 0.0, "state": 2, "fault": 0}, t)
        out.append((msg, f"node:{nn:02d}"))
    return out


@pytest.mark.parametrize("stuffing", ["worst", "actual"])
def test_load_and_latency_of_one_control_cycle(proto: Protocol, stuffing: str) -> None:
    """The CONVENTIONS cycle (SYNC + 5 targets + 24 status, all released at the cycle start) at 150 Hz:
    worst-case 3090 bits per 6.667 ms = 46.35 % load, and NODE_STATUS_24 (lowest ID) waits for all."""
    senders = {"sync": proto.sender("HOST_SYNC"), "targets": proto.targets_sender()}
    senders.update({nn: proto.sender(status_name(nn)) for nn in range(1, 25)})
    wire = Wire(proto.bitrate, stuffing, name_of=FrameTable(proto).name)
    period = 1.0 / 150.0
    for k in range(150):
        for msg, src in _cycle_frames(proto, k * period, senders):
            assert wire.submit(msg, k * period, src)
        wire.advance(k * period)
    wire.advance(150 * period)
    stats = wire.stats()
    assert stats.frames == 150 * 30
    lat24 = stats.latency["NODE_STATUS_24"]
    if stuffing == "worst":
        assert stats.load == pytest.approx(3090 / (period * 1e6), rel=1e-9)
        assert lat24.max_s == pytest.approx(3090e-6)
        assert stats.latency["HOST_SYNC"].max_s == pytest.approx(135e-6)
    else:
        assert 0.8 * 0.4635 < stats.load < 0.4635  # real patterns stuff less than the bound
        assert lat24.max_s < 3090e-6
    assert lat24.p50_s <= lat24.p99_s <= lat24.max_s
    # Priority order: every status frame of a lower node number is delivered first.
    assert stats.latency["NODE_STATUS_01"].max_s < lat24.p50_s


def test_tx_queue_overflow_is_counted_not_silent() -> None:
    wire = Wire(1_000_000, tx_queue_limit=3)
    assert all(wire.submit(_frame(0x200), 0.0, "node:01") for _ in range(3))
    assert not wire.submit(_frame(0x200), 0.0, "node:01")
    assert wire.submit(_frame(0x201), 0.0, "node:02")
    wire.advance(1.0)
    assert wire.stats().tx_overflow == {"node:01": 1}
    assert wire.stats().frames == 4


def test_time_cannot_go_backwards() -> None:
    wire = Wire()
    wire.advance(1.0)
    with pytest.raises(ValueError, match="backwards"):
        wire.advance(0.5)
    with pytest.raises(ValueError, match="into the past"):
        wire.submit(_frame(1), 0.5)


def test_bad_configuration_is_rejected() -> None:
    with pytest.raises(ValueError, match="stuffing"):
        Wire(stuffing="typical")
    with pytest.raises(ValueError, match="bitrate"):
        Wire(bitrate=0)
