"""The fault injector of one scenario: CAN, node and mocap faults behind one object.

Layers (see docs/bench.md): CAN faults act on frames on their way into the wire model
(``bench.can_faults``), node faults on the emulated hardware through ``NodeFaultHooks``
(``bench.node_faults``), mocap faults on the motion-capture frames before the emitter
(``bench.mocap_faults``). All randomness is drawn from generators seeded by the scenario's ``seed``
and the fault's index, so a lock-step run repeats exactly. Everything any fault did is counted in
``log`` (the HIL suite's "nothing lost without being counted").
"""

from __future__ import annotations

from bench.can_faults import CanFaults, FaultLog
from bench.frames import FrameTable
from bench.mocap_faults import MocapFaults
from bench.node_faults import NodeFaults
from bench.node_hooks import NodeFaultHooks
from bench.scenario import CAN, EMPTY, HOST, MOCAP, NODE, Scenario
from dbc.protocol import Protocol


class FaultInjector:
    def __init__(self, scenario: Scenario | None, protocol: Protocol, hooks: NodeFaultHooks,
                 frames: FrameTable | None = None) -> None:
        self.scenario = scenario or EMPTY
        self.log = FaultLog()
        faults = list(self.scenario.faults)
        seed = self.scenario.seed
        self.frames = frames or FrameTable(protocol)
        self.can = CanFaults([f for f in faults if f.layer == CAN], protocol, self.frames, self.log, seed)
        self.nodes = NodeFaults([f for f in faults if f.layer == NODE], hooks, self.log)
        self.mocap = MocapFaults([f for f in faults if f.layer == MOCAP], self.log, seed)
        self._can_specs = [f for f in faults if f.layer in (CAN, MOCAP, HOST)]  # start/end events
        self._was_active: set[int] = set()

    def update(self, t: float) -> None:
        """Log start/end events of CAN and mocap faults (node faults log their own in ``nodes.update``)."""
        for spec in self._can_specs:
            active = spec.active(t)
            if active != (spec.index in self._was_active):
                self.log.event(t, spec.label, "start" if active else "end")
                (self._was_active.add if active else self._was_active.discard)(spec.index)
