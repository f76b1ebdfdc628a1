"""Supervision without the controller: scripted node frames, encoded through dbc.protocol, on a
python-can virtual bus into the host's TxRx; and the pure per-cycle verdict logic."""

from __future__ import annotations

import itertools
import time

import can
import pytest

from dbc.names import EmcyErrorCode, EstopReason, FaultFlag, NodeState, emcy_name, heartbeat_name, status_name
from dbc.protocol import load_protocol
from host.can_io import BusError, BusSpec, TxRx, open_bus
from host.supervision import NodeSupervisor, SupervisionConfig, node_fault_report

PROTO = load_protocol()
_channels = itertools.count()


class ScriptedNodes:
    """24 nodes' status/heartbeat frames, each node with its own senders (its own alive counters)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.status = {nn: PROTO.sender(status_name(nn)) for nn in range(1, 25)}
        self.heartbeat = {nn: PROTO.sender(heartbeat_name(nn)) for nn in range(1, 25)}

    def cycle(
        self, silent: set[int] = frozenset(), state: int = NodeState.OPERATIONAL, kpa: float = 120.0
    ) -> None:
        for nn in range(1, 25):
            if nn in silent:
                continue
            self.bus.send(
                self.status[nn].encode({"pressure": kpa, "valve_cmd": 0.0, "state": int(state), "fault": 0})
            )


@pytest.fixture
def buses():
    ch = f"sup-{next(_channels)}"
    host_bus = can.Bus(interface="virtual", channel=ch)
    node_bus = can.Bus(interface="virtual", channel=ch)
    yield host_bus, node_bus
    host_bus.shutdown()
    node_bus.shutdown()


def make(host_bus, policy: str = "go-safe", nodes=tuple(range(1, 25))):
    sup = NodeSupervisor(SupervisionConfig(nodes=tuple(nodes), policy=policy))
    return sup, TxRx(host_bus, PROTO, sup, clock=time.monotonic)  # a test without an event loop


def test_silent_node_is_lost_after_exactly_three_cycles(buses) -> None:
    host_bus, node_bus = buses
    sup, io = make(host_bus)
    nodes = ScriptedNodes(node_bus)
    for k in range(5):
        nodes.cycle()
        io.poll()
        assert not sup.end_cycle(k * 0.0067).safe_stop
    assert sup.pressure_pa[0] == pytest.approx(120e3)
    verdicts = []
    for k in range(5, 9):
        nodes.cycle(silent={7})
        io.poll()
        verdicts.append(sup.end_cycle(k * 0.0067))
    # silent in cycles 5, 6, 7: lost when cycle 7 closes, not earlier
    assert [v.safe_stop for v in verdicts] == [False, False, True, True]
    assert sup.lost.tolist() == [n == 7 for n in range(1, 25)]
    assert verdicts[2].reason == EstopReason.COMM_LOSS
    assert "VALVE_07" in verdicts[2].cause
    assert [e.kind for e in sup.take_events() if e.node == 7] == ["state", "lost"]


def test_hold_others_keeps_running_and_recovers(buses) -> None:
    host_bus, node_bus = buses
    sup, io = make(host_bus, policy="hold-others")
    nodes = ScriptedNodes(node_bus)
    for k in range(10):
        nodes.cycle(silent={3} if 2 <= k < 7 else set())
        io.poll()
        assert not sup.end_cycle(k * 0.0067).safe_stop
        if k == 6:
            assert sup.lost[2] and not sup.usable()[2] and sup.usable()[3]
    assert not sup.lost.any()
    kinds = [e.kind for e in sup.events if e.node == 3]
    assert kinds[-2:] == ["lost", "recovered"]


def test_unconfigured_node_is_ignored(buses) -> None:
    host_bus, node_bus = buses
    sup, io = make(host_bus, nodes=range(1, 13))
    nodes = ScriptedNodes(node_bus)
    for k in range(6):
        nodes.cycle(silent={20} if k >= 2 else set())
        io.poll()
        assert not sup.end_cycle(k * 0.0067).safe_stop


def test_node_in_safe_state_stops_under_go_safe(buses) -> None:
    host_bus, node_bus = buses
    sup, io = make(host_bus)
    nodes = ScriptedNodes(node_bus)
    nodes.cycle()
    io.poll()
    assert not sup.end_cycle(0.0).safe_stop
    node_bus.send(
        PROTO.sender(heartbeat_name(5), alive=1).encode({"state": int(NodeState.SAFE), "fault_flags": 1 << 3})
    )
    io.poll()
    v = sup.end_cycle(0.0067)
    assert v.safe_stop and v.reason == EstopReason.SUPERVISION and "VALVE_05" in v.cause


def test_e2e_errors_are_counted_per_node(buses) -> None:
    host_bus, node_bus = buses
    sup, io = make(host_bus)
    nodes = ScriptedNodes(node_bus)
    nodes.cycle()
    good = nodes.status[9].encode({"pressure": 50.0, "valve_cmd": 0.0, "state": 2, "fault": 0})
    corrupted = bytearray(good.data)
    corrupted[2] ^= 0x10  # a flipped bit on the wire: CRC fails
    node_bus.send(can.Message(arbitration_id=good.arbitration_id, data=corrupted, is_extended_id=False))
    io.poll()
    sup.end_cycle(0.0)
    assert sup.e2e_errors[8] == 1
    assert sup.pressure_pa[8] == pytest.approx(120e3)  # the corrupted frame was not believed
    node_bus.send(good)  # the intact frame is fresh
    node_bus.send(good)  # a replay of it is a counter repeat
    io.poll()
    assert sup.pressure_pa[8] == pytest.approx(50e3)
    assert sup.counter_errors[8] == 1
    assert sup.e2e_errors.sum() == 1 and sup.counter_errors.sum() == 1


def test_host_frames_are_encoded_through_the_dbc(buses) -> None:
    host_bus, node_bus = buses
    _sup, io = make(host_bus)
    io.send_cycle([100.0] * 24, cycle=7, host_time_us=1234)
    rx = PROTO.receiver()
    got = [rx.receive(node_bus.recv(timeout=1.0)) for _ in range(6)]
    assert [f.name for f in got] == [f"HOST_TARGETS_{k}" for k in range(1, 6)] + ["HOST_SYNC"]
    assert got[0].signals["target_a"] == pytest.approx(100.0)
    assert got[-1].signals["cycle"] == 7
    assert rx.rejected_total == 0


def test_listen_only_sends_nothing(buses) -> None:
    host_bus, node_bus = buses
    sup = NodeSupervisor(SupervisionConfig())
    io = TxRx(host_bus, PROTO, sup, listen_only=True, clock=time.monotonic)
    io.send_cycle([100.0] * 24, 1, 1)
    io.nmt(1, 0)
    assert node_bus.recv(timeout=0.05) is None
    assert io.frames_tx == 0


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("", "INTERFACE"),
        ("nosuchcan:can0", "unknown python-can interface 'nosuchcan'"),
    ],
)
def test_bad_bus_spec(spec: str, needle: str) -> None:
    with pytest.raises(BusError, match=needle):
        BusSpec.parse(spec)


def test_bus_that_cannot_open() -> None:
    with pytest.raises(BusError, match="cannot open the bus"):
        open_bus("socketcan:nosuchdev0")


def test_host_lateness_is_not_blamed_on_the_node() -> None:
    """Silence needs both 3 host cycles and 3 periods: bunched late cycles (no time to answer) and
    skipped cycles (no SYNC sent) alone do not make a node lost."""
    period = 1.0 / 150.0
    sup = NodeSupervisor(SupervisionConfig(policy="go-safe"), period_s=period)
    for nn in range(1, 25):
        sup.on_status(nn, 100e3, 0.0, int(NodeState.OPERATIONAL), False)
    assert not sup.end_cycle(0.0).safe_stop
    for _ in range(4):  # four cycles run back to back 1 ms apart (the host woke up late)
        assert not sup.end_cycle(0.001).safe_stop
    assert not sup.lost.any()
    sup2 = NodeSupervisor(SupervisionConfig(policy="go-safe"), period_s=period)
    for nn in range(1, 25):
        sup2.on_status(nn, 100e3, 0.0, int(NodeState.OPERATIONAL), False)
    sup2.end_cycle(0.0)
    assert not sup2.end_cycle(10 * period).safe_stop  # one cycle after a long stall of the host
    v = None
    for k in range(2, 4):
        v = sup2.end_cycle((10 + k) * period)
    assert v is not None and v.safe_stop and sup2.lost.all()  # three real silent cycles: lost


def _heard_by_all(cfg: SupervisionConfig) -> NodeSupervisor:
    sup = NodeSupervisor(cfg, period_s=1.0 / 150.0)
    for nn in range(1, 25):
        sup.on_status(nn, 100e3, 0.0, int(NodeState.OPERATIONAL), False)
    sup.end_cycle(0.0)
    return sup


def _silent_cycles(sup: NodeSupervisor, heard: range, n: int = 3, latch: bool = False):
    v = None
    for k in range(1, n + 1):
        for nn in heard:
            sup.on_status(nn, 100e3, 0.0, int(NodeState.OPERATIONAL), False)
        v = sup.end_cycle(k / 150.0, latch=latch)
    return v


@pytest.mark.parametrize("policy", ["go-safe", "hold-others"])
def test_most_nodes_lost_together_is_a_bus_fault(policy: str) -> None:
    """13 of 24 silent at once: the bus failed, not a node -- a stop under either policy, named as such
    (the host then e-stops at once instead of a balanced stop)."""
    sup = _heard_by_all(SupervisionConfig(policy=policy))
    v = _silent_cycles(sup, range(14, 25))  # nodes 1..13 silent
    assert sup.bus_fault() and v.safe_stop and v.reason == EstopReason.COMM_LOSS
    assert v.cause.startswith("bus fault: 13 of 24")


def test_half_the_nodes_lost_is_not_yet_a_bus_fault() -> None:
    sup = _heard_by_all(SupervisionConfig(policy="hold-others"))
    v = _silent_cycles(sup, range(13, 25))  # 12 of 24: not more than half
    assert sup.lost.sum() == 12 and not sup.bus_fault() and not v.safe_stop


def test_one_of_two_configured_nodes_lost_is_a_node_fault() -> None:
    """A one-pair bring-up losing one node: the pair's balanced stop applies, not the bus-fault e-stop."""
    sup = _heard_by_all(SupervisionConfig(nodes=(1, 2), policy="go-safe"))
    v = _silent_cycles(sup, range(2, 25))
    assert sup.lost[0] and not sup.bus_fault() and v.safe_stop and "VALVE_01" in v.cause


