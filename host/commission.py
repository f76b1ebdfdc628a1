"""Commissioning: the wiring and the nodes checked one muscle at a time, before the first closed loop.

Why before the controller: a new or rebuilt arm is wired by hand (24 tubes, 24 node IDs); a swapped
tube or a wrong ID gives the controller full authority over the wrong muscle. This procedure talks to
the nodes through the same ``host.can_io.TxRx`` the host uses (every frame through the DBC and its
E2E checks) and reads the same pose stream, at low pressure, and never closes a loop:

1. listen (``listen_s``, nothing sent): every node's heartbeat, state and fault flags; then
   ``HOST_IDENTIFY`` to all: each node's protocol (must be the DBC's) and firmware version;
2. ``NMT START`` with SYNC and vent targets until every node is ``OPERATIONAL``; the pressure each
   reports vented is its sensor offset;
3. pretension: every muscle ramped together to ``base_kpa`` (balanced pairs: the arm stays hanging).
   A reading that falls while the chamber fills (inverted sensor) or stays at 0 with the valve open
   wide (dead sensor) stops that node at once with ``NMT ENTER_SAFE`` (its valve vents); a node off
   its target is a valve, supply or leak problem. Any failure here ends the procedure: the motion
   checks need every pair balanced;
4. one node at a time: its target steps from ``base_kpa`` to ``max_kpa`` for ``up_s`` and back for
   ``down_s``: rise and fall time, the reached pressure, and the joint motion the pose shows, matched
   against the model's 24 patterns (``host.commission_checks``);
5. every muscle ramped to 0 together, ``NMT ENTER_SAFE`` to all.

Timing is the event loop's clock, so the same coroutine runs on the wall clock against the real arm and
in virtual time against the bench (``bench.commission``). The model's expectations are computed before
the bus is touched: a real loop must not stall while the nodes wait for their targets.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import can
import numpy as np

from dbc.names import CONTROL_RATE_HZ, N_NODES, PROTOCOL_VERSION, NmtCommand, NodeState, fault_names
from dbc.protocol import Protocol
from host.can_io import TxRx
from host.commission_checks import (
    INVERTED_KPA,
    SENSOR_DEAD_FRACTION,
    VALVE_OPEN,
    NodeResult,
    expected_motion,
    judge_identity,
    judge_motion,
    judge_pressure_hold,
    listen_suspects,
    rise_time_s,
)
from host.model import N_MUSCLES, ArmModel
from host.pose_source import PoseSource
from host.supervision import NodeSupervisor
from umarm_errors import UmarmError

ABORT_CYCLES = 8  # a dead or inverted sensor seen this many cycles in a row: that node is stopped


@dataclass(frozen=True)
class CommissionConfig:
    """The procedure's pressures and durations (s). Defaults: 0.3 s per node, about 8.7 s for 24."""

    nodes: tuple[int, ...] = tuple(range(1, N_NODES + 1))
    max_kpa: float = 40.0
    base_fraction: float = 0.75  # pretension = base_fraction * max_kpa
    rate_hz: float = CONTROL_RATE_HZ
    listen_s: float = 0.3
    identify_s: float = 0.1  # for the answers to HOST_IDENTIFY (24 x 95 bits: 2.3 ms of bus)
    start_timeout_s: float = 1.0
    vent_s: float = 0.1
    ramp_s: float = 0.3
    hold_s: float = 0.2
    up_s: float = 0.2
    down_s: float = 0.1

    @property
    def base_kpa(self) -> float:
        return self.base_fraction * self.max_kpa

    def check(self, arm: ArmModel) -> None:
        if not 5.0 <= self.max_kpa <= 100.0:
            raise UmarmError(f"--max-kpa {self.max_kpa:g}: commissioning runs at low pressure, expected "
                             "5..100 kPa")
        p_max = float(np.min(arm.morph.p_max_pa)) * 1e-3
        if self.max_kpa > p_max:
            raise UmarmError(f"--max-kpa {self.max_kpa:g}: above the arm's lowest muscle limit {p_max:g} kPa "
                             f"({arm.morph.source})")
        bad = [n for n in self.nodes if not 1 <= n <= N_NODES]
        if bad or not self.nodes or len(set(self.nodes)) != len(self.nodes):
            raise UmarmError(f"--nodes {list(self.nodes)}: expected distinct node numbers 1..{N_NODES}")


