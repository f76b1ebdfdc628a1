"""What ``umarm monitor`` knows about the bus, and the text table it prints.

Pure state and formatting: :class:`MonitorState` is fed every received frame together with the time it
arrived (the caller's clock, seconds), :meth:`MonitorState.snapshot` turns that into rows for a given
time, :func:`format_table` into text. No bus and no clock here, so tests drive it with frames encoded
through ``dbc.protocol`` at times they choose, and ``tools/cmd_monitor.py`` only reads the bus and
writes the screen.

Why the monitor keeps its own books instead of reading the host's :class:`host.supervision.NodeSupervisor`:
the supervisor counts liveness in *host cycles* and by *status frames*, which is right for the controller
(it sends SYNC, nodes answer with status) but wrong for a listener. Without a host on the bus the nodes
answer nothing and send heartbeats only, so every node the supervisor had heard looked LOST (stale
pressures of vented nodes shown as current), while a node never heard with a status frame could never
be lost even when the whole bench had died. The monitor therefore times every frame of every node, tells
"only heartbeats, as expected" apart from "nothing at all", and watches for the host's SYNC itself. The
frame checks are the host's own (``dbc.receiver`` through ``Protocol.receiver``), so an error counted
here is one the host would count.

Thresholds are a number of periods of the messages concerned, periods read from the DBC
(``GenMsgCycleTime``) and the number being the default of the host's ``lost_after_cycles``: the
monitor calls a status old, a node stale or the host gone after as many missed periods as the host
waits before it calls a node lost.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

import can

from dbc.names import (
    ESTOP,
    N_NODES,
    N_TARGET_FRAMES,
    NMT,
    SYNC,
    EstopReason,
    FaultFlag,
    NmtCommand,
    NodeState,
    emcy_name,
    fault_names,
    heartbeat_name,
    status_name,
    targets_name,
)
from dbc.protocol import Protocol
from dbc.receiver import REASONS
from host.supervision import SupervisionConfig, state_name

# Liveness of a node (the "live" column), most to least healthy.
OK = "OK"
QUIET = "QUIET"
NO_STATUS = "NO-STATUS"
STALE = "STALE"
NEVER = "-"

COUNTER_REASONS = frozenset({"counter_repeat", "counter_skip"})


@dataclass(frozen=True)
class Thresholds:
    """How old a frame may be before the monitor calls it old (seconds)."""

    status_s: float  # a status frame older than this: its pressure is shown as stale
    node_s: float  # no frame at all from a node for longer: STALE (the node is lost)
    host_s: float  # no HOST_SYNC for longer: "no host"
    periods: int  # the number of periods each threshold stands for

    @classmethod
    def from_protocol(cls, proto: Protocol, periods: int | None = None) -> Thresholds:
        """``periods`` missed periods of each message, periods from the DBC (default: the host's
        default ``lost_after_cycles``). The longest of the 24 nodes' periods counts, so a DBC giving
        one node a slower heartbeat never shows that node STALE while it keeps its own period."""
        n = SupervisionConfig().lost_after_cycles if periods is None else int(periods)
        if n < 1:
            raise ValueError(f"periods must be >= 1, got {n}")
        nodes = range(1, N_NODES + 1)
        return cls(
            status_s=n * max(_period(proto, status_name(nn)) for nn in nodes),
            node_s=n * max(_period(proto, heartbeat_name(nn)) for nn in nodes),
            host_s=n * _period(proto, SYNC),
            periods=n,
        )


def _period(proto: Protocol, name: str) -> float:
    p = proto.period_s(name)
    if p is None:
        raise ValueError(f"{proto.path}: {name} has no GenMsgCycleTime; the monitor needs its period")
    return p


@dataclass
class _Node:
    """One node's books. Counters marked *since restart* start afresh when the node restarts."""

    nn: int
    state: int = -1  # -1: never heard
    fault_flags: int = 0
    pressure_kpa: float | None = None
    last_frame_t: float | None = None  # last accepted frame of any kind
    last_status_t: float | None = None
    status: int = 0  # since restart
    heartbeats: int = 0  # since restart
    crc: int = 0  # since restart
    counter: int = 0  # since restart
    emcy: int = 0  # since restart
    restarts: int = 0  # boot-ups and returns seen, never reset
    # rate window: counts at, and time of, the last snapshot (or the restart)
    rate_t: float = 0.0
    rate_status: int = 0
    rate_heartbeats: int = 0


@dataclass(frozen=True)
class NodeRow:
    """One line of the table, as of the snapshot's time."""

    nn: int
    state: int  # -1: never heard
    live: str  # OK | QUIET | NO-STATUS | STALE | "-"
    age_s: float | None  # since the node's last accepted frame of any kind; None: never heard
    pressure_kpa: float | None
    pressure_stale: bool  # the pressure comes from a status frame older than Thresholds.status_s
    status_per_s: float
    heartbeats_per_s: float
    crc: int
    counter: int
    emcy: int
    restarts: int
    fault_flags: int


