"""The emulated arm as the bus sees it: the node bank behind the wire model and the fault injector.

``BenchBus.advance(dt, chamber_gauge_pa)`` replaces ``NodeBank.advance`` in the plant loop. Inside one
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
        if fate is not None:
            self.wire.submit(fate[0], fate[1], source)

    # -- time ----------------------------------------------------------------------------------------
    def advance(self, dt: float, chamber_gauge_pa: np.ndarray) -> np.ndarray:
        """Advance nodes and wire by ``dt``; return the valves' mean mass flow (kg/s) over the step."""
        bank, wire = self.bank, self.wire
        t0 = bank.time
        t_end = t0 + dt
        self._update_faults(t0, t_end)
        flow = np.zeros(bank.n)
        while True:
            nxt = wire.next_event()
            if nxt is None or nxt > t_end:
                break
            done = wire.advance(nxt)
            if any(self._to_nodes(tx.msg) for tx in done):
                # The bank only needs to be at the delivery instant when a node receives something.
                sub = max(nxt - bank.time, 0.0)
                if sub > self.delivery_resolution_s:
                    flow += bank.advance(sub, chamber_gauge_pa) * sub
            self._deliver(done)
            self._collect_node_frames()
        sub = max(t_end - bank.time, 0.0)
        if sub > 0:
            flow += bank.advance(sub, chamber_gauge_pa) * sub
        self._collect_node_frames()
        self._deliver(wire.advance(t_end))
        return flow / dt if dt > 0 else flow

    def _to_nodes(self, msg: can.Message) -> bool:
        return msg.is_error_frame or self.frames.info(msg.arbitration_id).direction != NODES_TO_HOST

    def _update_faults(self, t0: float, t1: float) -> None:
        f = self.faults
        f.update(t0)
        for msg, source in f.nodes.update(t0):
            self.wire.submit(msg, t0, source)
        self._collect_node_frames()  # e.g. the boot-up heartbeat of a node powered on just now
        if f.can.babblers:
            w = self.wire
            for msg, ready, source in f.can.babble(t0, t1, w.queued_by, w.bitrate, w.tx_queue_limit):
                w.submit(msg, ready, source)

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
                           "discarded_silent_nodes": dict(self.hooks.discarded),
                           "undelivered_silent_nodes": dict(self.hooks.undelivered)}}
