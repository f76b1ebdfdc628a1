"""Plant and the 24 node emulators stepped together: the nodes' valves fill and vent the plant's chambers.

Coupling contract (node_emulator/bank.py): each plant step the node bank receives the chamber gauge
pressures (held over the step), runs every firmware tick inside the step on each node's own drifting
clock, and returns each valve's mean mass flow; the plant then integrates its chambers with that flow
and their volume change. The plant never sees a valve, the nodes never see the arm.

Frames: ``receive`` hands a bus frame to the bank (dispatch by ID inside the bank), ``drain`` returns
what the nodes sent. Whoever owns the bus (the bench, ``bench.runner.EmulatedArm``, or ``CyclicTargets``
for experiments that only need pressures held) moves them; the plant has no bus of its own.

Why in bench/ (it was plant/node_coupling.py): it joins the plant with the node emulation and the
protocol, which is the bench's job; the plant layer itself imports neither (pyproject.toml
``[tool.importlinter]``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can
import numpy as np

from dbc.names import NMT, SYNC, NmtCommand, NodeState
from dbc.protocol import Protocol, load_protocol
from host.model import ArmModel
from node_emulator.bank import NodeBank
from node_emulator.config import NodeConfig, load_config
from plant.arm_plant import ArmPlant
from plant.mismatch import MismatchDraw

Advance = Callable[[float, np.ndarray], np.ndarray]  # (dt, chamber gauge Pa) -> mean valve mass flow kg/s


def node_config_for_arm(arm: ArmModel, base: NodeConfig | None = None) -> NodeConfig:
    """The node firmware configuration for the 24 valves of ``arm``: clamp limits from its morphology.

    The pressure limits exist once, per muscle, in the morphology TOML (``ujoints[j].p_min_kPa`` /
    ``p_max_kPa``, muscles 4j..4j+3); the real valves are configured from the same arm description, so
    node nn clamps to muscle nn-1's limits. ``base`` (default: the packaged ``node_params.toml``) gives
    everything else; its [limits] min/max are only the firmware's standalone defaults. Raises
    ConfigError naming both files when the arm's limits are beyond what the firmware can regulate
    (e.g. at or above its overpressure trip).
    """
    cfg = base or load_config()
    m = arm.morph
    names = [(f"ujoints[{i // 4}].p_min_kPa", f"ujoints[{i // 4}].p_max_kPa") for i in range(len(m.p_min_pa))]
    return cfg.with_limits(m.p_min_pa * 1e-3, m.p_max_pa * 1e-3, m.source, names)


def bank_for_arm(arm: ArmModel, config: NodeConfig | None = None,
                 protocol: Protocol | None = None) -> NodeBank:
    """A NodeBank whose nodes clamp to ``arm``'s per-muscle limits (see ``node_config_for_arm``)."""
    return NodeBank(node_config_for_arm(arm, config), protocol)


def build_nodes_to_tolerance(bank: NodeBank, built: MismatchDraw) -> None:
    """The node hardware of an arm built to tolerance: each valve's flow and each sensor's gain as drawn
    (node nn = muscle nn - 1). The firmware is not told: it converts and schedules with the datasheet's."""
    hw = bank.hardware
    hw.valve.set_flow_scale(built.valve_flow_scale)
    hw.sensor.set_gain(built.sensor_gain)


class NodeDrivenPlant:
    """An ArmPlant whose chambers are driven by a NodeBank (firmware, sensor, PID, valve per node).

    ``advance`` is what moves the nodes through one plant step; by default ``bank.advance``. The bench
    passes ``BenchBus.advance`` (the same bank behind the wire model and the fault injector), so the
    coupling contract lives here once whichever way the frames travel. Without ``bank`` one is built
    for the plant's arm (``bank_for_arm``: ``config`` plus the arm's per-muscle clamp limits).
    """

    def __init__(self, plant: ArmPlant, bank: NodeBank | None = None, config: NodeConfig | None = None,
                 protocol: Protocol | None = None, advance: Advance | None = None) -> None:
        self.plant = plant
        self.bank = bank or bank_for_arm(plant.arm, config, protocol)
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
    NMT START (all nodes, at most once per the DBC's NMT minimum gap) whenever a node is not OPERATIONAL
    yet, e.g. after its boot self-test. This is
    not the host controller, only the bus traffic an experiment needs to keep the nodes regulating.
    Tests that script the node states themselves pass ``auto_start=False`` and send ``nmt`` frames
    (same sender, so one alive counter), and ``set_pressures(None)`` sends SYNC without targets.
    """

    def __init__(self, protocol: Protocol | None = None, rate_hz: float | None = None,
                 auto_start: bool = True) -> None:
        self.protocol = protocol or load_protocol()
        self.period = 1.0 / (rate_hz or self.protocol.control_rate_hz)
        self.auto_start = auto_start
        self._targets = self.protocol.targets_sender()
        self._sync = self.protocol.sender(SYNC)
        self._nmt = self.protocol.sender(NMT)
        self._nmt_gap = self.protocol.min_interval_s(NMT) or 0.0  # the spacing the bus budget assumes
        self._last_start = -math.inf
        self._next = 0.0
        self._cycle = 0
        self.pressures_kpa: np.ndarray | None = np.zeros(24)

    def set_pressures(self, gauge_pa: np.ndarray | None) -> None:
        """Targets for the following cycles (gauge Pa, 24); None: SYNC only, no HOST_TARGETS."""
        self.pressures_kpa = None if gauge_pa is None else np.asarray(gauge_pa, dtype=float) * 1e-3

    def nmt(self, command: NmtCommand, t: float, node_id: int = 0) -> can.Message:
        """One HOST_NMT frame, from the same sender (alive counter) as the automatic START."""
        return self._nmt.encode({"command": int(command), "node_id": node_id}, t)

    def due(self, t: float, states: list[NodeState]) -> list[can.Message]:
        """Frames to put on the bus at time t (empty between cycles).

        Cycles missed because nobody asked (a caller pausing its traffic) are skipped, not sent as a
        burst: the next cycle is the first one of the period grid after t.
        """
        if t + 1e-12 < self._next:
            return []
        self._next += self.period * (math.floor((t + 1e-12 - self._next) / self.period) + 1)
        out = []
        if (self.auto_start and any(s != NodeState.OPERATIONAL for s in states)
                and all(s != NodeState.BOOT for s in states) and t - self._last_start >= self._nmt_gap):
            out.append(self.nmt(NmtCommand.START, t))
            self._last_start = t
        out.append(self._sync.encode({"cycle": self._cycle & 0xFFFF,
                                      "host_time_us": int(t * 1e6) & 0xFFFFFFFF}, t))
        self._cycle += 1
        if self.pressures_kpa is not None:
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
