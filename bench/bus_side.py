"""The emulated arm as the bus sees it: the node bank behind the wire model and the fault injector.

``BenchBus.advance(dt, chamber_gauge_pa)`` replaces ``NodeBank.advance`` in the plant loop (or, for a
caller that must stop inside a step -- the lock-step runner at a frame for the host --, ``begin_step``,
``advance_to`` as often as needed, ``end_step``). Inside one
plant step it advances the bank in sub-steps that end at the frame deliveries of the wire model, so a
node receives HOST_SYNC when its last bit leaves the wire and queues its status reply then -- the
latency chain SYNC -> 24 replies is the bus's, not the plant step's. Deliveries closer than
``delivery_resolution_s`` (default 0.3 ms) to the bank's time share one sub-step (each sub-step costs a
vectorised bank pass): the node then sees the frame up to that much early on its own clock, while the
reply still enters the wire no earlier than the delivery instant, so bus timing stays exact. The
chamber pressures are held over the plant step (the bank's coupling contract); the returned mass flow
is the time average over the sub-steps.

Frame paths (every frame crosses the fault injector, then the wire):

    host frame --from_host--> CAN faults --> wire --(delivered)--> bank (nodes that accept it)
    node frame <--bank.drain-- (silent nodes' frames discarded) --> CAN faults --> wire --> to_host

Frames delivered to the host side are returned by ``take_to_host`` (the runner sends them on the real
bus). A frame on the wire reaches every controller but its sender: node frames go to the host only
(no node accepts another node's frames), host frames to the nodes only, error frames and frames with
IDs the DBC does not know to both.
"""

from __future__ import annotations

import can
import numpy as np

from bench.faults import FaultInjector
from bench.frames import NODES_TO_HOST, FrameTable
from bench.node_hooks import BankHooks
from bench.scenario import Scenario
from bench.wire import Transmission, Wire
from node_emulator.bank import NodeBank