@dataclass(frozen=True)
class HostView:
    """What the monitor saw of the host: its last SYNC and its last command (NMT or ESTOP)."""

    present: bool
    cycle: int | None  # of the last SYNC seen
    sync_age_s: float | None
    command: str | None  # e.g. "NMT ENTER_SAFE all", "ESTOP COMM_LOSS"
    command_age_s: float | None


@dataclass(frozen=True)
class Snapshot:
    t: float
    frames: int
    host: HostView
    rows: list[NodeRow]
    rejected: dict[str, int]  # by reason, since the monitor started
    rejected_new: dict[str, int]  # by reason, since the previous snapshot
    thresholds: Thresholds


class MonitorState:
    """Every frame of the bus, checked like the host checks it, booked per node and for the host.

    A node *restarts* (its crc/counter/emcy counts and rate window start afresh, ``restarts`` + 1) when

    - an accepted frame reports state BOOT, entered from another state (the boot-up heartbeat);
    - its first accepted frame after it was STALE (a power cycle or a restarted bench whose boot-up
      heartbeat the monitor did not get, e.g. a ``unix:`` bus finds a new peer only after it started);
    - it reports PRE_OPERATIONAL after SAFE or FAULT, which only a reboot does (docs/node_emulator.md).

    On a restart the receiver's alive-counter references of that node's other messages are dropped
    (``Receiver.forget``), and before a STALE node's first frame all of them are: the counters restarted
    at 0 with the node, and one skipped counter per message per restart is not an E2E error. Counting
    it kept ``counter_skip 24`` on screen for good after every bench restart. The same holds for the
    host's messages after the host was gone.
    """

    def __init__(self, proto: Protocol, t0: float, thresholds: Thresholds | None = None) -> None:
        self.proto = proto
        self.th = thresholds or Thresholds.from_protocol(proto)
        self.rx = proto.receiver()
        self.frames = 0
        self.nodes = [_Node(nn, rate_t=t0) for nn in range(1, N_NODES + 1)]
        self._node_of_id: dict[int, int] = {}
        self._names_of_node: dict[int, tuple[str, ...]] = {}
        for nn in range(1, N_NODES + 1):
            names = (status_name(nn), heartbeat_name(nn), emcy_name(nn))
            self._names_of_node[nn] = names
            for name in names:
                self._node_of_id[proto.message(name).frame_id] = nn
        self._node_of_name = {name: nn for nn, names in self._names_of_node.items() for name in names}
        self._host_names = (ESTOP, NMT, SYNC, *(targets_name(k) for k in range(1, N_TARGET_FRAMES + 1)))
        self._host_ids = frozenset(proto.message(n).frame_id for n in self._host_names)
        self._last_host_t: float | None = None
        self._sync_t: float | None = None
        self._sync_cycle: int | None = None
        self._command: tuple[str, float] | None = None
        self._rejected_at_snapshot = dict.fromkeys(REASONS, 0)

    # -- feeding -----------------------------------------------------------------------------------
    def on_message(self, msg: can.Message, t: float) -> None:
        """One received frame at time ``t`` (seconds on the caller's clock)."""
        self.frames += 1
        fid = msg.arbitration_id
        nn = None if msg.is_extended_id else self._node_of_id.get(fid)
        node = None if nn is None else self.nodes[nn - 1]
        was_stale = node is not None and self._stale(node, t)
        if node is not None and was_stale:
            for name in self._names_of_node[node.nn]:
                self.rx.forget(name)
        elif (not msg.is_extended_id and fid in self._host_ids and self._last_host_t is not None
              and t - self._last_host_t > self.th.host_s):
            for name in self._host_names:
                self.rx.forget(name)
        rejected_before = self.rx.rejected_total
        frame = self.rx.receive(msg)
        if self.rx.rejected_total != rejected_before:
            self._attribute_rejections()
        if frame is None:
            return
        s = frame.signals
        if node is None:
            self._on_host_frame(frame.kind, s, t)
            return
        state = int(s["state"]) if "state" in s else node.state  # EMCY carries no state
        if was_stale or _rebooted(node.state, state):
            self._restart(node, t, keep=frame.name)
        node.last_frame_t = t
        node.state = state
        if frame.kind == "NODE_STATUS":
            node.status += 1
            node.last_status_t = t
            node.pressure_kpa = float(s["pressure"])
        elif frame.kind == "NODE_HEARTBEAT":
            node.heartbeats += 1
            node.fault_flags = int(s["fault_flags"])
        elif frame.kind == "NODE_EMCY":
            node.emcy += 1
            node.fault_flags = int(s["fault_flags"])

    def _on_host_frame(self, kind: str, s: dict[str, float | int], t: float) -> None:
        self._last_host_t = t
        if kind == "HOST_SYNC":
            self._sync_t, self._sync_cycle = t, int(s["cycle"])
        elif kind == "HOST_NMT":
            target = int(s["node_id"])
            self._command = (f"NMT {_enum_name(NmtCommand, s['command'])} "
                             + ("all" if target == 0 else f"VALVE_{target:02d}"), t)
        elif kind == "HOST_ESTOP":
            self._command = (f"ESTOP {_enum_name(EstopReason, s['reason'])}", t)

    def _restart(self, node: _Node, t: float, keep: str) -> None:
        """The node restarted at ``t``: counters afresh, stale counter references dropped."""
        if node.last_frame_t is not None:  # the first frame ever heard is a start, not a restart
            node.restarts += 1
        node.status = node.heartbeats = node.crc = node.counter = node.emcy = 0
        node.pressure_kpa = node.last_status_t = None  # the old power-on's: the chamber may have vented
        node.rate_t, node.rate_status, node.rate_heartbeats = t, 0, 0
        for name in self._names_of_node[node.nn]:
            if name != keep:
                self.rx.forget(name)

    def _attribute_rejections(self) -> None:
        """The frame's rejection (one frame in, at most one: ``Receiver.last_rejection``), booked to the
        node that sent it -- in constant time, however many distinct IDs were rejected before."""
        key = self.rx.last_rejection
        if key is None:
            return
        name, reason = key
        nn = self._node_of_name.get(name)
        if nn is None:
            return
        node = self.nodes[nn - 1]
        if reason == "crc":
            node.crc += 1
        elif reason in COUNTER_REASONS:
            node.counter += 1

    def _stale(self, node: _Node, t: float) -> bool:
        return node.last_frame_t is not None and t - node.last_frame_t > self.th.node_s

    # -- reading -----------------------------------------------------------------------------------
    def host(self, t: float) -> HostView:
        sync_age = None if self._sync_t is None else max(t - self._sync_t, 0.0)
        cmd, cmd_t = self._command if self._command is not None else (None, None)
        return HostView(
            present=sync_age is not None and sync_age <= self.th.host_s,
            cycle=self._sync_cycle,
            sync_age_s=sync_age,
            command=cmd,
            command_age_s=None if cmd_t is None else max(t - cmd_t, 0.0),
        )

    def liveness(self, node: _Node, t: float, host_present: bool) -> str:
        """OK: status frames arriving. QUIET: heartbeats only, which is what a node does without a host
        (nodes answer SYNC) or outside OPERATIONAL. NO-STATUS: heartbeats only although a host SYNCs an
        OPERATIONAL node: alive, but the host counts it lost. STALE: nothing at all. "-": never heard."""
        if node.last_frame_t is None:
            return NEVER
        if self._stale(node, t):
            return STALE
        if node.last_status_t is not None and t - node.last_status_t <= self.th.status_s:
            return OK
        if host_present and node.state == NodeState.OPERATIONAL:
            return NO_STATUS
        return QUIET

    def snapshot(self, t: float) -> Snapshot:
        """The table as of ``t``. Rates are frames per second since the previous snapshot (or since the
        node's restart, when later), so this call starts the next rate window."""
        host = self.host(t)
        rows = []
        for node in self.nodes:
            dt = t - node.rate_t
            sr = (node.status - node.rate_status) / dt if dt > 0 else 0.0
            hr = (node.heartbeats - node.rate_heartbeats) / dt if dt > 0 else 0.0
            if dt > 0:
                node.rate_t, node.rate_status, node.rate_heartbeats = t, node.status, node.heartbeats
            status_old = node.last_status_t is None or t - node.last_status_t > self.th.status_s
            rows.append(NodeRow(
                nn=node.nn,
                state=node.state,
                live=self.liveness(node, t, host.present),
                age_s=None if node.last_frame_t is None else max(t - node.last_frame_t, 0.0),
                pressure_kpa=node.pressure_kpa,
                pressure_stale=status_old,
                status_per_s=sr,
                heartbeats_per_s=hr,
                crc=node.crc,
                counter=node.counter,
                emcy=node.emcy,
                restarts=node.restarts,
                fault_flags=node.fault_flags,
            ))
        rejected = self.rx.rejected_by_reason()
        new = {k: v - self._rejected_at_snapshot.get(k, 0) for k, v in rejected.items()}
        self._rejected_at_snapshot = rejected
        return Snapshot(t=t, frames=self.frames, host=host, rows=rows, rejected=rejected,
                        rejected_new=new, thresholds=self.th)


