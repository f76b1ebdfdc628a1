"""``umarm monitor``'s state and table (host/monitor_view.py), driven with frames encoded through the DBC.

Every frame comes from ``dbc.protocol`` senders (alive counter and CRC by the protocol, nothing packed by
hand) and is handed to :class:`MonitorState` at a time the test chooses, so nothing depends on the
machine's speed. The scenarios are the ones issue 18 reported: a clean host stop (nodes SAFE, heartbeats
only), a bench that dies (nothing at all), a node or bench restart (counters must start afresh), and a bus
with and without a host.
"""

from __future__ import annotations

import itertools

import can
import pytest

from dbc.names import (
    N_NODES,
    NMT,
    SYNC,
    EmcyErrorCode,
    FaultFlag,
    NmtCommand,
    NodeState,
    emcy_name,
    heartbeat_name,
    status_name,
)
from dbc.protocol import load_protocol
from host.monitor_view import NEVER, NO_STATUS, OK, QUIET, STALE, MonitorState, Thresholds, format_table

PROTO = load_protocol()
TH = Thresholds.from_protocol(PROTO)
STATUS_P = PROTO.period_s(status_name(1))
HB_P = PROTO.period_s(heartbeat_name(1))
SYNC_P = PROTO.period_s(SYNC)
ALL = tuple(range(1, N_NODES + 1))


class Node:
    """One emulated node's transmit side: one Sender per message for its whole power-on life."""

    def __init__(self, nn: int, state: NodeState = NodeState.PRE_OPERATIONAL, kpa: float = 120.0) -> None:
        self.nn, self.state, self.kpa = nn, state, kpa
        self.power_on()

    def power_on(self) -> None:
        """Fresh RAM: every alive counter starts at 0 again."""
        self.status_tx = PROTO.sender(status_name(self.nn))
        self.hb_tx = PROTO.sender(heartbeat_name(self.nn))
        self.emcy_tx = PROTO.sender(emcy_name(self.nn))

    def status(self) -> can.Message:
        return self.status_tx.encode({"pressure": self.kpa, "valve_cmd": 0.0, "state": int(self.state),
                                      "fault": 0})

    def heartbeat(self, flags: int = 0) -> can.Message:
        return self.hb_tx.encode({"state": int(self.state), "fault_flags": flags})

    def emcy(self, code: EmcyErrorCode, flags: int) -> can.Message:
        return self.emcy_tx.encode({"error_code": int(code), "fault_flags": flags})


class Host:
    def __init__(self) -> None:
        self.sync_tx, self.nmt_tx, self.cycle = PROTO.sender(SYNC), PROTO.sender(NMT), 0

    def sync(self, t: float) -> can.Message:
        self.cycle += 1
        return self.sync_tx.encode({"cycle": self.cycle, "host_time_us": int(t * 1e6)})

    def nmt(self, command: NmtCommand) -> can.Message:
        return self.nmt_tx.encode({"command": int(command), "node_id": 0})


def run(mon: MonitorState, nodes: dict[int, Node], t0: float, t1: float, host: Host | None = None) -> float:
    """The bus from ``t0`` to ``t1``: heartbeats every heartbeat period; with a host, SYNC every cycle,
    answered by every node's status. Returns the time of the last frame."""
    last = t0
    next_hb = t0
    for k in itertools.count():
        t = t0 + k * SYNC_P
        if t >= t1:
            return last
        if host is not None:
            mon.on_message(host.sync(t), t)
            for node in nodes.values():
                mon.on_message(node.status(), t)
            last = t
        if t >= next_hb:
            for node in nodes.values():
                mon.on_message(node.heartbeat(), t)
            next_hb += HB_P
            last = t
    raise AssertionError("unreachable")


def row(mon: MonitorState, t: float, nn: int):
    return mon.snapshot(t).rows[nn - 1]


def line(table: str, nn: int) -> str:
    return next(ln for ln in table.splitlines() if ln.startswith(f"VALVE_{nn:02d} "))


def test_thresholds_are_periods_from_the_dbc() -> None:
    n = TH.periods
    assert (TH.status_s, TH.node_s, TH.host_s) == pytest.approx((n * STATUS_P, n * HB_P, n * SYNC_P))
    assert TH.node_s > TH.status_s  # heartbeats are the slow message: staleness waits for them


