"""Node supervision: liveness, state, faults and E2E health of the 24 valve nodes, and what to do about it.

Pure bookkeeping (no bus): :mod:`host.can_io` feeds it decoded frames, the app asks it once per cycle
for a verdict. Keeping it bus-free lets the tests drive it with scripted cycles and lets ``umarm monitor``
and ``--listen-only`` reuse the same counters the controller acts on.

Liveness is counted in host cycles, not seconds: "silent for 3 cycles" means three consecutive host
cycles ended without a valid status frame from that node (the status period equals the cycle period).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbc.names import (
    CONTROL_RATE_HZ,
    N_NODES,
    EstopReason,
    FaultFlag,
    NodeState,
    describe_flags,
    emcy_code_name,
    fault_names,
)

POLICIES = ("hold-others", "go-safe")


@dataclass(frozen=True)
class SupervisionConfig:
    nodes: tuple[int, ...] = tuple(range(1, N_NODES + 1))  # node numbers (1..24) that must be present
    lost_after_cycles: int = 3
    policy: str = "go-safe"  # on a lost or faulted node
    startup_timeout_s: float = 5.0
    # A lost node's muscle is assumed to hold its last command for this long (its own watchdog's vent
    # time, node_emulator/node_params.toml watchdog.safe_after_s); its antagonist is held as long.
    node_vent_s: float = 0.5
    stop_ramp_s: float = 0.3  # balanced ramp of a pair from its last command to the safe pressure
    # More than this fraction of the configured nodes lost together is the bus failing (a babbling node,
    # a cut or unterminated cable), not a node: the host e-stops at once instead of a balanced stop,
    # because HOST_ESTOP (ID 0x000) is the one frame that still wins arbitration against a flood and
    # every node it cannot reach vents on its own watchdog at the same time, so the pairs stay balanced.
    bus_fault_fraction: float = 0.5
    # The bus refusing the host's frames (python-can's send raising: a full transmit queue, ENOBUFS, the
    # controller bus-off) in this many consecutive cycles stops the run. A single refused frame is a
    # lost frame, which the nodes' E2E checks absorb; 3 cycles (20 ms at 150 Hz) stays well inside the
    # nodes' 50 ms watchdog hold, so the stop still starts before any node acts on its own.
    tx_fail_after_cycles: int = 3
    # Fault flags that make a node "faulted" for the policy although the node itself stays OPERATIONAL.
    # SUPPLY_LOW: the node's fill valve has been saturated for 0.5 s short of its target (a supply drop,
    # a leak bigger than the valve): its muscle no longer follows its command, so its pair's joint is
    # out of control (measured: a 0.8 dm^3/(s bar) leak on one chamber left the tip 200 mm off).
    stop_on_flags: tuple[str, ...] = ("SUPPLY_LOW",)


@dataclass(frozen=True)
class Event:
    """Something the operator should see in the log (and the summary)."""

    t_s: float
    node: int | None
    kind: str  # lost | recovered | fault | cleared | state | e2e | emcy
    detail: str


@dataclass(frozen=True)
class Verdict:
    safe_stop: bool
    reason: EstopReason | None = None
    cause: str = ""


class NodeSupervisor:
    """Per-node counters as arrays indexed by node number - 1 (= muscle index)."""

    def __init__(self, config: SupervisionConfig, period_s: float = 1.0 / CONTROL_RATE_HZ,
                 max_crc_errors: int | None = None) -> None:
        """``max_crc_errors``: CRC failures from one node, cumulative, at which it counts as faulted: the
        DBC's ``E2EMaxCrcErrorsPerNode`` (None: from the packaged DBC), a protocol limit, not a host
        setting, so every receiver judges a node's frames by the same number."""
        self.cfg = config
        self.period_s = period_s
        if max_crc_errors is None:
            from dbc.protocol import load_protocol

            max_crc_errors = load_protocol().e2e_max_crc_errors_per_node
        self.max_crc_errors = int(max_crc_errors)
        n = N_NODES
        self.required = np.zeros(n, bool)
        self.required[np.asarray(config.nodes, int) - 1] = True
        self.cycle = 0
        self.last_status_cycle = np.full(n, -(10**9), np.int64)
        self.last_status_t = np.full(n, -np.inf)
        self.state = np.full(n, -1, np.int64)  # -1: never heard
        self.fault = np.zeros(n, bool)
        self.fault_flags = np.zeros(n, np.int64)
        self._stop_flags = 0
        for name in config.stop_on_flags:
            self._stop_flags |= int(FaultFlag[name])
        self.pressure_pa = np.full(n, np.nan)
        self.valve_cmd = np.zeros(n)
        self.status_frames = np.zeros(n, np.int64)
        self.heartbeats = np.zeros(n, np.int64)
        self.e2e_errors = np.zeros(n, np.int64)  # CRC failures
        self.counter_errors = np.zeros(n, np.int64)  # alive-counter gaps/repeats
        self.emcy_frames = np.zeros(n, np.int64)
        # frames a counter gap showed lost before an accepted one (E2E OK_SOME_LOST): a bad bus, counted,
        # not an error (the frame that arrived is good; silence is the liveness rule's business)
        self.frames_lost = np.zeros(n, np.int64)
        # (node, name) -> count: EMCYs by error code, and faults by flag (each time a flag is seen to
        # go up, from a heartbeat or an EMCY) -- what the result line and summary.json report
        self.emcy_counts: dict[tuple[int, str], int] = {}
        self.fault_counts: dict[tuple[int, str], int] = {}
        self.lost_events = np.zeros(n, np.int64)
        self.lost = np.zeros(n, bool)
        self.events: list[Event] = []
        self._t = 0.0
        self._new_events: list[Event] = []

    # -- feeding -----------------------------------------------------------------------------------
    def _event(self, node: int | None, kind: str, detail: str) -> None:
        ev = Event(self._t, node, kind, detail)
        self.events.append(ev)
        self._new_events.append(ev)

    def on_status(self, nn: int, pressure_pa: float, valve_cmd: float, state: int, fault: bool) -> None:
        k = nn - 1
        self.last_status_cycle[k] = self.cycle
        self.status_frames[k] += 1
        self.pressure_pa[k] = pressure_pa
        self.valve_cmd[k] = valve_cmd
        self._set_state(nn, state)
        if fault and not self.fault[k]:
            # Informational: the flag also covers target_clamped, watchdog_hold and e2e_errors; the
            # serious faults show as state FAULT or SAFE, which the verdict acts on. Which flag: the
            # status frame has one bit, the next heartbeat or EMCY names them.
            known = describe_flags(int(self.fault_flags[k]))
            self._event(nn, "fault", f"status frame reports a fault (flags last reported: {known})")
        self.fault[k] = bool(fault)

    def on_heartbeat(self, nn: int, state: int, fault_flags: int) -> None:
        k = nn - 1
        self.heartbeats[k] += 1
        self._set_flags(nn, fault_flags, announce_set=True)
        self._set_state(nn, state)

    def on_identity(self, nn: int, protocol: int, firmware_major: int, firmware_minor: int) -> None:
        """A node's answer to HOST_IDENTIFY (commissioning asks; the control loop never does): logged."""
        self._event(nn, "identity", f"protocol umarm-{protocol}, firmware {firmware_major}.{firmware_minor}")

    def on_emcy(self, nn: int, error_code: int, fault_flags: int) -> None:
        self.emcy_frames[nn - 1] += 1
        code = emcy_code_name(error_code)
        self.emcy_counts[(nn, code)] = self.emcy_counts.get((nn, code), 0) + 1
        self._event(nn, "emcy", f"{code} (flags now: {describe_flags(fault_flags)})")
        self._set_flags(nn, fault_flags, announce_set=False)  # the EMCY line above named them

    def _set_flags(self, nn: int, flags: int, announce_set: bool) -> None:
        """Count the flags that went up and log the ones that came down: a fault that clears is news
        too (a watchdog hold that ended, a supply back), and without the event it is invisible."""
        k = nn - 1
        old, new = int(self.fault_flags[k]), int(flags)
        if old == new:
            return
        self.fault_flags[k] = new
        raised, cleared = fault_names(new & ~old), fault_names(old & ~new)
        for name in raised:
            self.fault_counts[(nn, name)] = self.fault_counts.get((nn, name), 0) + 1
        if raised and announce_set:
            self._event(nn, "fault", f"set: {', '.join(raised)}")
        if cleared:
            self._event(nn, "cleared", f"fault cleared: {', '.join(cleared)}")

    def on_frames_lost(self, nn: int, n: int) -> None:
        """``n`` frames of node ``nn`` lost on the bus before the one just accepted (a counter gap)."""
        k = nn - 1
        before = int(self.frames_lost[k])
        self.frames_lost[k] += n
        if before == 0 or before // 100 != int(self.frames_lost[k]) // 100:  # the first, then every 100th
            self._event(nn, "e2e", f"{n} frame(s) lost before this one, accepted (OK_SOME_LOST; "
                                   f"{int(self.frames_lost[k])} lost so far)")

    def on_e2e_error(self, nn: int, kind: str) -> None:
        """kind: 'crc' (frame discarded) or 'counter' (alive counter skipped or repeated)."""
        k = nn - 1
        if kind == "crc":
            self.e2e_errors[k] += 1
        else:
            self.counter_errors[k] += 1
        if self.e2e_errors[k] + self.counter_errors[k] in (1, self.max_crc_errors):
            self._event(
                nn, "e2e", f"{kind} error (crc {self.e2e_errors[k]}, counter {self.counter_errors[k]})"
            )

    def _set_state(self, nn: int, state: int) -> None:
        k = nn - 1
        if state != self.state[k]:
            self._event(nn, "state", f"{state_name(self.state[k])} -> {state_name(state)}")
            self.state[k] = state

    # -- per cycle ---------------------------------------------------------------------------------
    def end_cycle(self, t_s: float, running: bool = True, latch: bool = False) -> Verdict:
        """Close one host cycle (``t_s``: a monotonic time in s): mark silent nodes lost, decide.

        ``latch``: a node once lost stays lost (no recovery), for a stop already under way: it is
        committed to the nodes it was decided on, and the summary names them.

        Silent = no status in the last ``lost_after_cycles`` host cycles AND for that many periods. Both,
        because either alone blames the node for the host: a late host runs cycles back to back (no
        time for the node to answer), a host that skipped cycles sent no SYNC (nothing to answer).
        """
        self._t = t_s
        self.last_status_t[self.last_status_cycle == self.cycle] = t_s
        n = self.cfg.lost_after_cycles
        # Only a node that was heard can fall silent; start-up waits for the others by state.
        silent = (
            ((self.cycle - self.last_status_cycle) >= n)
            & ((t_s - self.last_status_t) >= (n - 0.5) * self.period_s)
            & (self.status_frames > 0)
        )
        newly_lost = silent & ~self.lost & self.required
        recovered = ~silent & self.lost & (not latch)
        self.lost_events += newly_lost
        for k in np.flatnonzero(newly_lost):
            self._event(int(k) + 1, "lost", f"no status for {self.cfg.lost_after_cycles} cycles")
        for k in np.flatnonzero(recovered):
            self._event(int(k) + 1, "recovered", "status frames again")
        self.lost = (self.lost | newly_lost) & ~recovered
        self.cycle += 1
        if not running:
            return Verdict(False)
        bad = self.required & (
            self.lost
            | (self.state == NodeState.FAULT)
            | (self.state == NodeState.SAFE)
            | (self.e2e_errors >= self.max_crc_errors)
            | ((self.fault_flags & self._stop_flags) != 0)
        )
        if self.bus_fault():
            return Verdict(True, EstopReason.COMM_LOSS, self.bus_fault_cause())
        if bad.any() and self.cfg.policy == "go-safe":
            nodes = ", ".join(f"VALVE_{k + 1:02d}" for k in np.flatnonzero(bad))
            reason = EstopReason.COMM_LOSS if (self.lost & self.required).any() else EstopReason.SUPERVISION
            return Verdict(True, reason, f"policy go-safe: node(s) {nodes} lost, faulted or safe")
        if bad[self.required].all():
            return Verdict(True, EstopReason.COMM_LOSS, "every configured node is lost or faulted")
        return Verdict(False)

    def take_events(self) -> list[Event]:
        out, self._new_events = self._new_events, []
        return out

    # -- queries -----------------------------------------------------------------------------------
    def bus_fault(self) -> bool:
        """At least two and more than ``bus_fault_fraction`` of the configured nodes lost at the same time."""
        n_lost = int((self.lost & self.required).sum())
        return n_lost >= 2 and n_lost > self.cfg.bus_fault_fraction * int(self.required.sum())

    def bus_fault_cause(self) -> str:
        n_lost = int((self.lost & self.required).sum())
        return (f"bus fault: {n_lost} of {int(self.required.sum())} configured nodes lost at once "
                f"(more than {self.cfg.bus_fault_fraction:g} of them)")

    def operational(self) -> np.ndarray:
        return self.state == NodeState.OPERATIONAL

    def missing_required(self) -> list[int]:
        return [int(k) + 1 for k in np.flatnonzero(self.required & ~self.operational())]

    def usable(self) -> np.ndarray:
        """Nodes whose measured pressure the controller may trust this cycle."""
        return ~self.lost & ~np.isnan(self.pressure_pa)

    def table(self) -> list[dict[str, object]]:
        """One row per node, for the monitor and summary.json."""
        return [
            {
                "node": k + 1,
                "state": "-" if self.state[k] < 0 else state_name(self.state[k]),
                "pressure_kpa": None
                if np.isnan(self.pressure_pa[k])
                else round(float(self.pressure_pa[k]) / 1e3, 1),
                "status_frames": int(self.status_frames[k]),
                "heartbeats": int(self.heartbeats[k]),
                "crc_errors": int(self.e2e_errors[k]),
                "counter_errors": int(self.counter_errors[k]),
                "frames_lost": int(self.frames_lost[k]),
                "emcy": int(self.emcy_frames[k]),
                "fault_flags": int(self.fault_flags[k]),
                "faults": fault_names(int(self.fault_flags[k])),
                "lost": bool(self.lost[k]),
            }
            for k in range(N_NODES)
        ]