def _rebooted(old: int, new: int) -> bool:
    """Did the node pass through a reboot between reporting ``old`` and ``new``? BOOT is entered only
    at power-on or NMT RESET, and PRE_OPERATIONAL is never entered from SAFE or FAULT except through
    BOOT (docs/node_emulator.md, the state machine), so either proves one."""
    return (new == NodeState.BOOT and old != NodeState.BOOT) or (
        new == NodeState.PRE_OPERATIONAL and old in (NodeState.SAFE, NodeState.FAULT))


def _enum_name(enum: type[NmtCommand] | type[EstopReason], value: float | int) -> str:
    try:
        return enum(int(value)).name
    except ValueError:
        return str(int(value))


# -- text ------------------------------------------------------------------------------------------
STATE_W = 2 + max(len(s.name) for s in NodeState)  # room for "[PRE_OPERATIONAL]"
HEADER = (
    f"{'node':8s} {'state':{STATE_W}s} {'live':9s} {'age s':>7s} {'p kPa':>8s} {'st/s':>6s} {'hb/s':>5s} "
    f"{'crc':>5s} {'cnt':>5s} {'emcy':>4s} {'boots':>5s}  faults"
)


def _age(s: float | None) -> str:
    if s is None:
        return "-"
    return f"{s:.2f}" if s < 100 else f"{s:.0f}"