def test_a_node_that_stops_sending_goes_stale_with_growing_age() -> None:
    """The bench dies: nodes PRE_OPERATIONAL with heartbeats only, then nothing. Before the fix the rows
    stayed PRE_OPERATIONAL and were never marked lost."""
    mon = MonitorState(PROTO, 0.0)
    nodes = {nn: Node(nn) for nn in ALL}
    last = run(mon, nodes, 0.0, 1.0)
    assert {r.live for r in mon.snapshot(last + 0.5 * TH.node_s).rows} == {QUIET}
    early = mon.snapshot(last + TH.node_s * 1.01)
    late = mon.snapshot(last + TH.node_s * 10)
    assert {r.live for r in early.rows} == {STALE} and {r.live for r in late.rows} == {STALE}
    for a, b in zip(early.rows, late.rows, strict=True):
        assert a.age_s == pytest.approx(TH.node_s * 1.01) and b.age_s == pytest.approx(TH.node_s * 10)
        assert b.heartbeats_per_s == 0.0
    text = format_table(late, "virtual:test")
    assert f"[{NodeState.PRE_OPERATIONAL.name}]" in line(text, 24) and STALE in line(text, 24)


def test_one_silent_node_among_live_ones_is_the_only_stale_row() -> None:
    mon = MonitorState(PROTO, 0.0)
    host = Host()
    nodes = {nn: Node(nn, NodeState.OPERATIONAL) for nn in ALL}
    run(mon, nodes, 0.0, 1.0, host)
    assert {r.live for r in mon.snapshot(1.0).rows} == {OK}
    del nodes[7]  # cable pulled
    run(mon, nodes, 1.0, 1.0 + 2 * TH.node_s, host)
    snap = mon.snapshot(1.0 + 2 * TH.node_s)
    assert snap.rows[6].live == STALE and snap.rows[6].age_s > TH.node_s
    assert snap.rows[6].pressure_stale and snap.rows[6].pressure_kpa == pytest.approx(120.0)
    assert {r.live for r in snap.rows if r.nn != 7} == {OK}
    assert "[120.0]" in line(format_table(snap, "x"), 7)


def test_safe_nodes_sending_heartbeats_only_after_a_host_stop_are_quiet_not_lost() -> None:
    """A clean host stop: ENTER_SAFE, nodes vent and fall back to heartbeats (no SYNC, no status). Before
    the fix every row read SAFE ... LOST with the pre-stop pressures as if current."""
    mon = MonitorState(PROTO, 0.0)
    host = Host()
    nodes = {nn: Node(nn, NodeState.OPERATIONAL, kpa=250.0) for nn in ALL}
    run(mon, nodes, 0.0, 1.0, host)
    mon.on_message(host.nmt(NmtCommand.ENTER_SAFE), 1.0)
    for node in nodes.values():
        node.state = NodeState.SAFE
    run(mon, nodes, 1.0, 1.0 + SYNC_P, host)  # the last cycle, answered in SAFE
    last_sync = host.cycle
    mon.snapshot(1.0 + SYNC_P)  # a table at the stop: the next one's rates are over the quiet time only
    run(mon, nodes, 1.0 + SYNC_P, 6.0)  # host gone: heartbeats only, for many heartbeat periods
    snap = mon.snapshot(6.0)
    assert not snap.host.present and snap.host.cycle == last_sync
    for r in snap.rows:
        assert r.live == QUIET and r.state == NodeState.SAFE
        assert r.age_s is not None and r.age_s <= HB_P + SYNC_P
        assert r.pressure_stale  # 250 kPa was before the vent: not shown as current
        assert r.heartbeats_per_s > 0 and r.status_per_s == 0.0
    text = format_table(snap, "x")
    assert "[250.0]" in line(text, 1) and "QUIET" in line(text, 1) and "STALE" not in text.split("live:")[0]
    assert f"no host (last SYNC cycle {last_sync}," in text and "last command NMT ENTER_SAFE all" in text


