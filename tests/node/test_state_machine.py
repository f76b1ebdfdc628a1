"""State machine: every transition, and that SAFE and FAULT are left only by an explicit host command."""

from __future__ import annotations

import numpy as np

from dbc.names import EmcyErrorCode, FaultFlag, NmtCommand, NodeState
from node_emulator.regulator import CLOSED, REGULATE, VENT

S = NodeState


def test_boot_to_pre_operational_after_boot_time(host, cfg):
    assert set(host.bank.states) == {S.BOOT}
    boot_up = host.bank.drain()  # the CANopen-style boot-up heartbeat of every node
    assert len(boot_up) == 24
    host.run(cfg.boot.duration_s * 0.9)
    assert set(host.bank.states) == {S.BOOT}
    host.run(cfg.boot.duration_s * 0.2)
    assert set(host.bank.states) == {S.PRE_OPERATIONAL}
    assert (host.bank.hardware.regulator.mode == CLOSED).all()


def test_frames_in_boot_are_counted_not_acted_on(host):
    host.nmt(NmtCommand.START)
    host.run(0.06, sync=False)
    assert set(host.bank.states) == {S.PRE_OPERATIONAL}
    assert all(n.rx.accepted == 1 for n in host.bank.nodes)


def test_start_stop_and_addressing(host):
    host.run(0.06)
    host.nmt(NmtCommand.START, node_id=5)
    states = host.bank.states
    assert states[4] == S.OPERATIONAL and states.count(S.OPERATIONAL) == 1
    host.nmt(NmtCommand.START)  # broadcast
    assert set(host.bank.states) == {S.OPERATIONAL}
    assert (host.bank.hardware.regulator.mode == REGULATE).all()
    host.nmt(NmtCommand.STOP, node_id=24)
    assert host.bank.states[23] == S.PRE_OPERATIONAL
    assert host.bank.hardware.regulator.mode[23] == CLOSED
    assert host.bank.states[:23].count(S.OPERATIONAL) == 23


def test_enter_safe_and_estop(operational):
    h = operational
    h.nmt(NmtCommand.ENTER_SAFE, node_id=3)
    assert h.bank.states[2] == S.SAFE
    h.estop()
    assert set(h.bank.states) == {S.SAFE}
    assert np.all(h.bank.targets_kpa == h.bank.cfg.watchdog.safe_pressure_kpa)
    h.run(0.8)  # vents towards the safe pressure (0 kPa gauge)
    assert np.all(h.chamber.gauge_kpa < 60.0)


def test_safe_is_left_only_by_an_explicit_nmt_command(operational):
    h = operational
    h.estop()
    # Everything except a START/STOP/RESET addressed to the node keeps it in SAFE.
    h.run(0.3, targets=300.0)
    h.nmt(NmtCommand.ENTER_SAFE)
    h.estop()
    h.nmt(NmtCommand.START, node_id=7)
    states = h.bank.states
    assert states[6] == S.OPERATIONAL
    assert [s for i, s in enumerate(states) if i != 6] == [S.SAFE] * 23
    assert np.all(np.delete(h.bank.targets_kpa, 6) == 0.0)
    h.nmt(NmtCommand.STOP, node_id=8)  # the DBC: SAFE is left only on START (or a reboot)
    assert h.bank.states[7] == S.SAFE
    h.nmt(NmtCommand.RESET, node_id=9)
    assert h.bank.states[8] == S.BOOT
    assert h.bank.states.count(S.SAFE) == 22


def test_start_after_safe_regulates_fresh_targets(operational):
    h = operational
    h.estop()
    h.run(0.2, targets=200.0)
    assert set(h.bank.states) == {S.SAFE}
    h.nmt(NmtCommand.START)
    h.run(0.8, targets=200.0)
    assert set(h.bank.states) == {S.OPERATIONAL}
    assert np.all(np.abs(h.chamber.gauge_kpa - 200.0) < 3.0)


def test_sensor_fault_latches_fault_state_and_vents(operational):
    h = operational
    h.bank.inject_sensor_fault(2, rail_fraction=0.0)  # open wire
    h.run(0.05, targets=100.0)
    n2 = h.bank.node(2)
    assert n2.state == S.FAULT
    assert n2.flags & FaultFlag.SENSOR_FAULT
    assert h.bank.hardware.regulator.mode[1] == VENT
    emcy = h.frames("NODE_EMCY", node=2)
    assert [f.signals["error_code"] for f in emcy] == [EmcyErrorCode.SENSOR_FAULT]
    # The wire is repaired, but only RESET leaves FAULT.
    h.bank.inject_sensor_fault(2, rail_fraction=None)
    h.nmt(NmtCommand.START, node_id=2)
    h.nmt(NmtCommand.STOP, node_id=2)
    h.nmt(NmtCommand.ENTER_SAFE, node_id=2)
    h.run(0.2, targets=100.0)
    assert n2.state == S.FAULT
    h.nmt(NmtCommand.RESET, node_id=2)
    h.run(0.1, targets=100.0)
    assert n2.state == S.PRE_OPERATIONAL and n2.flags == 0


