"""Frame fuzzing of the host's whole receive path: bus -> ``TxRx.poll`` / ``on_message`` -> the E2E
receiver -> ``NodeSupervisor``, in simulated time (``TxRx``'s clock, ``end_cycle`` every 1/150 s).

Each example is one session of ``BUDGET.session_s`` (>= 1 s) of the 24 nodes' genuine traffic (status
every cycle, heartbeats every 100 ms, EMCYs, reboots with boot-up heartbeats, lost frames, reordered
frames, replays) mixed with fuzz frames (random IDs, DLCs, flags and payloads; CRC-valid frames with
random counters and values; corrupted copies of delivered frames), with some nodes falling silent long
enough for the supervisor to mark them lost (the host's watchdog). Properties, frame by frame:

- nothing raises;
- every frame is accounted for once: polled = received = accepted + filtered + rejected (by reason),
  and every accepted frame reaches exactly one supervisor counter of its node (or the foreign-host
  count);
- a frame the documented checks reject (bad type, ID, DLC or CRC; a repeated counter) is rejected, a
  fresh one accepted (``ReceiveModel``), and a rejected frame changes no node's state, pressure or
  counters, only the E2E error count of the node it names;
- a node's recorded state and pressure are what its last accepted frame said, within the DBC ranges;
- liveness: a node with an accepted status in a cycle is not lost, a heard node silent for
  lost_after_cycles + 1 cycles is; any lost, SAFE or FAULT node makes the go-safe verdict stop.
"""

from __future__ import annotations

import random
import time

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc.names import N_NODES, NodeState, emcy_name, heartbeat_name, status_name
from host.can_io import TxRx
from host.supervision import NodeSupervisor, SupervisionConfig
from tests.fuzz.common import ACCEPT, BUDGET, EITHER, REJECT, STATS, Fuzz, ReceiveModel, Stats

PERIOD = 1.0 / 150.0
HOST_MESSAGES = ["HOST_ESTOP", "HOST_NMT", "HOST_SYNC", *(f"HOST_TARGETS_{k}" for k in range(1, 6))]
NODE_MESSAGES = [f(nn) for nn in range(1, N_NODES + 1) for f in (status_name, heartbeat_name, emcy_name)]
KEY = "host"


class Node:
    """One emulated node's genuine transmitter: its three senders and what it reports."""

    def __init__(self, proto, nn: int, rng: random.Random) -> None:
        self.nn, self.proto, self.rng = nn, proto, rng
        self.state = int(NodeState.OPERATIONAL)
        self.phase = rng.randrange(15)
        self.held: can.Message | None = None  # a status frame held back (delivered after the next)
        self.boot()
        self.state = int(NodeState.OPERATIONAL)

    def boot(self) -> list[can.Message]:
        """Power on: fresh senders (counters at 0) and the boot-up heartbeat."""
        p, nn = self.proto, self.nn
        self.status_tx = p.sender(status_name(nn))
        self.heartbeat_tx = p.sender(heartbeat_name(nn))
        self.emcy_tx = p.sender(emcy_name(nn))
        self.state = int(NodeState.BOOT)
        return [self.heartbeat_tx.encode({"state": self.state, "fault_flags": 0})]

    def status(self) -> can.Message:
        rng = self.rng
        return self.status_tx.encode({"pressure": rng.randrange(1024) * 0.5,
                                      "valve_cmd": rng.randint(-31, 31) / 31.0,
                                      "state": self.state, "fault": int(rng.random() < 0.05)})

    def heartbeat(self) -> can.Message:
        return self.heartbeat_tx.encode({"state": self.state, "fault_flags": self.rng.randrange(256)})

    def emcy(self) -> can.Message:
        return self.emcy_tx.encode({"error_code": self.rng.randrange(10),
                                    "fault_flags": self.rng.randrange(256)})


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def run_session(proto, seed: int, fuzz_per_cycle: int, n_silent: int, flood: bool, seconds: float,
                stats: Stats) -> None:
    rng = random.Random(seed)
    clock = Clock()
    sup_cfg = SupervisionConfig()
    sup = NodeSupervisor(sup_cfg, period_s=PERIOD)
    channel = f"fuzz-host-{seed}"
    nodes_bus = can.Bus(interface="virtual", channel=channel)
    host_bus = can.Bus(interface="virtual", channel=channel)
    try:
        txrx = TxRx(host_bus, proto, sup, clock=clock)
        _run(proto, rng, txrx, sup, sup_cfg, nodes_bus, clock, fuzz_per_cycle, n_silent, flood, seconds,
             stats)
    finally:
        nodes_bus.shutdown()
        host_bus.shutdown()