def host_line(h: HostView) -> str:
    """"host: SYNC cycle N, age X ms" while SYNC arrives, else "no host" and what was last seen."""
    if h.present:
        line = f"host: SYNC cycle {h.cycle}, age {1e3 * (h.sync_age_s or 0.0):.0f} ms"
    elif h.cycle is None:
        line = "no host (no SYNC seen)"
    else:
        line = f"no host (last SYNC cycle {h.cycle}, {_age(h.sync_age_s)} s ago)"
    if h.command is not None:
        line += f"; last command {h.command}, {_age(h.command_age_s)} s ago"
    return line


def legend(th: Thresholds, width: int = len(HEADER)) -> list[str]:
    """The lines under the table: what the states, the live values and the columns mean, wrapped to the
    table's width (an operator reads it on the bench laptop's terminal, beside the rows it explains)."""
    states = " ".join(s.name for s in NodeState)
    entries = [
        f"live: {OK} status frames arriving | {NEVER} never heard | {QUIET} heartbeats only: expected "
        f"without a host (nodes answer SYNC) or outside OPERATIONAL, not a loss | {NO_STATUS} heartbeats "
        f"only although a host SYNCs this OPERATIONAL node | {STALE} no frame for > {th.node_s:.2f} s "
        f"({th.periods} heartbeat periods): lost",
        f"state: {states} (latest frame); [STATE] last known of a STALE node",
        f"age: s since the node's last valid frame | p kPa: - none since the node's restart, [p] from a "
        f"status frame older than {1e3 * th.status_s:.0f} ms",
        "st/s hb/s: status, heartbeat frames per s | crc cnt emcy: CRC errors, alive-counter errors, "
        "EMCY frames since the node's last restart | boots: restarts seen (BOOT, back after STALE, "
        "SAFE/FAULT -> PRE_OPERATIONAL)",
        "faults: the node's fault_flags by name (heartbeat or EMCY; - none): "
        + ", ".join(f.name for f in FaultFlag if f.name),
    ]
    return [ln for e in entries for ln in textwrap.wrap(e, width, subsequent_indent="      ")]


def format_table(snap: Snapshot, bus: str) -> str:
    """The whole screen: header lines, one row per node, legend."""
    rej = ", ".join(f"{k} {v} (+{snap.rejected_new.get(k, 0)})" for k, v in snap.rejected.items() if v)
    lines = [
        f"umarm monitor  bus {bus}  frames {snap.frames}",
        host_line(snap.host),
        "rejected frames (total, +new since last refresh): " + (rej or "none"),
        HEADER,
    ]
    for r in snap.rows:
        state = "-" if r.state < 0 else state_name(r.state)
        if r.live == STALE:
            state = f"[{state}]"
        if r.pressure_kpa is None:
            p = "-"
        else:
            p = f"[{r.pressure_kpa:.1f}]" if r.pressure_stale else f"{r.pressure_kpa:.1f}"
        lines.append(
            f"VALVE_{r.nn:02d} {state:{STATE_W}s} {r.live:9s} {_age(r.age_s):>7s} {p:>8s} "
            f"{r.status_per_s:6.1f} {r.heartbeats_per_s:5.1f} {r.crc:5d} {r.counter:5d} {r.emcy:4d} "
            f"{r.restarts:5d}  {','.join(fault_names(r.fault_flags)) or '-'}"
        )
    lines += legend(snap.thresholds)
    return "\n".join(lines)
