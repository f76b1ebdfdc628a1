"""How the bench reaches into the emulated nodes to inject node-level faults (never into their logic).

``NodeFaultHooks`` is the small interface the fault injector needs; ``BankHooks`` implements it on a
``node_emulator.bank.NodeBank`` with the bank's own bench-side methods:

- isolation (node dropout, bus-off): ``NodeBank.isolate(nn, offline)`` -- the node receives nothing and
  what it queues is discarded (both counted by the bank), while its firmware keeps running, so its
  watchdog has to act;
- power cycle (node reboot): ``NodeBank.cut_power(nn)`` (silent, firmware halted, valve de-energised)
  and ``NodeBank.restore_power(nn)`` (BOOT with fresh receiver state and alive counters 0);
- ``NodeBank.inject_valve_stuck`` and ``NodeBank.inject_sensor_fault`` (an offset; a dead sensor: the
  output stuck at its 0 kPa code), ``NodeBank.inject_sensor_inverted``;
- a node's CAN ID (``miswired`` mode ``node_id``): ``NodeBank.set_node_id``, read at power-on;
- the tubes between the valves and the muscles (``miswired`` mode ``tubes``): not a node's own
  hardware, so held here (``tube_of``) and applied by ``bench.bus_side.BenchBus`` where the chamber
  pressures meet the valves.

The fault injector talks to the interface, so another node emulation (or a rig with relays on real
nodes' power and CAN lines) can stand behind it.
"""

from __future__ import annotations

from typing import Protocol

import can
import numpy as np

from node_emulator.bank import NodeBank
from node_emulator.sensor import ZERO_FRACTION


class NodeFaultHooks(Protocol):
    """What node-level faults need from whatever emulates the 24 nodes."""

    def set_isolated(self, nn: int, isolated: bool) -> None:
        """Node ``nn`` neither receives frames nor gets its frames onto the bus (firmware keeps running)."""

    def power_off(self, nn: int) -> None:
        """Node ``nn`` loses power: silent, valve de-energised (closed)."""

    def power_on(self, nn: int) -> None:
        """Node ``nn`` gets power back: firmware restarts in BOOT (counters and receiver state fresh)."""

    def set_valve_stuck(self, nn: int, stuck: bool) -> None:
        """Freeze (or free) node ``nn``'s valve spool."""

    def set_sensor_offset(self, nn: int, offset_kpa: float) -> None:
        """Total extra offset on node ``nn``'s pressure sensor (0 = healthy)."""

    def set_leak(self, nn: int, conductance_l_s_bar: float) -> None:
        """Node ``nn``'s chamber leaks to atmosphere through this sonic conductance (0 = tight)."""

    def set_supply_kpa(self, nn: int, kpa: float | None) -> None:
        """Node ``nn``'s supply gauge pressure (None = the nominal supply)."""

    def set_sensor_dead(self, nn: int, dead: bool) -> None:
        """Node ``nn``'s sensor output stuck at its 0 kPa code (in range: the firmware sees no fault)."""

    def set_sensor_inverted(self, nn: int, inverted: bool) -> None:
        """Node ``nn``'s sensor reads minus the pressure."""

    def set_tubes(self, tube_of: np.ndarray) -> None:
        """Which muscle's chamber each node's valve and sensor are connected to (index 0..23 per node)."""

    def set_node_id(self, nn: int, node_id: int) -> None:
        """Node ``nn`` answers as ``node_id`` from its next power-on (now, if it has power)."""


class BankHooks:
    """``NodeFaultHooks`` on a NodeBank, plus the bank's frame paths (which honour isolation)."""

    def __init__(self, bank: NodeBank) -> None:
        self.bank = bank
        self.tube_of: np.ndarray | None = None  # None: node i on muscle i (the nominal wiring)
        self._dead: set[int] = set()
        self._offset: dict[int, float] = {}

    def set_isolated(self, nn: int, isolated: bool) -> None:
        self.bank.isolate(nn, isolated)

    def power_off(self, nn: int) -> None:
        self.bank.cut_power(nn)

    def power_on(self, nn: int) -> None:
        self.bank.restore_power(nn)

    def set_valve_stuck(self, nn: int, stuck: bool) -> None:
        self.bank.inject_valve_stuck(nn, stuck)

    def set_sensor_offset(self, nn: int, offset_kpa: float) -> None:
        self._offset[nn] = float(offset_kpa)
        self._apply_sensor(nn)

    def set_sensor_dead(self, nn: int, dead: bool) -> None:
        (self._dead.add if dead else self._dead.discard)(nn)
        self._apply_sensor(nn)

    def _apply_sensor(self, nn: int) -> None:
        """Offset and dead output are one call on the bank: set both from what is in force."""
        self.bank.inject_sensor_fault(nn, rail_fraction=ZERO_FRACTION if nn in self._dead else None,
                                      offset_kpa=self._offset.get(nn, 0.0))

    def set_sensor_inverted(self, nn: int, inverted: bool) -> None:
        self.bank.inject_sensor_inverted(nn, inverted)

    def set_tubes(self, tube_of: np.ndarray) -> None:
        t = np.asarray(tube_of, dtype=np.intp)
        self.tube_of = None if np.array_equal(t, np.arange(t.size)) else t.copy()

    def set_node_id(self, nn: int, node_id: int) -> None:
        self.bank.set_node_id(nn, node_id)

    def set_leak(self, nn: int, conductance_l_s_bar: float) -> None:
        self.bank.inject_leak(nn, conductance_l_s_bar)

    def set_supply_kpa(self, nn: int, kpa: float | None) -> None:
        self.bank.set_supply_kpa(self.bank.cfg.supply.pressure_kpa if kpa is None else kpa, nn)

    def receive(self, msg: can.Message) -> None:
        self.bank.receive(msg)

    def drain(self) -> list[can.Message]:
        return self.bank.drain()

    @property
    def discarded(self) -> dict[int, int]:
        """Frames each silent node queued that never reached the bus (nodes with none left out)."""
        return {i + 1: int(n) for i, n in enumerate(self.bank.discarded) if n}

    @property
    def undelivered(self) -> dict[int, int]:
        """Frames each silent node would have received."""
        return {i + 1: int(n) for i, n in enumerate(self.bank.undelivered) if n}