def test_operational_node_without_status_under_a_host_is_flagged_not_quiet() -> None:
    mon = MonitorState(PROTO, 0.0)
    host = Host()
    nodes = {nn: Node(nn, NodeState.OPERATIONAL) for nn in (1, 2)}
    run(mon, nodes, 0.0, 0.5, host)
    mute = nodes[2]  # from now on it answers no SYNC, but still sends heartbeats
    t, next_hb = 0.5, 0.5
    while t < 1.0:
        mon.on_message(host.sync(t), t)
        mon.on_message(nodes[1].status(), t)
        if t >= next_hb:
            mon.on_message(nodes[1].heartbeat(), t)
            mon.on_message(mute.heartbeat(), t)
            next_hb += HB_P
        t += SYNC_P
    snap = mon.snapshot(t)
    assert snap.rows[0].live == OK and snap.rows[1].live == NO_STATUS and snap.rows[2].live == NEVER


def test_boot_up_heartbeat_resets_the_nodes_counters() -> None:
    """Errors before a reboot are the old power-on's: the boot-up heartbeat starts the node's counters
    afresh, and the rebooted node's first status frame (counter 0 again) is not a counter skip even when
    the boot-up heartbeat's own counter happened to follow on (old heartbeat counter at 15)."""
    mon = MonitorState(PROTO, 0.0)
    host = Host()
    node = Node(5, NodeState.OPERATIONAL)
    t = 0.0
    for _ in range(16):  # heartbeat counter ends at 15: the boot-up heartbeat's 0 looks like the next one
        mon.on_message(node.heartbeat(), t)
        mon.on_message(host.sync(t), t)
        mon.on_message(node.status(), t)
        t += SYNC_P
    for _ in range(3):  # three lost on the bus (beyond the DBC's MaxDeltaCounter): the next is a skip
        node.status()
    mon.on_message(node.status(), t)
    bad = node.status()
    corrupt = bytearray(bad.data)
    corrupt[2] ^= 0x10  # a bit flipped on the wire
    mon.on_message(can.Message(arbitration_id=bad.arbitration_id, is_extended_id=False, data=corrupt), t)
    flags = int(FaultFlag.SUPPLY_LOW)
    mon.on_message(node.emcy(EmcyErrorCode.SUPPLY_LOW, flags), t)
    before = row(mon, t, 5)
    assert (before.crc, before.counter, before.emcy, before.restarts) == (1, 1, 1, 0)
    assert before.fault_flags == flags
    assert line(format_table(mon.snapshot(t), "x"), 5).split()[-1] == "SUPPLY_LOW"  # named, not 0x20
    skips_before = mon.rx.rejected_by_reason()["counter_skip"]

    t += SYNC_P
    node.power_on()
    node.state = NodeState.BOOT
    mon.on_message(node.heartbeat(), t)  # the boot-up heartbeat, alive 0
    after = row(mon, t + SYNC_P, 5)
    assert (after.crc, after.counter, after.emcy, after.restarts) == (0, 0, 0, 1)
    assert after.state == NodeState.BOOT and after.fault_flags == 0
    node.state = NodeState.PRE_OPERATIONAL
    for _ in range(3):
        t += SYNC_P
        mon.on_message(host.sync(t), t)
        mon.on_message(node.status(), t)  # alive 0, 1, 2 of the new power-on
    again = row(mon, t, 5)
    assert (again.crc, again.counter, again.restarts) == (0, 0, 1) and again.live == OK
    assert mon.rx.rejected_by_reason()["counter_skip"] == skips_before


def test_a_restarted_bench_whose_boot_up_was_missed_rejoins_without_counter_errors() -> None:
    """A new bench process on a ``unix:`` bus: the monitor finds the new peer after its boot-up heartbeat
    went out. Its first heartbeat after the silence resets the counters instead of counting 24 skips."""
    mon = MonitorState(PROTO, 0.0)
    nodes = {nn: Node(nn) for nn in ALL}
    last = run(mon, nodes, 0.0, 0.35)  # four heartbeats each: the monitor's references are at 3
    t = last + 3.0  # the bench is down for 3 s
    assert {r.live for r in mon.snapshot(t).rows} == {STALE}
    for node in nodes.values():
        node.power_on()
        node.state = NodeState.BOOT
        node.heartbeat()  # the boot-up heartbeat (alive 0), never seen by the monitor
        node.state = NodeState.PRE_OPERATIONAL
    run(mon, nodes, t, t + 1.0)
    snap = mon.snapshot(t + 1.0)
    assert {r.live for r in snap.rows} == {QUIET}
    assert all((r.counter, r.crc, r.restarts) == (0, 0, 1) for r in snap.rows)
    assert snap.rejected["counter_skip"] == 0