def test_fault_persists_through_reset_while_hardware_is_broken(operational):
    h = operational
    h.bank.inject_sensor_fault(10, rail_fraction=1.0)  # shorted to the supply rail
    h.run(0.05)
    assert h.bank.node(10).state == S.FAULT
    h.nmt(NmtCommand.RESET, node_id=10)
    h.run(0.1)
    assert h.bank.node(10).state == S.FAULT  # the self-test finds it again


def test_overpressure_latches_fault(operational, cfg):
    h = operational
    h.bank.inject_sensor_fault(12, rail_fraction=None, offset_kpa=cfg.limits.overpressure_kpa)  # reads high
    h.run(0.1, targets=100.0)
    n = h.bank.node(12)
    assert n.state == S.FAULT and n.flags & FaultFlag.OVERPRESSURE


def test_stuck_valve_is_detected(operational):
    h = operational
    h.bank.inject_valve_stuck(15)
    h.run(0.1, targets=300.0)  # the regulator opens the fill side; the spool does not follow
    n = h.bank.node(15)
    assert n.state == S.FAULT and n.flags & FaultFlag.VALVE_FAULT


def test_supply_low_sets_and_clears_its_flag(operational):
    h = operational
    h.bank.set_supply_kpa(150.0, nn=20)
    h.run(1.2, targets=300.0)
    n = h.bank.node(20)
    assert n.flags & FaultFlag.SUPPLY_LOW and n.state == S.OPERATIONAL
    h.bank.set_supply_kpa(600.0, nn=20)
    h.run(0.8, targets=300.0)
    assert not n.flags & FaultFlag.SUPPLY_LOW


def test_heartbeat_at_10_hz_with_state(operational):
    h = operational
    h.received.clear()
    h.run(1.0, targets=100.0)
    beats = h.frames("NODE_HEARTBEAT", node=17)
    assert 9 <= len(beats) <= 11
    assert {f.signals["state"] for f in beats} == {S.OPERATIONAL}


def test_status_after_every_sync_and_once_for_a_sync_that_did_not_come(operational, cfg):
    """Each SYNC gets one status from every node; when the next SYNC is [sync]
    status_fallback_after_periods (1.5) periods overdue, every node sends its status once anyway (a SYNC
    lost on the bus must not cost every node a cycle of the host's liveness rule), then nothing until
    a SYNC comes again."""
    h = operational
    h.received.clear()
    t_sync = h.bank.time
    h.sync()
    h.collect()
    assert len(h.frames("NODE_STATUS")) == 24  # the answer to the SYNC
    h.received.clear()
    h.run(0.2, targets=100.0, sync=False)
    late = h.frames("NODE_STATUS")
    assert len(late) == 24 and {f.node for f in late} == set(range(1, 25))  # once per node, not more
    due = cfg.sync.status_fallback_after_periods / 150.0
    assert all(abs((f.timestamp - t_sync) - due) < 2e-3 for f in late)  # node clocks tick at 1 kHz
    assert all(h.bank.node(nn).sent["status_fallback"] == 1 for nn in (1, 12, 24))
    h.received.clear()
    for _ in range(3):
        h.sync()
    h.collect()
    status = h.frames("NODE_STATUS")
    assert len(status) == 72 and {f.node for f in status} == set(range(1, 25))


def test_emcy_respects_the_dbc_inhibit_time(operational):
    h = operational
    node = h.bank.node(11)
    assert node.emcy_inhibit_s > 0  # GenMsgDelayTime of NODE_EMCY_11
    h.received.clear()
    targets = np.full(24, 100.0)
    targets[10] = 511.5  # TARGET_CLAMPED now ...
    h.run(0.02, targets=targets)
    h.bank.inject_sensor_fault(11, rail_fraction=0.0)  # ... and SENSOR_FAULT right after
    h.run(0.05, targets=targets)
    emcy = h.frames("NODE_EMCY", node=11)
    assert [f.signals["error_code"] for f in emcy] == [EmcyErrorCode.TARGET_CLAMPED]
    h.run(node.emcy_inhibit_s, targets=targets)
    emcy = h.frames("NODE_EMCY", node=11)
    codes = [f.signals["error_code"] for f in emcy]
    assert codes == [EmcyErrorCode.TARGET_CLAMPED, EmcyErrorCode.SENSOR_FAULT]
    assert emcy[1].timestamp - emcy[0].timestamp >= node.emcy_inhibit_s * (1 - 1e-3)
    assert emcy[1].signals["fault_flags"] & FaultFlag.SENSOR_FAULT
