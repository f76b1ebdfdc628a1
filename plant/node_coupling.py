"""Plant and the 24 node emulators stepped together: the nodes' valves fill and vent the plant's chambers.

Coupling contract (node_emulator/bank.py): each plant step the node bank receives the chamber gauge
pressures (held over the step), runs every firmware tick inside the step on each node's own drifting
clock, and returns each valve's mean mass flow; the plant then integrates its chambers with that flow
and their volume change. The plant never sees a valve, the nodes never see the arm.

Frames: ``receive`` hands a bus frame to the bank (dispatch by ID inside the bank), ``drain`` returns
what the nodes sent. Whoever owns the bus (the bench, ``bench.runner.EmulatedArm``, or ``CyclicTargets``
for experiments that only need pressures held) moves them; the plant has no bus of its own.
"""

from __future__ import annotations

from collections.abc import Callable

import can
import numpy as np

from dbc.names import NMT, SYNC, NmtCommand, NodeState
from dbc.protocol import Protocol, load_protocol
from node_emulator.bank import NodeBank
from node_emulator.config import NodeConfig
from plant.arm_plant import ArmPlant

Advance = Callable[[float, np.ndarray], np.ndarray]  # (dt, chamber gauge Pa) -> mean valve mass flow kg/s


class NodeDrivenPlant:
    """An ArmPlant whose chambers are driven by a NodeBank (firmware, sensor, PID, valve per node).

    ``advance`` is what moves the nodes through one plant step; by default ``bank.advance``. The bench
    passes ``BenchBus.advance`` (the same bank behind the wire model and the fault injector), so the
    coupling contract lives here once whichever way the frames travel.
    """

    def __init__(self, plant: ArmPlant, bank: NodeBank | None = None, config: NodeConfig | None = None,
                 protocol: Protocol | None = None, advance: Advance | None = None) -> None:
        self.plant = plant
        self.bank = bank or NodeBank(config, protocol)
        self.advance: Advance = advance or self.bank.advance
        plant.use_valves()

    def receive(self, msg: can.Message) -> None:
        self.bank.receive(msg)

    def drain(self) -> list[can.Message]:
        return self.bank.drain()

    def step(self) -> None:
        p = self.plant
        p.step(self.advance(p.dt, p.chamber_gauge_pa))


class CyclicTargets:
    """The host's cyclic frames reduced to what holding pressures needs, encoded through the DBC.

    Every control cycle (150 Hz by default, the DBC's rate): HOST_SYNC and the five HOST_TARGETS frames;
    NMT START (all nodes) whenever a node is not OPERATIONAL yet, e.g. after its boot self-test. This is
    not the host controller, only the bus traffic an experiment needs to keep the nodes regulating.
    """

    def __init__(self, protocol: Protocol | None = None, rate_hz: float | None = None) -> None:
        self.protocol = protocol or load_protocol()
        self.period = 1.0 / (rate_hz or self.protocol.control_rate_hz)
        self._targets = self.protocol.targets_sender()
        self._sync = self.protocol.sender(SYNC)
        self._nmt = self.protocol.sender(NMT)
        self._next = 0.0
        self._cycle = 0
        self.pressures_kpa = np.zeros(24)

    def set_pressures(self, gauge_pa: np.ndarray) -> None:
        self.pressures_kpa = np.asarray(gauge_pa, dtype=float) * 1e-3

    def due(self, t: float, states: list[NodeState]) -> list[can.Message]:
        """Frames to put on the bus at time t (empty between cycles)."""
        if t + 1e-12 < self._next:
            return []
        self._next += self.period
        out = []
        if any(s != NodeState.OPERATIONAL for s in states) and all(s != NodeState.BOOT for s in states):
            out.append(self._nmt.encode({"command": int(NmtCommand.START), "node_id": 0}, t))
        out.append(self._sync.encode({"cycle": self._cycle & 0xFFFF,
                                      "host_time_us": int(t * 1e6) & 0xFFFFFFFF}, t))
        self._cycle += 1
        out += self._targets.encode(self.pressures_kpa, t)
        return out


class RegulatedPlant:
    """Plant + nodes + cyclic targets in one lock-step ``step``: pressures held by the real firmware."""

    def __init__(self, plant: ArmPlant, config: NodeConfig | None = None) -> None:
        self.coupled = NodeDrivenPlant(plant, config=config)
        self.host = CyclicTargets(self.coupled.bank.protocol)
        self.plant = plant
        self.frames_from_nodes = 0

    def hold(self, gauge_pa: np.ndarray) -> None:
        self.host.set_pressures(gauge_pa)

    def step(self) -> None:
        bank = self.coupled.bank
        for msg in self.host.due(self.plant.time, bank.states):
            bank.receive(msg)
        self.coupled.step()
        self.frames_from_nodes += len(bank.drain())
