"""``host.can_io.discard_queued``: what ``umarm host`` drops before its first cycle.

Why a test: the deploy path (hil_tests/test_deploy_path.py) found that frames queued while the host built
its controller overflowed the socket and cost every node an alive-counter error; the host now reads the
backlog away before it starts. It must drop exactly what was waiting, and nothing that comes after.
"""

from __future__ import annotations

import can

from dbc.names import heartbeat_name
from dbc.protocol import load_protocol
from host.can_io import discard_queued, open_bus


def test_discards_exactly_the_queued_frames_and_the_next_one_is_received() -> None:
    proto = load_protocol()
    beat = proto.sender(heartbeat_name(7))
    host = open_bus("virtual:discard-test")
    node = can.Bus(interface="virtual", channel="discard-test")
    try:
        for _ in range(37):
            node.send(beat.encode({"state": 1, "fault_flags": 0}))
        assert discard_queued(host) == 37
        assert host.recv(timeout=0) is None
        node.send(beat.encode({"state": 1, "fault_flags": 0}))
        got = host.recv(timeout=1.0)
        assert got is not None and got.arbitration_id == 0x707
        assert discard_queued(host, limit=5) == 0
    finally:
        node.shutdown()
        host.shutdown()


def test_the_limit_bounds_a_flood() -> None:
    host = open_bus("virtual:discard-flood")
    node = can.Bus(interface="virtual", channel="discard-flood")
    try:
        for i in range(20):
            node.send(can.Message(arbitration_id=0x082, data=bytes([i, 0, 0, 0]), is_extended_id=False))
        assert discard_queued(host, limit=8) == 8
        assert discard_queued(host) == 12
    finally:
        node.shutdown()
        host.shutdown()
