"""The bank on a real python-can ``virtual`` bus: one handle for all 24 nodes; the host on another."""

from __future__ import annotations

import asyncio
import uuid

import can
import numpy as np

from dbc.names import NmtCommand, NodeState
from node_emulator.bank import NodeBank
from node_emulator.driver import BusDriver, open_bus


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append(m)
    return out


def test_sync_is_answered_by_24_status_frames_that_decode(cfg, proto):
    channel = f"umarm-test-{uuid.uuid4().hex}"
    host_bus = open_bus("virtual", channel)
    node_bus = open_bus("virtual", channel)
    try:
        driver = BusDriver(NodeBank(cfg, proto), node_bus, dt=1e-3)
        host_rx = proto.receiver()
        nmt, sync, tx = proto.sender("HOST_NMT"), proto.sender("HOST_SYNC"), proto.targets_sender()
        driver.run(0.06)
        host_bus.send(nmt.encode({"command": int(NmtCommand.START), "node_id": 0}))
        status = []
        for cycle in range(60):
            for frame in tx.encode(np.full(24, 120.0)):
                host_bus.send(frame)
            host_bus.send(sync.encode({"cycle": cycle, "host_time_us": cycle * 6667}))
            for _ in range(7):
                driver.step()
            for msg in _drain(host_bus):
                decoded = host_rx.receive(msg)
                assert decoded is not None, f"0x{msg.arbitration_id:03X} {msg.data.hex()}"
                if decoded.kind == "NODE_STATUS":
                    status.append(decoded)
        assert host_rx.rejected_total == 0
        assert len(status) == 60 * 24
        last = {f.node: f.signals for f in status[-24:]}
        assert sorted(last) == list(range(1, 25))
        assert all(s["state"] == NodeState.OPERATIONAL and s["fault"] == 0 for s in last.values())
        assert all(abs(s["pressure"] - 120.0) <= 2.0 for s in last.values())
        assert driver.bank.unrouted == 0
    finally:
        host_bus.shutdown()
        node_bus.shutdown()


async def test_async_driver_runs_alongside_a_host_coroutine(cfg, proto):
    channel = f"umarm-test-{uuid.uuid4().hex}"
    host_bus = open_bus("virtual", channel)
    node_bus = open_bus("virtual", channel)
    try:
        driver = BusDriver(NodeBank(cfg, proto), node_bus)

        async def host() -> None:
            while driver.bank.time < cfg.boot.duration_s * 1.1:  # START is ignored during BOOT
                await asyncio.sleep(0)
            host_bus.send(proto.sender("HOST_NMT").encode({"command": int(NmtCommand.START), "node_id": 0}))

        await asyncio.gather(driver.run_async(0.2, realtime=False), host())
        assert set(driver.bank.states) == {NodeState.OPERATIONAL}
        beats = [m for m in _drain(host_bus) if 0x701 <= m.arbitration_id <= 0x718]
        assert len(beats) >= 24 * 2  # boot-up heartbeat + 10 Hz
    finally:
        host_bus.shutdown()
        node_bus.shutdown()