class BenchBus:
    def __init__(self, bank: NodeBank, scenario: Scenario | None = None, bitrate: float | None = None,
                 stuffing: str | None = None, tx_queue_limit: int = 64,
                 keep_transmissions: bool = False, delivery_resolution_s: float = 3e-4) -> None:
        self.bank = bank
        self.protocol = bank.protocol
        self.frames = FrameTable(self.protocol)
        self.hooks = BankHooks(bank)
        self.faults = FaultInjector(scenario, self.protocol, self.hooks, self.frames)
        sc = self.faults.scenario
        self.wire = Wire(bitrate or sc.bitrate, stuffing or sc.stuffing, name_of=self.frames.name,
                         tx_queue_limit=tx_queue_limit, start_time=bank.time)
        self.delivery_resolution_s = float(delivery_resolution_s)
        self._to_host: list[can.Message] = []
        self.keep_transmissions = keep_transmissions
        self.transmissions: list[Transmission] = []
        self.from_host_count = 0
        self.to_host_count = 0
        self.frames_in = 0  # every frame offered to the bus (host, nodes, babblers, error frames)
        self.frames_lost = 0  # lost by a CAN fault before the wire
        self.frames_refused = 0  # a full transmit queue (Wire.tx_overflow)
        self._t_end = bank.time  # the current plant step (begin_step .. end_step)
        self._dt = 0.0
        self._chamber = np.zeros(bank.n)
        self._flow = np.zeros(bank.n)

    @property
    def time(self) -> float:
        return self.bank.time

    # -- frames in from the host's bus ---------------------------------------------------------------
    def from_host(self, msg: can.Message, t: float | None = None) -> None:
        """A frame the host put on the bus at time ``t`` (default: now; never earlier than now)."""
        self.from_host_count += 1
        self._submit(msg, self.bank.time if t is None else t, "host")

    def _submit(self, msg: can.Message, t: float, source: str) -> None:
        t = max(t, self.wire.now)  # queued while the wire was already further (same sub-step)
        fate = self.faults.can.on_frame(msg, t)
        if fate is None:
            self.frames_in += 1
            self.frames_lost += 1
            return
        self._to_wire(fate[0], fate[1], source, offered=t)

    def _to_wire(self, msg: can.Message, t: float, source: str, offered: float | None = None) -> None:
        self.frames_in += 1
        if not self.wire.submit(msg, t, source, offered):
            self.frames_refused += 1

    def unaccounted(self) -> int:
        """Frames offered to the bus that were neither lost by a fault, refused by a full transmit queue,
        carried by the wire nor still queued on it: 0 unless a frame vanished inside the bench."""
        w = self.wire
        return self.frames_in - self.frames_lost - self.frames_refused - w.carried - w.pending()

    # -- time ----------------------------------------------------------------------------------------
    def advance(self, dt: float, chamber_gauge_pa: np.ndarray) -> np.ndarray:
        """Advance nodes and wire by ``dt``; return the valves' mean mass flow (kg/s) over the step."""
        self.begin_step(dt, chamber_gauge_pa)
        return self.end_step()

    def begin_step(self, dt: float, chamber_gauge_pa: np.ndarray) -> None:
        """Start a plant step of ``dt`` at the bank's time, the chamber pressures held over it."""
        t0 = self.bank.time
        self._t_end = t0 + dt
        self._dt = dt
        self._update_faults(t0, self._t_end)
        tube = self.hooks.tube_of  # miswired: node i's valve and sensor on muscle tube[i]'s chamber
        self._chamber = chamber_gauge_pa if tube is None else chamber_gauge_pa[tube]
        self._flow = np.zeros(self.bank.n)

    def advance_to(self, t: float) -> None:
        """Run the wire (and the nodes, where a frame reaches them) up to ``t`` inside the current step,
        so frames for the host are delivered by ``t`` and the host may submit frames from ``t`` on. The
        bank itself may stay behind ``t``: it only has to be at the instants a node receives something."""
        self._run_wire(min(t, self._t_end))
        self._deliver(self.wire.advance(min(t, self._t_end)))

    def end_step(self) -> np.ndarray:
        """Finish the current step; the valves' mean mass flow (kg/s) over it."""
        bank, t_end, dt = self.bank, self._t_end, self._dt
        self._run_wire(t_end)
        sub = max(t_end - bank.time, 0.0)
        if sub > 0:
            self._flow += bank.advance(sub, self._chamber) * sub
        self._collect_node_frames()
        self._deliver(self.wire.advance(t_end))
        flow = self._flow / dt if dt > 0 else self._flow
        tube = self.hooks.tube_of
        if tube is None:
            return flow
        into = np.zeros_like(flow)
        into[tube] = flow  # each valve's flow goes into the chamber its tube reaches
        return into

    @property
    def step_end(self) -> float:
        return self._t_end

    def _run_wire(self, t: float) -> None:
        """Every wire event up to ``t``: deliveries (the bank advanced to the instant a node receives)
        and the node frames they cause."""
        bank, wire = self.bank, self.wire
        while True:
            nxt = wire.next_event()
            if nxt is None or nxt > t:
                break
            done = wire.advance(nxt)
            if any(self._to_nodes(tx.msg) for tx in done):
                # The bank only needs to be at the delivery instant when a node receives something.
                sub = max(nxt - bank.time, 0.0)
                if sub > self.delivery_resolution_s:
                    self._flow += bank.advance(sub, self._chamber) * sub
            self._deliver(done)
            self._collect_node_frames()

    def _to_nodes(self, msg: can.Message) -> bool:
        return msg.is_error_frame or self.frames.info(msg.arbitration_id).direction != NODES_TO_HOST

    def _update_faults(self, t0: float, t1: float) -> None:
        f = self.faults
        f.update(t0)
        for msg, source in f.nodes.update(t0):
            self._to_wire(msg, t0, source)
        self._collect_node_frames()  # e.g. the boot-up heartbeat of a node powered on just now
        if f.can.babblers:
            w = self.wire
            for msg, ready, source in f.can.babble(t0, t1, w.queued_by, w.bitrate, w.tx_queue_limit):
                self._to_wire(msg, ready, source)

    def _collect_node_frames(self) -> None:
        t = self.bank.time
        for msg in self.hooks.drain():
            nn = self.frames.node(msg.arbitration_id)
            self._submit(msg, t, f"node:{nn:02d}" if nn else "node:??")

    def _deliver(self, done: list[Transmission]) -> None:
        if self.keep_transmissions:
            self.transmissions += done
        for tx in done:
            msg = tx.msg
            if self._to_nodes(msg):
                self.hooks.receive(msg)
            if tx.source != "host":  # the host's controller does not receive its own frames
                msg.timestamp = tx.end
                self._to_host.append(msg)
                self.to_host_count += 1

    def take_to_host(self) -> list[can.Message]:
        """Frames whose transmission ended since the last call, for the host's side of the bus."""
        out, self._to_host = self._to_host, []
        return out

    def report(self) -> dict[str, object]:
        """Measured load and latency, what every fault did, and the frame counts (JSON-ready)."""
        return {"wire": self.wire.stats().as_dict(), "faults": self.faults.log.as_dict(),
                "frames": {"from_host": self.from_host_count, "to_host": self.to_host_count,
                           "offered": self.frames_in, "lost": self.frames_lost,
                           "refused": self.frames_refused,
                           "unaccounted": self.unaccounted(),
                           "discarded_silent_nodes": dict(self.hooks.discarded),
                           "undelivered_silent_nodes": dict(self.hooks.undelivered)}}
