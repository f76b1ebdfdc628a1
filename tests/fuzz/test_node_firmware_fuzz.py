"""Frame fuzzing of the 24 node firmwares (``NodeBank``) over >= 1 s of simulated time per example.

The bank runs lock-step at 1 ms with fixed-volume chambers, driven by a genuine host (targets + SYNC
at 150 Hz, NMT and HOST_ESTOP now and then, all through the DBC senders) while fuzz frames arrive
between the steps: random IDs, DLCs, flags and payloads, CRC-valid host frames with random counters
and values (NMT and ESTOP included), corrupted copies and replays of delivered frames, frames handed
straight to one node past the bank's routing (its acceptance filter must drop them). Each session
also has a window without any valid target (a host gone quiet) after every node was started, so the
watchdog hold (50 ms) and safe (0.5 s) times are reached. Properties:

- nothing raises; every frame is accounted for at every node it reached: received = accepted +
  filtered + rejected (by reason), exactly the routed frames, and each outcome is the one the
  documented checks give (``ReceiveModel``);
- the state machine (node_emulator/firmware.py, docs/node_emulator.md) is followed exactly: an
  accepted NMT / HOST_ESTOP moves a node as the table says and nothing else moves it, except its
  timers (boot, watchdog) and latched hardware faults; a rejected frame raises e2e_errors;
- no regulator ever regulates to a target outside its node's limits, an accepted target in
  OPERATIONAL is applied clamped, SAFE holds the safe pressure; the watchdog holds after
  hold_after_s and vents to SAFE after safe_after_s without a valid target, never earlier;
- every frame the nodes send passes a host's checks (their own E2E stays consistent), and EMCYs keep
  their inhibit time.
"""

from __future__ import annotations

import random
import time

import can
import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from dbc.names import ESTOP, NMT, SYNC, NmtCommand, NodeState
from node_emulator.bank import NodeBank
from node_emulator.chamber import FixedVolumeChamber
from node_emulator.config import load_config
from node_emulator.fault_bits import E2E_ERRORS, TARGET_CLAMPED, WATCHDOG_HOLD
from node_emulator.regulator import REGULATE, VENT
from tests.fuzz.common import ACCEPT, BUDGET, EITHER, REJECT, STATS, Fuzz, ReceiveModel, Stats

DT = 1e-3
CYCLE_STEPS = 7  # 150 Hz at 1 ms steps, as tests/node's host
TOL = 2.5e-3  # steps are 1 ms, clocks drift 50 ppm: a timer fires at most two steps late
HOST_MESSAGES = [ESTOP, NMT, SYNC, *(f"HOST_TARGETS_{k}" for k in range(1, 6))]
S = NodeState

# (state before, NMT command) -> state after, for a node the command addresses (firmware docstring)
NMT_TABLE = {
    (S.PRE_OPERATIONAL, NmtCommand.START): S.OPERATIONAL, (S.SAFE, NmtCommand.START): S.OPERATIONAL,
    (S.OPERATIONAL, NmtCommand.STOP): S.PRE_OPERATIONAL,
    (S.PRE_OPERATIONAL, NmtCommand.ENTER_SAFE): S.SAFE, (S.OPERATIONAL, NmtCommand.ENTER_SAFE): S.SAFE,
}


def expected_state(before: S, kind: str, signals: dict, nn: int) -> S:
    """A non-BOOT node's state after an accepted frame of ``kind``."""
    if kind == "HOST_NMT" and int(signals["node_id"]) in (0, nn):
        cmd = NmtCommand(int(signals["command"]))
        if cmd == NmtCommand.RESET:
            return S.BOOT
        return NMT_TABLE.get((before, cmd), before)
    if kind == "HOST_ESTOP" and before in (S.PRE_OPERATIONAL, S.OPERATIONAL):
        return S.SAFE
    return before