@dataclass
class Recorder:
    """What the nodes said, per node: the ``NodeSupervisor`` interface ``TxRx`` feeds, recorded."""

    clock: Callable[[], float]
    heartbeats: np.ndarray = field(default_factory=lambda: np.zeros(N_NODES, dtype=int))
    hb_state: list[int | None] = field(default_factory=lambda: [None] * N_NODES)
    hb_flags: np.ndarray = field(default_factory=lambda: np.zeros(N_NODES, dtype=int))
    state: list[int | None] = field(default_factory=lambda: [None] * N_NODES)
    pressure_kpa: np.ndarray = field(default_factory=lambda: np.full(N_NODES, np.nan))
    valve_cmd: np.ndarray = field(default_factory=lambda: np.zeros(N_NODES))
    emcy: list[tuple[float, int, int, int]] = field(default_factory=list)
    e2e_errors: np.ndarray = field(default_factory=lambda: np.zeros(N_NODES, dtype=int))
    identity: dict[int, tuple[int, int, int]] = field(default_factory=dict)  # nn -> (protocol, major, minor)
    series: dict[int, list[tuple[float, float]]] = field(default_factory=dict)  # node -> (t, kPa)
    min_kpa: np.ndarray = field(default_factory=lambda: np.full(N_NODES, np.inf))

    def on_status(self, nn: int, pressure_pa: float, valve_cmd: float, state: int, fault: bool) -> None:
        i = nn - 1
        self.pressure_kpa[i] = pressure_pa * 1e-3
        self.min_kpa[i] = min(self.min_kpa[i], pressure_pa * 1e-3)
        self.valve_cmd[i] = valve_cmd
        self.state[i] = state
        if nn in self.series:
            self.series[nn].append((self.clock(), pressure_pa * 1e-3))

    def on_heartbeat(self, nn: int, state: int, fault_flags: int) -> None:
        self.heartbeats[nn - 1] += 1
        self.hb_state[nn - 1] = state
        self.hb_flags[nn - 1] |= fault_flags
        if self.state[nn - 1] is None or state in (NodeState.SAFE, NodeState.FAULT):
            self.state[nn - 1] = state

    def on_emcy(self, nn: int, error_code: int, fault_flags: int) -> None:
        self.emcy.append((self.clock(), nn, error_code, fault_flags))
        self.hb_flags[nn - 1] |= fault_flags

    def on_identity(self, nn: int, protocol: int, firmware_major: int, firmware_minor: int) -> None:
        self.identity[nn] = (protocol, firmware_major, firmware_minor)

    def on_frames_lost(self, nn: int, n: int) -> None:
        pass  # a lost status frame is not a wiring fault; E2E errors are counted below

    def on_e2e_error(self, nn: int, kind: str) -> None:
        self.e2e_errors[nn - 1] += 1


@dataclass
class CommissionReport:
    nodes: list[NodeResult]
    base_kpa: float
    max_kpa: float
    simulated_s: float = 0.0
    stopped_early: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.nodes) and not self.stopped_early

    def failures(self) -> list[NodeResult]:
        return [r for r in self.nodes if not r.passed]

    def as_dict(self) -> dict[str, Any]:
        return {"passed": self.passed, "base_kpa": self.base_kpa, "max_kpa": self.max_kpa,
                "duration_s": round(self.simulated_s, 3), "stopped_early": self.stopped_early,
                "notes": self.notes, "failed_nodes": [r.node for r in self.failures()],
                "nodes": [r.as_dict() for r in self.nodes]}