def test_latched_lost_node_does_not_recover() -> None:
    sup = _heard_by_all(SupervisionConfig(policy="go-safe"))
    _silent_cycles(sup, range(2, 25))
    assert sup.lost[0]
    _silent_cycles(sup, range(1, 25), n=2, latch=True)  # node 1 talks again during a stop
    assert sup.lost[0]
    _silent_cycles(sup, range(1, 25), n=1)
    assert not sup.lost[0]


def test_emcy_and_fault_flags_are_named_counted_and_their_clearing_logged(buses) -> None:
    """An EMCY reads by its value-table name, a heartbeat's flags by bit name; a flag that comes down is
    an event too; the report counts per node and kind and says the run was degraded."""
    host_bus, node_bus = buses
    sup, io = make(host_bus)
    nodes = ScriptedNodes(node_bus)
    emcy = {nn: PROTO.sender(emcy_name(nn)) for nn in (3, 4)}
    nodes.cycle()
    hold = int(FaultFlag.WATCHDOG_HOLD)
    for nn in (3, 4):
        node_bus.send(emcy[nn].encode({"error_code": int(EmcyErrorCode.WATCHDOG_HOLD), "fault_flags": hold}))
    node_bus.send(nodes.heartbeat[3].encode({"state": 2, "fault_flags": hold}))  # still held: no news
    io.poll()
    sup.end_cycle(0.0)
    node_bus.send(nodes.heartbeat[3].encode({"state": 2, "fault_flags": 0}))  # node 3's hold ended
    node_bus.send(nodes.heartbeat[4].encode({"state": 2, "fault_flags": hold | int(FaultFlag.SUPPLY_LOW)}))
    io.poll()
    sup.end_cycle(0.0067)
    lines = [(e.node, e.kind, e.detail) for e in sup.take_events() if e.kind != "state"]
    assert lines == [
        (3, "emcy", "WATCHDOG_HOLD (flags now: WATCHDOG_HOLD)"),
        (4, "emcy", "WATCHDOG_HOLD (flags now: WATCHDOG_HOLD)"),
        (3, "cleared", "fault cleared: WATCHDOG_HOLD"),
        (4, "fault", "set: SUPPLY_LOW"),
    ]
    r = node_fault_report(sup)
    assert r["emcy_by_node"] == {"03": {"WATCHDOG_HOLD": 1}, "04": {"WATCHDOG_HOLD": 1}}
    assert r["faults_by_kind"] == {"SUPPLY_LOW": 1, "WATCHDOG_HOLD": 2}
    assert r["emcy_total"] == 2 and r["faults_total"] == 3 and r["lost_total"] == 0
    assert r["degraded"] == ["SUPPLY_LOW on VALVE_04", "WATCHDOG_HOLD on 2 nodes (VALVE_03, VALVE_04)"]
    assert sup.table()[3]["faults"] == ["WATCHDOG_HOLD", "SUPPLY_LOW"]


