"""``host.unix_bus``: the AF_UNIX datagram bus between processes (``open_bus("unix:DIR")``).

Two processes at the demo's traffic (48 frames per 6.67 ms cycle from the bench side, 6 from the host
side, the host side draining once per cycle as ``TxRx.poll`` does) must lose nothing and keep each
sender's order -- the queue limit of a plain AF_UNIX datagram socket (10 datagrams) would fail this.
A peer that shuts down or died without cleaning up is dropped; shutdown removes the socket files.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from host.can_io import BusError, open_bus
from host.unix_bus import UnixDatagramBus

PERIOD_S = 1 / 150
SECONDS = 3.0
CYCLES = round(SECONDS / PERIOD_S)
BENCH_PER_CYCLE = 48
HOST_PER_CYCLE = 6


def _frame(arb_id: int, seq: int) -> can.Message:
    return can.Message(arbitration_id=arb_id, data=struct.pack("<IHBB", seq, arb_id, 0xA5, 0x5A),
                       is_extended_id=False)


def _cyclic(bus: can.BusABC, per_cycle: int, base_id: int, stop_after_idle_s: float) -> list[tuple[int, int]]:
    """Send ``per_cycle`` frames every PERIOD_S (absolute deadlines) for CYCLES, draining the bus once
    per cycle; then drain until the peer has been quiet for ``stop_after_idle_s``. Returns what arrived."""
    got: list[tuple[int, int]] = []
    seq = 0
    t_next = time.monotonic()
    for _ in range(CYCLES):
        while (m := bus.recv(timeout=0.0)) is not None:
            got.append((struct.unpack_from("<I", m.data)[0], m.arbitration_id))
        for k in range(per_cycle):
            bus.send(_frame(base_id + k, seq))
            seq += 1
        t_next += PERIOD_S
        time.sleep(max(0.0, t_next - time.monotonic()))
    while (m := bus.recv(timeout=stop_after_idle_s)) is not None:
        got.append((struct.unpack_from("<I", m.data)[0], m.arbitration_id))
    return got


def _bench_side(directory: str) -> None:
    """The child process (this file run as a script): the bench's side of the traffic, result on stdout."""
    bus = open_bus(f"unix:{directory}")
    try:
        assert isinstance(bus, UnixDatagramBus) and bus.wait_for_peers(1, 30.0)
        got = _cyclic(bus, BENCH_PER_CYCLE, 0x180, 1.0)
        print(json.dumps({"got": got, "tx_dropped": bus.tx_dropped}))
    finally:
        bus.shutdown()


def test_two_processes_exchange_the_demos_traffic_without_loss_in_order(tmp_path: Path) -> None:
    directory = tmp_path / "bus"
    host = open_bus(f"unix:{directory}")
    child = subprocess.Popen([sys.executable, __file__, str(directory)], stdout=subprocess.PIPE, text=True)
    try:
        assert isinstance(host, UnixDatagramBus) and host.wait_for_peers(1, 30.0)
        got = _cyclic(host, HOST_PER_CYCLE, 0x100, 1.0)
        out, _ = child.communicate(timeout=60.0)
        assert child.returncode == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        host.shutdown()
    result = json.loads(out)
    sent_by_bench = CYCLES * BENCH_PER_CYCLE
    assert result["tx_dropped"] == 0 and host.tx_dropped == 0
    # every frame, exactly once, in the order sent (seq numbers run 0, 1, 2, ... per sender)
    assert [seq for seq, _ in got] == list(range(sent_by_bench))
    assert [arb for _, arb in got[:BENCH_PER_CYCLE]] == [0x180 + k for k in range(BENCH_PER_CYCLE)]
    assert [seq for seq, _ in result["got"]] == list(range(CYCLES * HOST_PER_CYCLE))
    assert list(directory.iterdir()) == []  # both ends removed their socket files


def test_frames_keep_their_bytes_flags_and_no_echo(tmp_path: Path) -> None:
    a, b = open_bus(f"unix:{tmp_path}"), open_bus(f"unix:{tmp_path}")
    try:
        assert a.wait_for_peers(1, 5.0) and b.wait_for_peers(1, 5.0)
        sent = can.Message(arbitration_id=0x185, data=bytes([0x00, 0xFF, 0x12, 0x80]), is_extended_id=False,
                           timestamp=1234.5)
        a.send(sent)
        got = b.recv(timeout=5.0)
        assert got is not None
        assert (got.arbitration_id, bytes(got.data), got.dlc, got.is_extended_id, got.timestamp) == \
            (0x185, bytes([0x00, 0xFF, 0x12, 0x80]), 4, False, 1234.5)
        assert got.is_rx and got.channel == f"unix:{tmp_path}"
        assert a.recv(timeout=0.05) is None  # no own echo
    finally:
        a.shutdown()
        b.shutdown()


def test_a_closed_or_dead_peer_is_dropped(tmp_path: Path) -> None:
    a, b, c = (open_bus(f"unix:{tmp_path}") for _ in range(3))
    # a process that died without cleaning up: its socket file stays, nothing is bound to it
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    stale.bind(str(tmp_path / "dead0.s"))
    stale.close()
    try:
        assert a.wait_for_peers(2, 5.0)
        assert len(a.peers) == 2  # b and c, never the stale file
        c.shutdown()
        a.send(_frame(0x100, 1))
        assert b.recv(timeout=5.0) is not None
        deadline = time.monotonic() + 5.0
        while len(a.peers) != 1 and time.monotonic() < deadline:
            a.send(_frame(0x100, 2))
            time.sleep(0.01)
        assert a.peers == [b.me]
        assert not any(p.name.startswith(c.me) or p.name.endswith(f".{c.me}.i") for p in tmp_path.iterdir())
    finally:
        a.shutdown()
        b.shutdown()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dead0.s"]


def test_bad_channels_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(BusError, match="expected unix:DIRECTORY"):
        open_bus("unix:")
    with pytest.raises(BusError, match="too long for a socket path"):
        open_bus(f"unix:{tmp_path / ('x' * 120)}")
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(BusError, match="cannot open the bus"):
        open_bus(f"unix:{blocker}")
    assert os.listdir(tmp_path) == ["file"]


if __name__ == "__main__":
    _bench_side(sys.argv[1])