class Session:
    def __init__(self, proto, rng: random.Random, fuzz_rate: float, max_kpa: list[float],
                 stats: Stats) -> None:
        self.proto, self.rng, self.stats = proto, rng, stats
        cfg = load_config().with_limits([0.0] * 24, max_kpa, "fuzz limits")
        self.cfg = cfg
        self.bank = NodeBank(cfg, proto)
        self.limits = np.array([cfg.limits_of(nn) for nn in range(1, 25)])
        self.chamber = FixedVolumeChamber(100.0, 24, cfg.supply.temperature_k, cfg.supply.atmosphere_kpa_abs)
        self.model = ReceiveModel(proto)
        self.fuzz = Fuzz(proto, rng, HOST_MESSAGES)
        self.fuzz_rate = fuzz_rate
        self.host_rx = proto.receiver()  # checks what the nodes send
        self.targets_tx = proto.targets_sender()
        self.sync_tx, self.nmt_tx, self.estop_tx = (proto.sender(n) for n in (SYNC, NMT, ESTOP))
        self.kind = {m.frame_id: proto.kind_and_index(m.name)[0] for m in proto.messages}
        self.routed = np.zeros(24, np.int64)
        for node in self.bank.nodes:
            self.model.start(node.nn, node.accept_ids)
        self.entered = np.zeros(24)  # when each node entered its current state (global time)
        self.fed = np.full(24, -np.inf)  # last accepted target while OPERATIONAL
        self.last_target = np.full(24, -np.inf)  # last accepted target in any state
        self.last_emcy = np.full(24, -np.inf)
        self.emcy_seen = np.zeros(24, np.int64)  # EMCYs drained per node
        self.emcy_epoch = np.zeros(24, np.int64)  # EMCYs the node had sent when it last restarted
        self.pressures = np.full(24, 100.0)
        self.watchdog_safe = 0
        self.watchdog_hold = 0
        self.cycle = 0

    # -- frames in --------------------------------------------------------------------------------
    def deliver(self, msg: can.Message, direct: int | None = None) -> None:
        """Hand one frame to the bank (or, ``direct``, to that node past the bank's routing); check
        every node that saw it."""
        bank, model, t = self.bank, self.model, self.bank.time
        facts = model.facts(msg)
        before = [(n.rx.received, n.rx.accepted, n.rx.filtered, n.rx.rejected_total, n.state,
                   n.sent["status"]) for n in bank.nodes]
        if direct is None:
            bank.receive(msg)
            if msg.is_error_frame:
                seen = range(24)
            elif msg.is_extended_id:
                seen = ()
            else:
                seen = [n.i for n in bank.nodes if msg.arbitration_id in n.accept_ids]
        else:
            node = bank.nodes[direct]
            node.on_frame(msg, bank.hardware.clocks.local_time_of(direct, t), t)
            bank._next_event[direct] = node.next_event_local
            seen = (direct,)
        self.stats.frames += 1
        seen = set(seen)
        kind = self.kind.get(msg.arbitration_id) if facts.ok else None
        for node in bank.nodes:
            i = node.i
            rx = node.rx
            received, accepted, filtered, rejected, state, statuses = before[i]
            if i not in seen:
                assert rx.received == received and node.state == state, (node.nn, msg)
                continue
            self.routed[i] += 1
            self.stats.deliveries += 1
            da, df, dr = rx.accepted - accepted, rx.filtered - filtered, rx.rejected_total - rejected
            assert rx.received - received == 1 and da + df + dr == 1, (node.nn, msg, da, df, dr)
            if msg.is_error_frame:
                want = REJECT
            elif msg.is_extended_id or msg.arbitration_id not in node.accept_ids:
                assert df == 1, (node.nn, msg, "not filtered")
                self.stats.filtered += 1
                assert node.state == state
                continue
            else:
                want = model.expect(node.nn, facts)
            got = ACCEPT if da else REJECT
            assert want in (got, EITHER), f"VALVE_{node.nn:02d} {msg}: expected {want}, did {got} ({facts})"
            model.update(node.nn, facts, bool(da))
            self.stats.accepted += da
            self.stats.rejected += dr
            if not da:
                assert node.state == state, (node.nn, msg, "a rejected frame moved the state")
                assert node.flags & E2E_ERRORS, (node.nn, "rejected frame without e2e_errors")
                continue
            self.react(node, S(state), kind, facts.signals, statuses, t)

    def react(self, node, before: S, kind: str, signals: dict, statuses: int, t: float) -> None:
        """The firmware's reaction to one accepted frame, as the state machine says."""
        i = node.i
        if before == S.BOOT:
            assert node.state == S.BOOT and node.sent["status"] == statuses  # self-test: not acted on
            return
        want = expected_state(before, kind, signals, node.nn)
        assert node.state == want, f"VALVE_{node.nn:02d}: {before.name} + {kind} {signals} -> " \
                                   f"{S(node.state).name}, expected {want.name}"
        assert node.sent["status"] == statuses + (kind == "HOST_SYNC")
        if want != before:
            self.entered[i] = t
        if want == S.BOOT:  # NMT RESET: the receiver forgot every reference
            self.model.forget(node.nn, tuple(node.accept_ids))
            self.emcy_epoch[i] = node.sent["emcy"]  # the EMCY inhibit timer restarts with the firmware
            self.fed[i] = self.last_target[i] = -np.inf
        if kind == "HOST_TARGETS":
            value = float(signals[node.target_signal])
            lo, hi = self.limits[i]
            clamped = min(max(value, lo), hi)
            assert bool(node.flags & TARGET_CLAMPED) == (clamped != value), (node.nn, value)
            self.last_target[i] = t
            if before == S.OPERATIONAL:
                assert self.bank.hardware.regulator.target_kpa[i] == clamped, (node.nn, value)
                self.fed[i] = t

    # -- time -------------------------------------------------------------------------------------
    def step(self) -> None:
        bank = self.bank
        before = [n.state for n in bank.nodes]
        self.chamber.step(DT, bank.advance(DT, self.chamber.gauge_pa))
        t = bank.time
        cfg = self.cfg
        hold, safe = cfg.watchdog.hold_after_s, cfg.watchdog.safe_after_s
        reg = bank.hardware.regulator
        for node, old in zip(bank.nodes, before, strict=True):
            i, new = node.i, node.state
            if new != old:
                why = node.transitions[-1][3]
                if old == S.BOOT and new == S.PRE_OPERATIONAL:
                    assert t - self.entered[i] >= cfg.boot.duration_s - TOL, (node.nn, "boot too short")
                elif old == S.OPERATIONAL and new == S.SAFE:
                    assert why.startswith("watchdog"), (node.nn, why)
                    earliest = max(self.entered[i] - hold, self.fed[i]) + safe
                    assert t >= earliest - TOL, (node.nn, f"watchdog vented at {t:.4f} s, before "
                                                          f"{earliest:.4f}")
                    self.watchdog_safe += 1
                elif new == S.FAULT and old != S.FAULT:
                    assert why.startswith(("self-test", "hardware fault")), (node.nn, why)
                else:
                    raise AssertionError(f"VALVE_{node.nn:02d}: {S(old).name} -> {S(new).name} ({why}) "
                                         "without a frame")
                self.entered[i] = t
            if new == S.OPERATIONAL:
                quiet = t - max(self.entered[i], self.fed[i])
                assert quiet <= safe + TOL, (node.nn, f"OPERATIONAL {quiet:.4f} s without a target")
                if quiet > hold + TOL:
                    assert node.flags & WATCHDOG_HOLD, (node.nn, f"no watchdog hold after {quiet:.4f} s")
                    self.watchdog_hold += 1
            elif new == S.SAFE:
                assert reg.mode[i] == REGULATE and reg.target_kpa[i] == cfg.watchdog.safe_pressure_kpa
            elif new == S.FAULT:
                assert reg.mode[i] == VENT
        regulating = reg.mode == REGULATE
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        tgt = reg.target_kpa
        assert np.all(~regulating | ((tgt >= lo) & (tgt <= hi))), ("target outside the limits", tgt)
        for msg in bank.drain():
            frame = self.host_rx.receive(msg)
            assert frame is not None, (msg, self.host_rx.rejected, "a node sent a frame a host rejects")
            if frame.kind == "NODE_EMCY":  # inhibit time between two EMCYs of one power cycle
                k = frame.node - 1
                if self.emcy_seen[k] > self.emcy_epoch[k]:  # the previous one is of this cycle too
                    gap = msg.timestamp - self.last_emcy[k]
                    assert gap >= bank.nodes[k].emcy_inhibit_s * (1 - 1e-3), (frame.node, "EMCY inhibit", gap)
                self.emcy_seen[k] += 1
                self.last_emcy[k] = msg.timestamp

    def host_cycle(self, targets: bool) -> None:
        rng = self.rng
        if targets:
            change = rng.random() < 0.3
            if change:
                self.pressures = np.array([rng.uniform(-50.0, 600.0) for _ in range(24)])
            for msg in self.targets_tx.encode(self.pressures):
                self.deliver(msg)
        self.deliver(self.sync_tx.encode({"cycle": self.cycle % 65536,
                                          "host_time_us": int(self.bank.time * 1e6) % 2**32}))
        self.cycle += 1

    def nmt(self, command: int, node_id: int = 0) -> None:
        self.deliver(self.nmt_tx.encode({"command": command, "node_id": node_id}))

    def run(self, seconds: float, quiet_at: float, quiet_s: float) -> None:
        rng = self.rng
        for _ in range(60):  # boot
            self.step()
        self.nmt(int(NmtCommand.START))
        steps = round(seconds / DT)
        # calm: booting nodes finish (50 ms), then three STARTs (the first may meet a counter gap)
        calm_from, quiet_from, quiet_to = quiet_at - 0.15, quiet_at, quiet_at + quiet_s
        for k in range(steps):
            t = self.bank.time
            calm = calm_from <= t < quiet_to  # no CRC-valid fuzz and no NMT/ESTOP: the watchdog window
            quiet = quiet_from <= t < quiet_to  # ... and no targets
            if calm_from + 0.07 <= t < calm_from + 0.1 and k % 10 == 0:
                self.nmt(int(NmtCommand.START))  # start every node before the host goes quiet
            if k % CYCLE_STEPS == 0:
                self.host_cycle(targets=not quiet)
            if not calm and rng.random() < 0.012:
                command = rng.choice([NmtCommand.START] * 4 + [NmtCommand.STOP, NmtCommand.RESET,
                                                                NmtCommand.ENTER_SAFE])
                self.nmt(int(command), rng.choice([0] * 3 + list(range(1, 25))))
            if not calm and rng.random() < 0.002:
                self.deliver(self.estop_tx.encode({"reason": rng.randrange(5)}))
            n = sum(rng.random() < self.fuzz_rate for _ in range(4))
            for _ in range(n):
                msg = self.fuzz.frame(valid_crc=not calm)
                if calm and self.model.facts(msg).ok:
                    continue  # a corrupted frame that is still valid: not in the quiet window
                if rng.random() < 0.1:
                    self.deliver(msg, direct=rng.randrange(24))
                else:
                    self.deliver(msg)
                self.fuzz.remember(msg)
            self.step()
        self.stats.simulated_s += steps * DT
        # accounting over the whole session, per node
        for node in self.bank.nodes:
            rx = node.rx
            assert rx.accepted + rx.filtered + sum(rx.rejected_by_reason().values()) == rx.received
        got = np.array([n.rx.received for n in self.bank.nodes])
        assert (got == self.routed).all(), (got, self.routed)
        assert self.watchdog_hold and self.watchdog_safe, "the watchdog was not reached"
        self.stats.watchdog += 1


# The long run's first failure (a test mistake, kept as a case): an EMCY, an NMT RESET and an EMCY 1 ms
# later; the firmware's inhibit timer restarts with it (a real node's RAM does too), the check had not.
@example(seed=488030, fuzz_rate=1.0, max_kpa=[150.0] * 24, quiet_at=0.25, quiet_s=0.75)
@settings(max_examples=BUDGET.frame_sessions)
@given(seed=st.integers(0, 2**32 - 1), fuzz_rate=st.floats(0.2, 1.0),
       max_kpa=st.lists(st.sampled_from([150.0, 250.0, 400.0]), min_size=24, max_size=24),
       quiet_at=st.floats(0.25, 0.45), quiet_s=st.floats(0.56, 0.75))
def test_node_firmware_fuzz(proto, seed: int, fuzz_rate: float, max_kpa: list[float], quiet_at: float,
                            quiet_s: float) -> None:
    stats = STATS.setdefault("node firmware", Stats())
    t0 = time.perf_counter()
    Session(proto, random.Random(seed), fuzz_rate, max_kpa, stats).run(
        max(BUDGET.session_s, quiet_at + quiet_s + 0.1), quiet_at, quiet_s)
    stats.examples += 1
    stats.wall_s += time.perf_counter() - t0