def _run(proto, rng, txrx, sup, sup_cfg, nodes_bus, clock, fuzz_per_cycle, n_silent, flood, seconds,
         stats) -> None:
    model = ReceiveModel(proto)
    model.start(KEY, model.by_id)
    fuzz = Fuzz(proto, rng, NODE_MESSAGES + HOST_MESSAGES)
    nodes = [Node(proto, nn, rng) for nn in range(1, N_NODES + 1)]
    rx = txrx.rx
    cycles = round(seconds / PERIOD)
    L = sup_cfg.lost_after_cycles
    # Silence windows: n_silent nodes for 6..40 cycles each; with ``flood``, most nodes at once for a
    # while (the bus-fault rule). Their status IDs get no CRC-valid fuzz frames meanwhile.
    windows: list[tuple[int, int, int]] = []
    for nn in rng.sample(range(1, N_NODES + 1), n_silent):
        start = rng.randrange(5, max(6, cycles - 45))
        windows.append((nn, start, start + rng.randint(6, 40)))
    if flood:
        start = rng.randrange(5, max(6, cycles - 20))
        for nn in rng.sample(range(1, N_NODES + 1), 16):
            windows.append((nn, start, start + rng.randint(5, 15)))
    last_status = np.full(N_NODES, -(10**9))
    heard = np.zeros(N_NODES, bool)
    lost_seen = False
    state_of = np.full(N_NODES, -1)

    def deliver(msg: can.Message, t: float) -> bool:
        """Send one frame, poll it into the host, check it; True if the host accepted it."""
        facts = model.facts(msg)
        want = model.expect(KEY, facts)
        k = None if facts.name is None else proto.kind_and_index(facts.name)
        # the node a rejection is charged to: the one whose message ID the frame carries
        named = None if msg.is_extended_id or msg.is_error_frame else model.by_id.get(msg.arbitration_id)
        kn = None if named is None else proto.kind_and_index(named.name)
        node = kn[1] if kn is not None and kn[0].startswith("NODE_") else None
        before = (rx.received, rx.accepted, rx.filtered, rx.rejected_total, txrx.frames_rx,
                  txrx.foreign_host_frames, int(sup.status_frames.sum()), int(sup.heartbeats.sum()),
                  int(sup.emcy_frames.sum()), int(sup.e2e_errors.sum() + sup.counter_errors.sum()))
        node_before = None if node is None else (
            int(sup.status_frames[node - 1]), int(sup.heartbeats[node - 1]), int(sup.emcy_frames[node - 1]),
            int(sup.e2e_errors[node - 1]), int(sup.counter_errors[node - 1]))
        states, pressures = sup.state.copy(), sup.pressure_pa.copy()
        clock.t = t
        nodes_bus.send(msg)
        assert txrx.poll() == 1
        stats.frames += 1
        stats.deliveries += 1
        d = [a - b for a, b in zip((rx.received, rx.accepted, rx.filtered, rx.rejected_total,
                                    txrx.frames_rx, txrx.foreign_host_frames, int(sup.status_frames.sum()),
                                    int(sup.heartbeats.sum()), int(sup.emcy_frames.sum()),
                                    int(sup.e2e_errors.sum() + sup.counter_errors.sum())), before,
                                   strict=True)]
        received, accepted, filtered, rejected, polled, foreign, n_status, n_hb, n_emcy, n_err = d
        assert polled == 1 and received == 1 and filtered == 0, (msg, d)
        assert accepted + rejected == 1, (msg, d)
        got = ACCEPT if accepted else REJECT
        assert want in (got, EITHER), f"{msg}: expected {want}, the host did {got} ({facts})"
        model.update(KEY, facts, bool(accepted))
        stats.accepted += accepted
        stats.rejected += rejected
        if accepted:
            s = facts.signals
            kind = k[0]
            assert n_status + n_hb + n_emcy + foreign == 1 and n_err == 0, (msg, d)
            if kind == "NODE_STATUS":
                i = node - 1
                assert n_status == 1 and sup.status_frames[i] == node_before[0] + 1
                assert sup.state[i] == s["state"] and sup.pressure_pa[i] == s["pressure"] * 1e3
                assert 0.0 <= sup.pressure_pa[i] <= 511.5e3 and -1.0 <= sup.valve_cmd[i] <= 1.0
                last_status[i] = cycle
                heard[i] = True
                state_of[i] = s["state"]
            elif kind == "NODE_HEARTBEAT":
                assert n_hb == 1 and sup.heartbeats[node - 1] == node_before[1] + 1
                assert sup.state[node - 1] == s["state"] and sup.fault_flags[node - 1] == s["fault_flags"]
                state_of[node - 1] = s["state"]
            elif kind == "NODE_EMCY":
                assert n_emcy == 1 and sup.emcy_frames[node - 1] == node_before[2] + 1
                assert sup.fault_flags[node - 1] == s["fault_flags"]
            else:
                assert foreign == 1
            changed = np.flatnonzero(sup.state != states)
            assert set(changed.tolist()) <= ({node - 1} if node else set()), "another node's state moved"
            assert sup.state.min() >= -1 and sup.state.max() <= max(NodeState)
        else:
            # a rejected frame moves nothing but the E2E count of the node it names
            assert n_status == n_hb == n_emcy == foreign == 0, (msg, d)
            assert np.array_equal(sup.state, states)
            assert np.array_equal(sup.pressure_pa, pressures, equal_nan=True)
            if node is None:
                assert n_err == 0, (msg, d)
            else:
                assert n_err <= 1
                after = (int(sup.e2e_errors[node - 1]), int(sup.counter_errors[node - 1]))
                assert sum(after) - sum(node_before[3:]) == n_err, "errors counted on another node"
                crc_only = (not msg.is_remote_frame and not msg.is_fd and len(msg.data) == msg.dlc
                            == proto.message(facts.name).length)
                if crc_only and not facts.ok:  # right type and length, so the CRC failed: that node's
                    assert after[0] == node_before[3] + 1, (msg, "CRC error not counted")
        return bool(accepted)

    cycle = 0
    for cycle in range(cycles):
        t0 = cycle * PERIOD
        silent = {nn for nn, a, b in windows if a <= cycle < b}
        exclude = frozenset(proto.message(status_name(nn)).frame_id for nn in silent)
        genuine: list[can.Message] = []
        for node in nodes:
            if node.nn in silent:
                continue
            r = rng.random()
            if r < 0.003:  # reboot: boot-up heartbeat, counters from 0, a few cycles in BOOT
                genuine += node.boot()
            elif node.state == NodeState.BOOT and r < 0.3:
                node.state = int(NodeState.PRE_OPERATIONAL)
            elif r < 0.01:
                node.state = int(rng.choice(list(NodeState)))
            if rng.random() < 0.01:  # lost frames: the sender counted frames nobody saw
                node.status_tx.alive = (node.status_tx.alive + rng.randint(1, 4)) % 16
            msg = node.status()
            if node.held is not None:  # reordered: this cycle's frame overtakes the held one
                genuine += [msg, node.held]
                node.held = None
            elif rng.random() < 0.01:
                node.held = msg
            else:
                genuine.append(msg)
            if (cycle + node.phase) % 15 == 0:
                genuine.append(node.heartbeat())
            if rng.random() < 0.002:
                genuine.append(node.emcy())
        extra = [fuzz.frame(exclude) for _ in range(rng.randint(0, 2 * fuzz_per_cycle))]
        # interleave, keeping each stream in order
        frames = list(genuine)
        for msg in extra:
            frames.insert(rng.randint(0, len(frames)), msg)
        for n, msg in enumerate(frames):
            f = model.facts(msg)
            if f.ok and f.fid in exclude:
                continue  # a fuzz frame that happens to be valid for a silent node
            t = t0 + PERIOD * (n + 1) / (len(frames) + 2)
            accepted = deliver(msg, t)
            fuzz.remember(msg)
            if accepted and rng.random() < 0.02 and not f.bootup:  # replayed at once: a repeat
                replay = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data), dlc=msg.dlc,
                                     is_extended_id=False)
                want = model.expect(KEY, model.facts(replay))
                assert want == REJECT, (replay, want)
                deliver(replay, t)
        clock.t = t0 + PERIOD
        verdict = sup.end_cycle(clock.t)
        for i in range(N_NODES):
            if last_status[i] == cycle:
                assert not sup.lost[i], f"VALVE_{i + 1:02d} lost in a cycle with its status frame"
            elif heard[i] and cycle - last_status[i] >= L + 1:
                assert sup.lost[i], f"VALVE_{i + 1:02d} silent for {cycle - last_status[i]} cycles, not lost"
        lost_seen |= bool(sup.lost.any())
        bad = sup.lost | (sup.state == NodeState.SAFE) | (sup.state == NodeState.FAULT) | (
            sup.e2e_errors >= sup.max_crc_errors)
        if bad.any():
            assert verdict.safe_stop, f"cycle {cycle}: nodes {np.flatnonzero(bad) + 1} bad, no stop"
    # the whole session accounted for
    assert txrx.frames_rx == rx.received
    assert rx.accepted + rx.filtered + sum(rx.rejected_by_reason().values()) == rx.received
    assert rx.accepted == (int(sup.status_frames.sum() + sup.heartbeats.sum() + sup.emcy_frames.sum())
                           + txrx.foreign_host_frames)
    assert lost_seen, "no node was ever lost: the session did not reach the host's watchdog"
    stats.watchdog += 1
    stats.simulated_s += cycles * PERIOD
    assert fuzz.made["raw"] and fuzz.made["crc_valid"] and fuzz.made["corrupt"]


@settings(max_examples=BUDGET.frame_sessions)
@given(seed=st.integers(0, 2**32 - 1), fuzz_per_cycle=st.integers(1, 25), n_silent=st.integers(1, 4),
       flood=st.booleans())
def test_host_receive_path_fuzz(proto, seed: int, fuzz_per_cycle: int, n_silent: int, flood: bool) -> None:
    stats = STATS.setdefault("host receive path", Stats())
    t0 = time.perf_counter()
    run_session(proto, seed, fuzz_per_cycle, n_silent, flood, BUDGET.session_s, stats)
    stats.examples += 1
    stats.wall_s += time.perf_counter() - t0
