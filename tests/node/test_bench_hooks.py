"""Bench-side node faults that are not firmware logic: isolation from the bus and power cycling."""

from __future__ import annotations

from dbc.names import NodeState
from node_emulator.regulator import CLOSED


def test_isolated_node_is_silent_and_its_watchdog_acts(operational, cfg):
    h = operational
    h.bank.isolate(7)
    h.received.clear()
    h.run(cfg.watchdog.safe_after_s + 0.05, targets=100.0)
    assert not [f for f in h.received if f.node == 7]
    assert h.bank.node(7).state == NodeState.SAFE  # firmware ran on without targets
    assert h.bank.node(8).state == NodeState.OPERATIONAL
    assert h.bank.discarded[6] > 0 and h.bank.undelivered[6] > 0
    h.bank.isolate(7, False)
    h.received.clear()
    h.run(0.05, targets=100.0)
    assert h.frames("NODE_STATUS", node=7)


def test_power_cycle_restarts_the_firmware_fresh(operational):
    h = operational
    node = h.bank.node(3)
    h.bank.cut_power(3)
    assert h.bank.hardware.regulator.mode[2] == CLOSED
    h.received.clear()
    h.run(0.3, targets=100.0)
    assert not [f for f in h.received if f.node == 3]
    assert node.state == NodeState.OPERATIONAL  # halted, not transitioned: nothing ran
    h.bank.restore_power(3)
    assert node.state == NodeState.BOOT and node.rx.received == 0
    boot_up = [m for m in h.bank.drain() if m.arbitration_id == 0x703]
    assert len(boot_up) == 1
    assert h.proto.message("NODE_HEARTBEAT_03").decode(bytes(boot_up[0].data))["alive"] == 0
    h.rx.forget("NODE_HEARTBEAT_03")
    h.rx.forget("NODE_STATUS_03")
    h.run(0.1, targets=100.0)
    assert node.state == NodeState.PRE_OPERATIONAL  # waits for the host's START like after power-up
