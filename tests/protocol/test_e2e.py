"""E2E protection and receive-side checks: each rejection reason, the counter policy, the books balance."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import e2e
from dbc.names import TARGET_SIGNALS
from dbc.receiver import REASONS

STATUS = {"pressure": 200.0, "valve_cmd": 0.5, "state": 2, "fault": 0}


def _raw(proto, name: str, raw: dict[str, int]) -> can.Message:
    """A frame with chosen raw values and a *correct* CRC, packed by cantools (for out-of-range cases)."""
    msg = proto.message(name)
    values = {s.name: 0 for s in msg.signals} | raw | {"crc": 0}
    data0 = msg.encode(values, scaling=False, strict=False)
    values["crc"] = e2e.frame_crc(msg.frame_id, data0)
    return can.Message(arbitration_id=msg.frame_id, is_extended_id=False,
                       data=msg.encode(values, scaling=False, strict=False))


def test_crc8_sae_j1850_check_value() -> None:
    assert e2e.crc8(b"123456789") == 0x4B  # catalogue check value of CRC-8/SAE-J1850
    assert e2e.crc8(b"") == 0x00


def test_crc_covers_the_frame_id(proto) -> None:
    frame = proto.sender("NODE_STATUS_03").encode(STATUS)
    moved = can.Message(arbitration_id=0x184, is_extended_id=False, data=frame.data)  # same layout, node 4
    rx = proto.receiver()
    assert rx.receive(moved) is None
    assert rx.rejected == {("NODE_STATUS_04", "crc"): 1}


def test_flipped_payload_bits_fail_crc(proto) -> None:
    rx = proto.receiver()
    tx = proto.sender("HOST_SYNC")
    for bit in range(64):
        frame = tx.encode({"cycle": 77, "host_time_us": 123456})
        data = bytearray(frame.data)
        data[bit // 8] ^= 1 << (bit % 8)
        frame.data = data
        rx.forget()
        assert rx.receive(frame) is None
    assert rx.rejected_by_reason()["crc"] == 64


def test_each_reason_is_counted(proto) -> None:
    rx = proto.receiver()
    tx = proto.sender("NODE_STATUS_05")
    good = tx.encode(STATUS)
    assert rx.receive(good) is not None
    assert rx.receive(good) is None  # repeat
    for _ in range(3):
        tx.encode(STATUS)  # three lost on the bus: beyond the DBC's MaxDeltaCounter 3
    assert rx.receive(tx.encode(STATUS)) is None  # skip (WRONG_SEQUENCE)
    assert rx.receive(tx.encode(STATUS)) is not None  # resynchronised
    short = tx.encode(STATUS)
    assert rx.receive(can.Message(arbitration_id=short.arbitration_id, is_extended_id=False,
                                  data=short.data[:3])) is None
    assert rx.receive(can.Message(arbitration_id=0x555, is_extended_id=False, data=b"\0" * 4)) is None
    assert rx.receive(can.Message(arbitration_id=0x185, is_extended_id=True, data=good.data)) is None
    assert rx.receive(can.Message(arbitration_id=0x185, is_extended_id=False, is_remote_frame=True,
                                  dlc=4)) is None
    assert rx.receive(can.Message(is_error_frame=True)) is None
    assert rx.receive(_raw(proto, "NODE_STATUS_05", {"alive": 6, "valve_cmd": -32})) is None
    assert rx.rejected_by_reason() == {
        "frame_type": 3, "unknown_id": 1, "dlc": 1, "crc": 0, "counter_repeat": 1, "counter_skip": 1,
        "out_of_range": 1,
    }
    assert rx.rejected_by_message("NODE_STATUS_05") == {
        "counter_repeat": 1, "counter_skip": 1, "dlc": 1, "frame_type": 1, "out_of_range": 1}
    assert rx.received == rx.accepted + rx.filtered + rx.rejected_total


@pytest.mark.parametrize(("name", "raw"), [
    ("NODE_STATUS_01", {"valve_cmd": -32}),       # -32/31 < -1
    ("NODE_STATUS_01", {"state": 5}),             # not a NodeState
    ("NODE_HEARTBEAT_12", {"state": 7}),
    ("HOST_NMT", {"command": 0}),                 # not an NmtCommand
    ("HOST_NMT", {"command": 1, "node_id": 25}),  # beyond node 24
    ("HOST_ESTOP", {"reason": 5}),
    ("NODE_EMCY_03", {"error_code": 200}),
])
def test_out_of_range_values_are_dropped(proto, name: str, raw: dict[str, int]) -> None:
    rx = proto.receiver()
    assert rx.receive(_raw(proto, name, raw)) is None
    assert rx.rejected == {(name, "out_of_range"): 1}


def test_in_range_edges_pass(proto) -> None:
    rx = proto.receiver()
    edge = rx.receive(_raw(proto, "NODE_STATUS_01", {"valve_cmd": -31, "state": 4}))
    assert edge.signals["valve_cmd"] == -1.0
    assert rx.receive(_raw(proto, "HOST_NMT", {"command": 4, "node_id": 24})) is not None


def test_gaps_within_the_dbcs_max_delta_are_accepted_and_counted(proto) -> None:
    """AUTOSAR E2E OK_SOME_LOST: a cyclic message may lose up to MaxDeltaCounter - 1 = 2 frames in a row
    (the DBC's E2EMaxDeltaCounter 3) and the next is accepted, the gap counted as lost frames, not as an
    error; an event message (HOST_ESTOP, 14) accepts any forward step, so a lost e-stop never gets the
    next one refused; a repeat is refused for both."""
    assert proto.max_delta_counter("NODE_STATUS_01") == proto.max_delta_counter("HOST_SYNC") == 3
    assert proto.max_delta_counter("NODE_HEARTBEAT_24") == 3
    assert proto.max_delta_counter("HOST_ESTOP") == proto.max_delta_counter("NODE_EMCY_07") == 14
    rx = proto.receiver()
    tx = proto.sender("NODE_STATUS_02")
    assert rx.receive(tx.encode(STATUS)) is not None
    tx.encode(STATUS)  # one lost
    assert rx.receive(tx.encode(STATUS)) is not None
    tx.encode(STATUS)
    tx.encode(STATUS)  # two lost
    assert rx.receive(tx.encode(STATUS)) is not None
    assert (rx.some_lost, rx.frames_lost, rx.lost_by_message) == (2, 3, {"NODE_STATUS_02": 3})
    assert rx.rejected_total == 0
    estop = proto.sender("HOST_ESTOP")
    assert rx.receive(estop.encode({"reason": 4})) is not None
    lost = [estop.encode({"reason": 4}) for _ in range(12)]  # twelve e-stops lost
    latest = estop.encode({"reason": 4})
    assert rx.receive(latest) is not None
    assert rx.receive(latest) is None  # a repeat: refused
    assert rx.receive(lost[-1]) is None  # the one before it, arriving late: a step back, refused
    assert rx.frames_lost == 3 + 12
    assert rx.rejected_by_reason()["counter_repeat"] == rx.rejected_by_reason()["counter_skip"] == 1


def test_counter_wraps_and_max_delta(proto) -> None:
    tx = proto.sender("HOST_SYNC", alive=14)
    rx = proto.receiver(max_delta=1)
    for c in range(20):  # 14, 15, 0, 1, ... all fresh
        assert rx.receive(tx.encode({"cycle": c, "host_time_us": c})) is not None
    lenient = proto.receiver(max_delta=3)
    assert lenient.receive(tx.encode({"cycle": 0, "host_time_us": 0})) is not None
    tx.encode({"cycle": 0, "host_time_us": 0})
    tx.encode({"cycle": 0, "host_time_us": 0})  # two lost: delta 3 is still fresh
    assert lenient.receive(tx.encode({"cycle": 0, "host_time_us": 0})) is not None
    for _ in range(4):
        tx.encode({"cycle": 0, "host_time_us": 0})  # four lost: delta 5 is a skip
    assert lenient.receive(tx.encode({"cycle": 0, "host_time_us": 0})) is None
    assert lenient.rejected_by_reason()["counter_skip"] == 1


def test_bad_crc_does_not_move_the_counter_reference(proto) -> None:
    tx = proto.sender("NODE_HEARTBEAT_02")
    rx = proto.receiver()
    assert rx.receive(tx.encode({"state": 2, "fault_flags": 0})) is not None
    frame = tx.encode({"state": 2, "fault_flags": 0})
    corrupt = bytearray(frame.data)
    corrupt[2] ^= 0x10
    assert rx.receive(can.Message(arbitration_id=frame.arbitration_id, is_extended_id=False,
                                  data=corrupt)) is None
    assert rx.receive(frame) is not None  # the intact copy is still the next counter value
    assert rx.rejected == {("NODE_HEARTBEAT_02", "crc"): 1}


def test_forget_accepts_a_restarted_sender(proto) -> None:
    rx = proto.receiver()
    tx = proto.sender("NODE_STATUS_08")
    for _ in range(5):
        rx.receive(tx.encode(STATUS))
    rx.forget("NODE_STATUS_08")
    assert rx.receive(proto.sender("NODE_STATUS_08").encode(STATUS)) is not None  # counter 0 again


def test_boot_up_heartbeat_resynchronises_a_rebooted_node(proto) -> None:
    """A rebooted node's counters all restart at 0; its boot-up heartbeat (state BOOT, alive 0) is
    accepted and resets the references of every message of that node -- not of any other node."""
    rx = proto.receiver(max_delta=1)
    hb, st3, other = (proto.sender(n) for n in ("NODE_HEARTBEAT_03", "NODE_STATUS_03", "NODE_STATUS_04"))
    for _ in range(5):
        assert rx.receive(hb.encode({"state": 2, "fault_flags": 0})) is not None
        assert rx.receive(st3.encode(STATUS)) is not None
        assert rx.receive(other.encode(STATUS)) is not None
    hb, st3 = proto.sender("NODE_HEARTBEAT_03"), proto.sender("NODE_STATUS_03")  # power back: fresh counters
    boot = rx.receive(hb.encode({"state": 0, "fault_flags": 0}))
    assert boot is not None and boot.signals["state"] == 0
    assert rx.receive(st3.encode(STATUS)) is not None  # status counter 0 again: the new reference
    assert rx.receive(proto.sender("NODE_STATUS_04").encode(STATUS)) is None  # node 4 did not reboot
    assert rx.restarts == 1 and rx.rejected_by_reason()["counter_skip"] == 1
    # only the boot-up frame itself: BOOT with a non-zero counter, or state 2 at 0, is still a skip
    for raw in ({"alive": 7, "state": 0}, {"alive": 0, "state": 2}):
        assert rx.receive(_raw(proto, "NODE_HEARTBEAT_03", raw)) is None
    assert rx.restarts == 1 and rx.rejected_by_reason()["counter_skip"] == 3


def test_acceptance_filter_counts_filtered_not_rejected(proto) -> None:
    rx = proto.receiver(accept=["HOST_SYNC", 0x100])
    assert rx.receive(proto.sender("NODE_STATUS_01").encode(STATUS)) is None
    assert rx.receive(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"")) is None
    assert rx.receive(proto.sender("HOST_TARGETS_1").encode(dict.fromkeys(
        ["target_a", "target_b", "target_c", "target_d", "target_e"], 1.0))) is not None
    assert (rx.filtered, rx.accepted, rx.rejected_total) == (2, 1, 0)


frames = st.builds(
    lambda fid, ext, data, remote: can.Message(arbitration_id=fid, is_extended_id=ext, data=data,
                                               is_remote_frame=remote, dlc=len(data)),
    st.one_of(st.integers(0, 0x7FF), st.sampled_from([0x000, 0x001, 0x080, 0x100, 0x104, 0x181, 0x718])),
    st.booleans(), st.binary(min_size=0, max_size=8), st.booleans(),
)


@pytest.mark.parametrize("accept", [None, ["HOST_ESTOP", "HOST_NMT", "HOST_SYNC", "HOST_TARGETS_2"]])
def test_random_frames_never_raise_and_the_books_balance(proto, accept) -> None:
    rx = proto.receiver(accept=accept)
    tx = proto.sender("HOST_TARGETS_2")
    sent = 0

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(st.lists(st.one_of(frames, st.just(None)), max_size=12))
    def check(batch):
        nonlocal sent
        for m in batch:
            if m is None:  # interleave valid frames so the counter and accept paths run too
                m = tx.encode(dict.fromkeys(TARGET_SIGNALS, 2.5))
            sent += 1
            d = rx.receive(m)
            if d is not None:
                assert d.frame_id == m.arbitration_id
        assert rx.received == sent == rx.accepted + rx.filtered + rx.rejected_total
        assert set(rx.rejected_by_reason()) == set(REASONS)

    check()
    assert rx.accepted > 0 and rx.rejected_total > 0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.integers(0, 15), min_size=1, max_size=40), st.integers(1, 4))
def test_counter_policy_matches_its_specification(proto, counters: list[int], max_delta: int) -> None:
    """Arbitrary alive sequences with valid CRCs: accepted exactly when 1 <= delta <= max_delta against
    the last CRC-valid counter (the first frame always), everything else counted as repeat or skip."""
    rx = proto.receiver(max_delta=max_delta)
    last = None
    expected = {"accepted": 0, "counter_repeat": 0, "counter_skip": 0}
    for c in counters:
        got = rx.receive(_raw(proto, "NODE_HEARTBEAT_05", {"alive": c, "state": 1}))
        delta = None if last is None else (c - last) % 16
        if delta is None or 1 <= delta <= max_delta:
            expected["accepted"] += 1
            assert got is not None and got.signals["alive"] == c
        else:
            expected["counter_repeat" if delta == 0 else "counter_skip"] += 1
            assert got is None
        last = c
    reasons = rx.rejected_by_reason()
    assert (rx.accepted, reasons["counter_repeat"], reasons["counter_skip"]) == tuple(expected.values())


@pytest.mark.parametrize("old_heartbeats", [14, 15, 16])  # the boot-up's alive 0 lands 3, 2, 1 ahead
def test_a_boot_up_heartbeat_within_max_delta_still_restarts_the_node(proto, old_heartbeats: int) -> None:
    """A boot-up heartbeat whose alive 0 happens to be a step the DBC's MaxDeltaCounter accepts is still
    a restart, not a gap: the node's status counter restarts at 0 too and must not read as a skip."""
    rx = proto.receiver()
    hb, st = proto.sender("NODE_HEARTBEAT_14"), proto.sender("NODE_STATUS_14")
    for _ in range(old_heartbeats):
        assert rx.receive(hb.encode({"state": 2, "fault_flags": 0})) is not None
    for _ in range(7):
        assert rx.receive(st.encode(STATUS)) is not None
    hb, st = proto.sender("NODE_HEARTBEAT_14"), proto.sender("NODE_STATUS_14")  # power back on
    assert rx.receive(hb.encode({"state": 0, "fault_flags": 0})) is not None
    assert rx.receive(st.encode(STATUS)) is not None
    assert (rx.restarts, rx.frames_lost, rx.rejected_total) == (1, 0, 0)