def test_a_clean_run_reports_no_node_fault_and_a_lost_node_is_named(buses) -> None:
    host_bus, node_bus = buses
    sup, io = make(host_bus)
    nodes = ScriptedNodes(node_bus)
    reports = []
    for k in range(6):  # node 11 falls silent from cycle 3 on
        nodes.cycle(silent={11} if k >= 3 else frozenset())
        io.poll()
        sup.end_cycle(k / 150)
        reports.append(node_fault_report(sup))
    assert reports[2]["degraded"] == [] and reports[4]["degraded"] == []
    assert reports[5]["degraded"] == ["lost VALVE_11"] and reports[5]["lost_total"] == 1


def test_rejections_of_random_ids_keep_bounded_counts(buses) -> None:
    """A device babbling random IDs (extended, error frames, 11-bit IDs the DBC lacks) is counted under a
    bounded set of names, so neither the receiver's counts nor the host's bookkeeping grow with the
    number of distinct IDs (the receive path once walked them all on every frame: tests/fuzz); a CRC
    failure among them is still booked to its node."""
    import numpy as np

    host_bus, node_bus = buses
    sup, io = make(host_bus)
    rng = np.random.default_rng(5)
    for k in range(3000):
        kind = k % 3
        if kind == 0:
            msg = can.Message(arbitration_id=int(rng.integers(0, 1 << 29)), is_extended_id=True, data=b"\0")
        elif kind == 1:
            msg = can.Message(arbitration_id=int(rng.integers(0, 1 << 29)), is_error_frame=True)
        else:
            msg = can.Message(arbitration_id=int(rng.integers(0x200, 0x700)), is_extended_id=False, data=b"")
        node_bus.send(msg)
    good = PROTO.sender(status_name(6)).encode({"pressure": 50.0, "valve_cmd": 0.0, "state": 2, "fault": 0})
    bad = bytearray(good.data)
    bad[2] ^= 0x10
    node_bus.send(can.Message(arbitration_id=good.arbitration_id, data=bad, is_extended_id=False))
    assert io.poll() == 3001
    rejected = io.rx.rejected
    assert sum(rejected.values()) == 3001
    names = {name for name, _reason in rejected}
    assert {"extended_id", "error_frame"} <= names and len(names) <= 0x700 - 0x200 + 3
    assert sup.e2e_errors[5] == 1 and sup.e2e_errors.sum() == 1
