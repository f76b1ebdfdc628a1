"""Every signal survives Sender -> Receiver over its whole range (exhaustive where small, fuzzed else)."""

from __future__ import annotations

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc.names import N_NODES, muscle_slot, node_of_muscle, slot_muscle
from dbc.protocol import ProtocolError


def _raw_bounds(sig) -> tuple[int, int]:
    """Raw integer range that maps into [minimum, maximum]."""
    lo = round((sig.minimum - sig.offset) / sig.scale)
    hi = round((sig.maximum - sig.offset) / sig.scale)
    return min(lo, hi), max(lo, hi)


def _payload(msg) -> list:
    return [s for s in msg.signals if s.name not in ("crc", "alive")]


def _phys(sig, raw: int) -> float | int:
    return raw if (sig.scale == 1 and sig.offset == 0) else raw * sig.scale + sig.offset


REPRESENTATIVE = [
    "HOST_ESTOP", "HOST_NMT", "HOST_SYNC", "HOST_TARGETS_1", "HOST_TARGETS_5", "NODE_EMCY_01", "NODE_EMCY_24",
    "NODE_STATUS_01", "NODE_STATUS_24", "NODE_HEARTBEAT_01", "NODE_HEARTBEAT_24",
]


@pytest.mark.parametrize("name", REPRESENTATIVE)
def test_small_signals_exhaustively(proto, name: str) -> None:
    """Each signal of <= 10 bit takes every raw value of its range while the others sit at their minimum."""
    msg = proto.message(name)
    tx = proto.sender(name)
    rx = proto.receiver()
    base = {s.name: _phys(s, _raw_bounds(s)[0]) for s in _payload(msg)}
    n = 0
    for sig in _payload(msg):
        lo, hi = _raw_bounds(sig)
        raws = range(lo, hi + 1) if sig.length <= 10 else (lo, lo + 1, (lo + hi) // 2, hi - 1, hi)
        for raw in raws:
            values = {**base, sig.name: _phys(sig, raw)}
            frame = rx.receive(tx.encode(values))
            n += 1
            assert frame is not None, (name, sig.name, raw, rx.rejected)
            assert frame.name == name
            for k, v in values.items():
                assert frame.signals[k] == pytest.approx(v, abs=1e-12), (name, k, raw)
    assert rx.accepted == n and rx.rejected_total == 0


@st.composite
def message_and_values(draw, proto):
    msg = draw(st.sampled_from(proto.messages))
    values = {}
    for s in _payload(msg):
        lo, hi = _raw_bounds(s)
        values[s.name] = _phys(s, draw(st.integers(lo, hi)))
    return msg.name, values


def test_every_message_fuzzed(proto) -> None:
    senders = {m.name: proto.sender(m.name) for m in proto.messages}
    rx = proto.receiver()

    @settings(max_examples=400, deadline=None, derandomize=True)
    @given(message_and_values(proto))
    def check(case):
        name, values = case
        frame = rx.receive(senders[name].encode(values))
        assert frame is not None, (name, values, rx.rejected)
        for k, v in values.items():
            assert frame.signals[k] == pytest.approx(v, abs=1e-12)
        if name.startswith("NODE_"):
            assert frame.node == int(name[-2:])

    check()
    assert rx.rejected_total == 0


def test_decoded_values_equal_cantools_scaled_decode(proto) -> None:
    tx = proto.sender("NODE_STATUS_09")
    rx = proto.receiver()
    for raw in range(-31, 32):
        msg = tx.encode({"pressure": 123.5, "valve_cmd": raw / 31, "state": 2, "fault": 1})
        ref = proto.message("NODE_STATUS_09").decode(msg.data, decode_choices=False)
        assert rx.receive(msg).signals == ref


def test_targets_map_muscles_to_slots(proto) -> None:
    tx = proto.targets_sender()
    rx = proto.receiver()
    pressures = np.arange(N_NODES) * 10.0 + 0.5
    frames = proto.encode_targets(tx, pressures)
    assert [f.arbitration_id for f in frames] == [0x100, 0x101, 0x102, 0x103, 0x104]
    got = {}
    for f in frames:
        d = rx.receive(f)
        for sig, v in d.signals.items():
            if sig.startswith("target_"):
                i = slot_muscle(d.name, sig)
                if i is None:
                    assert v == 0.0
                else:
                    got[i] = v
    assert [got[i] for i in range(N_NODES)] == pressures.tolist()
    for i in range(N_NODES):
        assert slot_muscle(*muscle_slot(i)) == i
        assert node_of_muscle(i) == i + 1


def test_targets_clip_to_the_bus_range_and_reject_nan(proto) -> None:
    tx = proto.targets_sender()
    rx = proto.receiver()
    p = np.full(N_NODES, 100.0)
    p[0], p[23] = -20.0, 900.0
    frames = tx.encode(p)
    assert rx.receive(frames[0]).signals["target_a"] == 0.0
    assert rx.receive(frames[4]).signals["target_d"] == 511.5
    p[5] = np.nan
    with pytest.raises(ProtocolError, match="finite"):
        tx.encode(p)
    with pytest.raises(ProtocolError, match="24 pressures"):
        tx.encode(p[:20])


def test_sender_rejects_out_of_range_and_missing_signals(proto) -> None:
    tx = proto.sender("NODE_STATUS_01")
    with pytest.raises(ProtocolError, match="NODE_STATUS_01"):
        tx.encode({"pressure": 600.0, "valve_cmd": 0.0, "state": 2, "fault": 0})
    with pytest.raises(ProtocolError, match="NODE_STATUS_01"):
        tx.encode({"pressure": 10.0, "state": 2, "fault": 0})
    assert tx.alive == 0  # a failed encode does not consume a counter value
    with pytest.raises(ProtocolError, match="NO_SUCH"):
        proto.sender("NO_SUCH")


def test_over_the_virtual_bus(proto) -> None:
    """Host -> node 7's acceptance filter over python-can's virtual bus, the bench's real transport."""
    with can.Bus(interface="virtual", channel="proto-test") as host, \
         can.Bus(interface="virtual", channel="proto-test") as node:
        name, _sig = muscle_slot(6)
        rx = proto.receiver(accept=["HOST_ESTOP", "HOST_NMT", "HOST_SYNC", name])
        sync = proto.sender("HOST_SYNC")
        targets = proto.targets_sender()
        for cycle in range(3):
            host.send(sync.encode({"cycle": cycle, "host_time_us": 6667 * cycle}))
            for f in targets.encode(np.full(N_NODES, 50.0 + cycle)):
                host.send(f)
        got = []
        while (m := node.recv(timeout=0.1)) is not None:
            d = rx.receive(m)
            if d is not None:
                got.append((d.name, d.signals.get("cycle", d.signals.get("target_b"))))
        assert got == [("HOST_SYNC", 0), (name, 50.0), ("HOST_SYNC", 1), (name, 51.0), ("HOST_SYNC", 2),
                       (name, 52.0)]
        assert rx.filtered == 12 and rx.rejected_total == 0


def test_name_helpers_reject_bad_indices() -> None:
    from dbc.names import split_name, status_name

    assert status_name(7) == "NODE_STATUS_07" and split_name("NODE_STATUS_07") == ("NODE_STATUS", 7)
    assert split_name("HOST_SYNC") == ("HOST_SYNC", None)
    for bad in (0, 25):
        with pytest.raises(ValueError, match=r"outside 1\.\.24"):
            status_name(bad)
    with pytest.raises(ValueError, match="muscle index 24"):
        muscle_slot(24)