class Commissioning:
    """The procedure on one bus and one pose stream (see the module docstring)."""

    def __init__(self, arm: ArmModel, bus: can.BusABC, pose: PoseSource, proto: Protocol,
                 config: CommissionConfig | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.arm = arm
        self.cfg = config or CommissionConfig()
        self.cfg.check(arm)
        self.bus = bus
        self.pose = pose
        self.proto = proto
        self.log = log or (lambda line: None)
        cfg = self.cfg
        self.configured = np.zeros(N_MUSCLES, dtype=bool)
        self.configured[[n - 1 for n in cfg.nodes]] = True
        self.base = np.where(self.configured, cfg.base_kpa, 0.0)
        # the expectations first: a real bus must not wait for them (about 1 s of Newton solves)
        self.q_base, self.patterns = expected_motion(arm, self.base, cfg.max_kpa)
        self.results = {n: NodeResult(n) for n in cfg.nodes}
        self.targets = np.zeros(N_MUSCLES)
        self.stopped: set[int] = set()
        self._cycle = 0
        self._q_hist: list[tuple[float, np.ndarray]] = []

    # -- the loop --------------------------------------------------------------------------------------
    async def run(self) -> CommissionReport:
        loop = asyncio.get_running_loop()
        self.rec = Recorder(loop.time)
        self.tx = TxRx(self.bus, self.proto, cast(NodeSupervisor, self.rec), clock=loop.time)
        notifier = self.tx.attach(loop)
        await self.pose.attach(loop)
        t0 = loop.time()
        report = CommissionReport(list(self.results.values()), self.cfg.base_kpa, self.cfg.max_kpa)
        try:
            report.stopped_early = await self._procedure()
        finally:
            try:
                await self._vent_all()
            finally:
                if notifier is not None:
                    notifier.stop()
                self.pose.detach()
        report.simulated_s = loop.time() - t0
        return report

    async def _procedure(self) -> str:
        cfg, rec = self.cfg, self.rec
        await self._wait(cfg.listen_s, send=False)
        self._judge_listen()
        await self._identify()
        await self._start()
        offsets = rec.pressure_kpa.copy()
        for n, r in self.results.items():
            r.offset_kpa = None if math.isnan(offsets[n - 1]) else float(offsets[n - 1])
        if self.pose.q is None:
            return "no pose: the pose stream sent nothing (is the bridge running?)"
        failed = {n for n, r in self.results.items() if not r.passed}
        # a failed node's antagonist is not pretensioned either: alone it would swing its joint
        held_off = failed | {((n - 1) ^ 1) + 1 for n in failed}
        for n in sorted(held_off - failed):
            if n in self.results:
                partner = ((n - 1) ^ 1) + 1
                self.results[n].notes.append(f"pretension not tested: its antagonist node {partner:02d} "
                                             "failed")
        self.configured[[n - 1 for n in held_off]] = False
        self.base = np.where(self.configured, cfg.base_kpa, 0.0)
        await self._pretension()
        failed = [r.node for r in self.results.values() if not r.passed]
        if failed or held_off:
            return ("node(s) " + ", ".join(f"{n:02d}" for n in sorted(set(failed) | held_off)) + " failed "
                    "or untested: motion checks skipped (every pair must hold its pretension first)")
        for n in cfg.nodes:
            await self._step_node(n)
        return ""

    async def _wait(self, seconds: float, send: bool = True,
                    each: Callable[[float], None] | None = None) -> None:
        """Cycles at ``rate_hz`` for ``seconds``: targets + SYNC (unless ``send`` is False), frames in,
        the pose recorded, ``each(t)`` called after every cycle."""
        loop = asyncio.get_running_loop()
        period = 1.0 / self.cfg.rate_hz
        end = loop.time() + seconds - 1e-9
        nxt = loop.time()
        while True:
            now = loop.time()
            if send:
                self.tx.send_cycle(self.targets, self._cycle, int(now * 1e6))
                self._cycle += 1
            self.tx.catch_up()
            if self.pose.q is not None:
                self._q_hist.append((now, self.pose.q.copy()))
                del self._q_hist[:-64]
            if each is not None:
                each(now)
            nxt += period
            if nxt > end:
                await asyncio.sleep(max(end - loop.time(), 0.0))
                self.tx.catch_up()
                return
            await asyncio.sleep(max(nxt - loop.time(), 0.0))

    # -- phases ----------------------------------------------------------------------------------------
    def _judge_listen(self) -> None:
        rec = self.rec
        silent, doubled = listen_suspects(rec.heartbeats, rec.e2e_errors)
        for n, r in self.results.items():
            i = n - 1
            r.heartbeats = int(rec.heartbeats[i])
            flags = int(rec.hb_flags[i])
            r.fault_flags = ",".join(fault_names(flags)) or "-"
            if rec.heartbeats[i] == 0:
                why = "not powered, not on the bus, or answering with another node's ID?"
                if doubled:
                    ids = " or ".join(f"{d:02d}" for d in doubled)
                    why = (f"set to node {ids}'s ID? (that ID answers twice); else not powered or not on the "
                           "bus")
                r.problems.append(f"no heartbeat in {self.cfg.listen_s:g} s: {why}")
                continue
            st = rec.hb_state[i]
            r.state = NodeState(st).name if st is not None else "-"
            if st not in (NodeState.PRE_OPERATIONAL, NodeState.OPERATIONAL, NodeState.BOOT):
                r.problems.append(f"state {r.state} before any command (a fault latched at power-on?)")
            if flags:
                r.problems.append(f"fault flags {r.fault_flags} at power-on")
            if n in doubled:
                who = ("node " + " or ".join(f"{s:02d}" for s in silent) + " (silent)") if silent else (
                    "another node")
                r.problems.append(f"ID {n:02d} answered by two nodes ({r.heartbeats} heartbeats in "
                                  f"{self.cfg.listen_s:g} s, {int(rec.e2e_errors[i])} alive-counter/CRC "
                                  f"errors): {who} set to ID {n:02d}?")
            elif rec.e2e_errors[i]:
                r.problems.append(f"{int(rec.e2e_errors[i])} E2E errors (CRC/counter) while listening: "
                                  "two nodes with one ID, or a bad cable?")

    async def _identify(self) -> None:
        """HOST_IDENTIFY to all, the answers judged for the nodes that were heard."""
        self.tx.identify(0)
        await self._wait(self.cfg.identify_s, send=False)
        ident = self.rec.identity
        versions = [f"{major}.{minor}" for _, major, minor in ident.values()]
        usual = max(sorted(set(versions)), key=versions.count) if versions else None
        for n, r in self.results.items():
            if r.heartbeats:
                judge_identity(r, ident.get(n), usual, PROTOCOL_VERSION)

    async def _start(self) -> None:
        cfg, rec = self.cfg, self.rec
        loop = asyncio.get_running_loop()
        deadline = loop.time() + cfg.start_timeout_s
        heard = [n for n, r in self.results.items() if r.heartbeats]

        def all_up() -> bool:
            return all(rec.state[n - 1] == NodeState.OPERATIONAL for n in heard)

        while not all_up() and loop.time() < deadline:
            self.tx.nmt(NmtCommand.START, 0)
            await self._wait(0.1)
        await self._wait(cfg.vent_s)  # vented: what each sensor reads at 0 kPa gauge
        for n in heard:
            if rec.state[n - 1] != NodeState.OPERATIONAL:
                st = rec.state[n - 1]
                flags = fault_names(int(rec.hb_flags[n - 1]))
                hint = ""
                if "SENSOR_FAULT" in flags and "SENSOR_FAULT" not in self.results[n].fault_flags:
                    # in range while idle, out of range once its regulator acted: the reading ran the
                    # wrong way as the chamber filled
                    hint = ": sensor inverted (in range until its regulator filled the chamber)?"
                elif "SENSOR_FAULT" in flags:
                    hint = ": sensor wire broken (out of range before any command)?"
                self.results[n].problems.append(
                    f"not OPERATIONAL {cfg.start_timeout_s:g} s after NMT START (state "
                    f"{NodeState(st).name if st is not None else 'unknown'}, flags {','.join(flags) or '-'})"
                    f"{hint}")

    async def _pretension(self) -> None:
        cfg, rec = self.cfg, self.rec
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        low = np.full(N_MUSCLES, np.inf)
        bad_run = np.zeros(N_MUSCLES, dtype=int)
        pending: list[int] = []
        valve_at_stop = np.zeros(N_MUSCLES)

        def each(t: float) -> None:
            frac = min((t - t0) / cfg.ramp_s, 1.0)
            self.targets = np.where(self.configured, frac * self.base, 0.0)
            for n in self.results:
                i = n - 1
                if n in self.stopped or not self.configured[i] or math.isnan(rec.pressure_kpa[i]):
                    continue
                p = rec.pressure_kpa[i]
                low[i] = min(low[i], p)
                tgt = self.targets[i]
                dead = (tgt > 3.0 and p < max(SENSOR_DEAD_FRACTION * tgt, 0.5)
                        and rec.valve_cmd[i] >= VALVE_OPEN)
                bad_run[i] = bad_run[i] + 1 if (dead or p <= INVERTED_KPA) else 0
                if bad_run[i] >= ABORT_CYCLES:
                    self.stopped.add(n)
                    valve_at_stop[i] = rec.valve_cmd[i]
                    pending.append(n)
                    self.log(f"node {n:02d} stopped (NMT ENTER_SAFE): its sensor does not follow the "
                             "pressure")
            for n in self.stopped:
                self.targets[n - 1] = 0.0
            if pending and self.tx.nmt(NmtCommand.ENTER_SAFE, pending[0]):  # the DBC's NMT gap permitting
                pending.pop(0)

        await self._wait(cfg.ramp_s + cfg.hold_s, each=each)
        for n in pending:
            await self.tx.nmt_spaced(NmtCommand.ENTER_SAFE, n)
        for n, r in self.results.items():
            i = n - 1
            if not self.configured[i]:
                continue
            p = float(rec.pressure_kpa[i])
            r.base_kpa = None if math.isnan(p) else p
            if n in self.stopped:  # judged on what it read while it was filling, before its stop
                judge_pressure_hold(r, cfg.base_kpa, max(float(low[i]), 0.0), float(valve_at_stop[i]),
                                    float(low[i]))
            else:
                judge_pressure_hold(r, cfg.base_kpa, p, float(rec.valve_cmd[i]), float(low[i]))
            flags = int(rec.hb_flags[i])
            if flags and r.fault_flags == "-":
                r.fault_flags = ",".join(fault_names(flags))
                r.problems.append(f"fault flags {r.fault_flags} during the pretension")

    async def _step_node(self, n: int) -> None:
        cfg, rec = self.cfg, self.rec
        loop = asyncio.get_running_loop()
        i = n - 1
        r = self.results[n]
        rec.series[n] = []
        q_before = self._q_extrapolated(loop.time(), 0.0)
        t_up = loop.time()
        self.targets = self.base.copy()
        self.targets[i] = cfg.max_kpa
        await self._wait(cfg.up_s)
        q_up = self.pose.q.copy() if self.pose.q is not None else q_before
        drift = self._q_extrapolated(t_up, loop.time() - t_up) - q_before
        up = np.array(rec.series[n]) if rec.series[n] else np.empty((0, 2))
        p_up = float(rec.pressure_kpa[i])
        rec.series[n] = []
        self.targets = self.base.copy()
        await self._wait(cfg.down_s)
        down = np.array(rec.series.pop(n)) if rec.series.get(n) else np.empty((0, 2))
        r.rise_s = rise_time_s(up[:, 0], up[:, 1], cfg.base_kpa, cfg.max_kpa) if up.size else None
        r.fall_s = rise_time_s(down[:, 0], down[:, 1], cfg.max_kpa, cfg.base_kpa) if down.size else None
        r.step_error_kpa = p_up - cfg.max_kpa
        if r.rise_s is None:
            r.problems.append(f"pressure did not rise to {cfg.max_kpa:g} kPa in {cfg.up_s:g} s (reached "
                              f"{p_up:.1f} kPa): valve or supply?")
        elif r.fall_s is None:
            r.problems.append(f"pressure did not fall back to {cfg.base_kpa:g} kPa in {cfg.down_s:g} s: "
                              "exhaust blocked?")
        judge_motion(r, q_up - q_before - drift, self.patterns)
        self.log(f"node {n:02d}: {'pass' if r.passed else r.problems[-1]} (moved like {r.matches})")

    def _q_extrapolated(self, t_ref: float, dt: float) -> np.ndarray:
        """q at ``t_ref + dt`` had the arm kept the velocity it had over the 50 ms before ``t_ref`` (the
        previous step's return motion is not yet over when the next one starts: it is subtracted)."""
        hist = [(t, q) for t, q in self._q_hist if t <= t_ref + 1e-9]
        if not hist:
            return self.q_base.copy()
        t1, q1 = hist[-1]
        old = [(t, q) for t, q in hist if t <= t1 - 0.05]
        if not old:
            return q1.copy()
        t0, q0 = old[-1]
        return q1 + (q1 - q0) / (t1 - t0) * (t_ref + dt - t1)

    async def _vent_all(self) -> None:
        """Every muscle ramped to 0 together (the pairs stay balanced), then NMT ENTER_SAFE to all."""
        loop = asyncio.get_running_loop()
        start = self.targets.copy()
        t0 = loop.time()

        def each(t: float) -> None:
            self.targets = start * max(1.0 - (t - t0) / self.cfg.ramp_s, 0.0)

        await self._wait(self.cfg.ramp_s + 0.05, each=each)
        await self.tx.nmt_spaced(NmtCommand.ENTER_SAFE, 0)
        await self._wait(0.05, send=False)


def format_table(report: CommissionReport) -> list[str]:
    """The per-node table for the terminal: one line per node, pass or what is wrong."""
    head = ("node  hb  fw    state            offset kPa  base kPa  rise ms  fall ms  moved rad / model  "
            "result")
    lines = [head]
    for r in report.nodes:
        def f(v: float | None, scale: float = 1.0, fmt: str = "{:.1f}") -> str:
            return "-" if v is None else fmt.format(v * scale)
        moved = "-" if r.motion_rad is None else f"{r.motion_rad:+.3f} / {r.expected_rad:.3f}"
        lines.append(f"{r.node:02d}  {r.heartbeats:>4}  {r.firmware or '-':<5} {r.state:<16} "
                     f"{f(r.offset_kpa):>10}  "
                     f"{f(r.base_kpa):>8}  {f(r.rise_s, 1e3, '{:.0f}'):>7}  "
                     f"{f(r.fall_s, 1e3, '{:.0f}'):>7}  {moved:>17}  "
                     f"{_result(r)}")
    return lines


def _result(r: NodeResult) -> str:
    """``pass`` only for a node every check ran on; a node the procedure stopped before says so."""
    if not r.passed:
        return "FAIL: " + "; ".join(r.problems)
    if r.tested_motion:
        return "pass"
    return "not tested: " + ("; ".join(r.notes) if r.notes else "motion checks skipped (see below)")