def test_rates_start_again_at_a_restart() -> None:
    mon = MonitorState(PROTO, 0.0)
    host = Host()
    node = Node(9, NodeState.OPERATIONAL)
    run(mon, {9: node}, 0.0, 1.0, host)
    mon.snapshot(1.0)
    node.power_on()
    node.state = NodeState.BOOT
    mon.on_message(node.heartbeat(), 1.5)  # the first frame in 0.5 s, at the boot
    node.state = NodeState.PRE_OPERATIONAL
    run(mon, {9: node}, 1.5, 2.0, host)
    r = row(mon, 2.0, 9)
    # status frames since the boot over the time since the boot (not over the 1 s since the last table)
    assert r.status_per_s == pytest.approx(1 / SYNC_P, rel=0.05)


def test_no_host_without_sync_and_the_host_line_with_it() -> None:
    mon = MonitorState(PROTO, 0.0)
    nodes = {3: Node(3)}
    run(mon, nodes, 0.0, 0.5)
    text = format_table(mon.snapshot(0.5), "x")
    assert "no host (no SYNC seen)" in text
    host = Host()
    t_last = run(mon, nodes, 0.5, 1.0, host)  # when the last SYNC went out
    t = t_last + 0.5 * TH.host_s
    snap = mon.snapshot(t)
    assert snap.host.present
    assert f"host: SYNC cycle {host.cycle}, age {1e3 * (t - t_last):.0f} ms" in format_table(snap, "x")
    gone = mon.snapshot(t_last + 2 * TH.host_s)
    assert not gone.host.present
    assert f"no host (last SYNC cycle {host.cycle}," in format_table(gone, "x")


def test_table_has_header_rows_rejections_and_legend() -> None:
    mon = MonitorState(PROTO, 0.0)
    node = Node(2)
    mon.on_message(node.heartbeat(), 0.0)
    for _ in range(3):
        node.heartbeat()  # lost, three in a row: beyond the DBC's MaxDeltaCounter 3
    mon.on_message(node.heartbeat(), HB_P)  # counter skip
    text = format_table(mon.snapshot(HB_P), "unix:/tmp/b")
    lines = text.splitlines()
    assert lines[0].startswith("umarm monitor  bus unix:/tmp/b  frames 2")
    assert "counter_skip 1 (+1)" in lines[2]
    assert "counter_skip 1 (+0)" in format_table(mon.snapshot(2 * HB_P), "x")
    assert sum(ln.startswith("VALVE_") for ln in lines) == N_NODES
    assert line(text, 2).split()[1:3] == [NodeState.PRE_OPERATIONAL.name, QUIET]
    assert line(text, 1).split()[1:4] == ["-", NEVER, "-"]
    legend = text.split(f"VALVE_{N_NODES:02d}")[1]
    for word in (OK, QUIET, NO_STATUS, STALE, "age:", "crc cnt emcy", "boots", "faults:",
                 *(s.name for s in NodeState)):
        assert word in legend, word


def test_frames_over_a_python_can_virtual_bus() -> None:
    """The same books when the frames really travel through python-can (copies, timestamps of its own)."""
    channel = "test-monitor-view"
    tx = can.Bus(interface="virtual", channel=channel)
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        host, node = Host(), Node(11, NodeState.SAFE)
        sent = [(0.0, host.sync(0.0)), (0.0, node.status()), (0.0, node.heartbeat()),
                (HB_P, node.heartbeat()), (2 * HB_P, node.heartbeat())]
        mon = MonitorState(PROTO, 0.0)
        for t, msg in sent:
            tx.send(msg)
            got = rx.recv(timeout=1.0)
            assert got is not None
            mon.on_message(got, t)
        snap = mon.snapshot(2 * HB_P)
        r = snap.rows[10]
        assert (r.live, r.state, r.crc, r.counter) == (QUIET, NodeState.SAFE, 0, 0)
        assert not snap.host.present and snap.host.cycle == 1 and r.pressure_stale
        assert mon.snapshot(2 * HB_P + 2 * TH.node_s).rows[10].live == STALE
    finally:
        tx.shutdown()
        rx.shutdown()