def node_fault_report(sup: NodeSupervisor) -> dict[str, object]:
    """EMCYs and faults per node and kind, losses, E2E errors: the run's node health for summary.json.

    ``degraded`` lists, in words, everything that went wrong with the nodes even when the task
    finished -- the result line prints it, so a run in which all 24 nodes held on their watchdogs
    does not pass for a clean one."""

    def by_node(counts: dict[tuple[int, str], int]) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for (nn, name), c in sorted(counts.items()):
            out.setdefault(f"{nn:02d}", {})[name] = c
        return out

    def by_kind(counts: dict[tuple[int, str], int]) -> dict[str, int]:
        out: dict[str, int] = {}
        for (_nn, name), c in counts.items():
            out[name] = out.get(name, 0) + c
        return dict(sorted(out.items()))

    def nodes_of(counts: dict[tuple[int, str], int], name: str) -> list[int]:
        return sorted({nn for (nn, n) in counts if n == name})

    emcy_kinds, fault_kinds = by_kind(sup.emcy_counts), by_kind(sup.fault_counts)
    degraded = [f"{name} on {_nodes_text(nodes_of(sup.fault_counts, name))}" for name in fault_kinds]
    degraded += [f"EMCY {name} from {_nodes_text(nodes_of(sup.emcy_counts, name))}"
                 for name in emcy_kinds if name not in fault_kinds]
    lost = [int(k) + 1 for k in np.flatnonzero(sup.lost_events)]
    if lost:
        degraded.append(f"lost {_nodes_text(lost)}")
    e2e = [int(k) + 1 for k in np.flatnonzero(sup.e2e_errors + sup.counter_errors)]
    if e2e:
        degraded.append(f"E2E errors from {_nodes_text(e2e)} ({int(sup.e2e_errors.sum())} CRC, "
                        f"{int(sup.counter_errors.sum())} counter)")
    gaps = [int(k) + 1 for k in np.flatnonzero(sup.frames_lost)]
    if gaps:
        degraded.append(f"{int(sup.frames_lost.sum())} frames lost on the bus from {_nodes_text(gaps)} "
                        "(counter gaps, the next frame accepted)")
    return {
        "emcy_total": int(sup.emcy_frames.sum()),
        "emcy_by_kind": emcy_kinds,
        "emcy_by_node": by_node(sup.emcy_counts),
        "faults_total": sum(fault_kinds.values()),
        "faults_by_kind": fault_kinds,
        "faults_by_node": by_node(sup.fault_counts),
        "lost_total": int(sup.lost_events.sum()),
        "crc_errors_total": int(sup.e2e_errors.sum()),
        "counter_errors_total": int(sup.counter_errors.sum()),
        "frames_lost_total": int(sup.frames_lost.sum()),
        "degraded": degraded,
    }


