"""Hypothesis fuzzing of raw frames into the nodes: random IDs, DLCs, payloads, counters and values.

Properties: nothing raises; no regulator target ever leaves the configured limits; every frame a node
was handed is accounted for exactly once (accepted + filtered + rejected by reason = received), and the
bank delivers each frame to exactly the nodes whose acceptance filter holds its ID.
"""

from __future__ import annotations

import can
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc.names import NmtCommand, NodeState
from node_emulator.bank import NodeBank

HOST_MESSAGES = ["HOST_ESTOP", "HOST_NMT", "HOST_SYNC", *(f"HOST_TARGETS_{k}" for k in range(1, 6))]


@st.composite
def raw_frame(draw: st.DrawFn) -> can.Message:
    ext = draw(st.integers(0, 9)) == 0
    fid = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
    if not ext and draw(st.booleans()):
        fid = draw(st.sampled_from([0x000, 0x001, 0x080, 0x100, 0x101, 0x102, 0x103, 0x104]))
    dlc = draw(st.integers(0, 8))
    data = draw(st.binary(min_size=dlc, max_size=dlc))
    return can.Message(arbitration_id=fid, is_extended_id=ext, data=data, dlc=dlc,
                       is_remote_frame=draw(st.integers(0, 19)) == 0,
                       is_error_frame=draw(st.integers(0, 29)) == 0)


@st.composite
def crc_valid_frame(draw: st.DrawFn, proto) -> can.Message:
    """A frame with a correct CRC, a random counter and random raw values (some out of the DBC range)."""
    name = draw(st.sampled_from(HOST_MESSAGES))
    msg = proto.message(name)
    values = {}
    for sig in msg.signals:
        if sig.name in ("alive", "crc"):
            continue
        raw = draw(st.integers(0, (1 << sig.length) - 1))
        values[sig.name] = raw * sig.scale + sig.offset
    sender = proto.sender(name, alive=draw(st.integers(0, 15)))
    return sender._encode_trusted(values, 0.0)


@st.composite
def corrupted_frame(draw: st.DrawFn, proto) -> can.Message:
    """A CRC-valid frame with one to three payload bits flipped (a bus error the CAN CRC missed)."""
    msg = draw(crc_valid_frame(proto))
    data = bytearray(msg.data)
    for bit in draw(st.lists(st.integers(0, 8 * len(data) - 1), min_size=1, max_size=3, unique=True)):
        data[bit // 8] ^= 1 << (bit % 8)
    msg.data = data
    return msg


def frames(proto):
    one = st.one_of(raw_frame(), crc_valid_frame(proto), corrupted_frame(proto))
    return st.lists(one, min_size=1, max_size=60)


def _started_bank(cfg, proto) -> NodeBank:
    bank = NodeBank(cfg, proto)
    bank.advance(0.06, np.zeros(24))
    bank.receive(proto.sender("HOST_NMT").encode({"command": int(NmtCommand.START), "node_id": 0}))
    return bank


def _check_invariants(bank: NodeBank, cfg) -> None:
    t = bank.hardware.regulator.target_kpa
    assert np.all((t >= cfg.limits.min_kpa) & (t <= cfg.limits.max_kpa))
    for node in bank.nodes:
        rx = node.rx
        assert rx.accepted + rx.filtered + rx.rejected_total == rx.received
        assert node.state in tuple(NodeState)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_one_node_directly(proto, cfg, data):
    bank = _started_bank(cfg, proto)
    node = bank.node(7)
    before = node.rx.received
    sent = data.draw(frames(proto))
    for k, msg in enumerate(sent):
        node.on_frame(msg, 0.06 + 1e-4 * k, bank.time)
        bank.advance(1e-4, np.full(24, 50e3))
    rx = node.rx
    assert rx.received - before == len(sent)
    by_reason = rx.rejected_by_reason()
    assert rx.accepted + rx.filtered + sum(by_reason.values()) == rx.received
    _check_invariants(bank, cfg)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_through_the_bank(proto, cfg, data):
    bank = _started_bank(cfg, proto)
    before = [n.rx.received for n in bank.nodes]
    sent = data.draw(frames(proto))
    expected = np.zeros(24, dtype=int)
    unrouted = 0
    for msg in sent:
        hit = [n.i for n in bank.nodes if msg.is_error_frame
               or (not msg.is_extended_id and msg.arbitration_id in n.accept_ids)]
        expected[hit] += 1
        unrouted += not hit
        bank.receive(msg)
        bank.advance(2e-4, np.full(24, 80e3))
        bank.drain()
    got = np.array([n.rx.received for n in bank.nodes]) - before
    assert got.tolist() == expected.tolist()
    assert bank.unrouted == unrouted
    _check_invariants(bank, cfg)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_safe_is_never_left_without_start_or_reset(proto, cfg, data):
    bank = _started_bank(cfg, proto)
    bank.receive(proto.sender("HOST_ESTOP").encode({"reason": 1}))
    assert set(bank.states) == {NodeState.SAFE}
    node = bank.node(12)
    exits = {int(NmtCommand.START), int(NmtCommand.RESET)}
    for msg in data.draw(frames(proto)):
        before = node.rx.accepted
        node.on_frame(msg, 0.06, bank.time)
        bank.advance(data.draw(st.sampled_from([1e-4, 1e-3, 0.05])), np.full(24, 30e3))
        if node.rx.accepted > before and msg.arbitration_id == proto.message("HOST_NMT").frame_id:
            sig = proto.message("HOST_NMT").decode(bytes(msg.data), decode_choices=False)
            if int(sig["command"]) in exits and int(sig["node_id"]) in (0, 12):
                return  # an explicit exit command arrived: the property holds up to here
        assert node.state == NodeState.SAFE