def _nodes_text(nodes: list[int]) -> str:
    """``"all 24 nodes"``, ``"VALVE_07"``, ``"2 nodes (VALVE_02, VALVE_03)"``, and for more than three
    the runs of numbers: ``"23 nodes (VALVE_01..20, 22..24)"`` (a line an operator can read)."""
    if len(nodes) == N_NODES:
        return f"all {N_NODES} nodes"
    if len(nodes) <= 3:
        names = ", ".join(f"VALVE_{n:02d}" for n in nodes)
        return names if len(nodes) == 1 else f"{len(nodes)} nodes ({names})"
    runs: list[list[int]] = []
    for n in sorted(nodes):
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    text = ", ".join(f"{r[0]:02d}" if len(r) == 1 else f"{r[0]:02d}..{r[-1]:02d}" for r in runs)
    return f"{len(nodes)} nodes (VALVE_{text})"


def state_name(v: int) -> str:
    """A node state for messages: "never heard" (v < 0, no frame yet), the NodeState name, or UNKNOWN(v)."""
    v = int(v)
    if v < 0:
        return "never heard"
    try:
        return NodeState(v).name
    except ValueError:
        return f"UNKNOWN({v})"


def node_ranges(nodes: tuple[int, ...]) -> str:
    """Node numbers for a log line: ``01..24`` for all of them, else ``05,06,09``."""
    return "01..24" if len(nodes) == 24 else ",".join(f"{n:02d}" for n in nodes)
