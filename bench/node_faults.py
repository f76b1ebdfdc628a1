"""Node-level fault injectors: they change the emulated node hardware through ``NodeFaultHooks``.

Why state-based: every ``update(t)`` computes what the hooks should look like at t from the active
faults (which nodes are isolated, powered off, have a stuck valve, what sensor offset) and applies only
the differences. Overlapping faults on one node therefore compose (a bias plus a drift add up; a
dropout inside a bus-off keeps the node silent until both end) and a fault that ends always undoes
exactly what it did.

- ``node_dropout``: isolated (no frames in or out), firmware runs on -- its watchdog must act.
- ``bus_off``: the node's controller first puts ``error_frames`` error frames on the bus (each costs
  ``bench.wire.ERROR_FRAME_BITS`` of bus time; every controller sees them), then is isolated; when the
  fault ends the controller has recovered (after the 128 x 11 recessive bits the standard asks for).
- ``node_reboot``: powered off for the fault's duration, then powered on: it returns in BOOT.
- ``stuck_valve``: the spool freezes where it is. ``sensor_bias`` / ``sensor_drift``: the sensor reads
  ``bias_kpa`` / ``rate_kpa_s * (t - start_s)`` high (negative values read low).
- ``miswired`` mode ``tubes``: the two nodes' tubes are swapped: each node's valve fills, and its sensor
  reads, the other node's muscle (the bench's tube map, ``BankHooks.set_tubes``). Mode ``node_id``:
  the first node is set to the second's ID (``BankHooks.set_node_id``, read at power-on): the first
  ID goes silent and the second is answered by two nodes. The wire serialises their frames of one ID
  (``bench.wire`` arbitration, ties by ready time); on a real bus two controllers that start the same
  ID in the same bit collide on the data field and add error frames, which the bench does not model.
- ``sensor_dead``: the sensor output stuck at its 0 kPa code (in range, no fault flag): the regulator
  opens the valve fully on any target. ``sensor_inverted``: the sensor reads minus the pressure.
- ``leak``: the chamber vents through a leak orifice of ``conductance_l_s_bar``. ``supply_drop``: the
  supply pressure at the nodes' valves (all nodes unless ``nodes`` names some) falls to ``supply_kpa``.
"""

from __future__ import annotations

import math

import can
import numpy as np

from bench.can_faults import FaultLog
from bench.node_hooks import NodeFaultHooks
from bench.scenario import FaultSpec
from dbc.names import N_NODES

ISOLATING = ("node_dropout", "bus_off")


class NodeFaults:
    def __init__(self, specs: list[FaultSpec], hooks: NodeFaultHooks, log: FaultLog) -> None:
        self.specs = specs
        self.hooks = hooks
        self.log = log
        self.isolated: set[int] = set()
        self.off: set[int] = set()
        self.stuck: set[int] = set()
        self.offset: dict[int, float] = {}
        self.leak: dict[int, float] = {}  # node -> leak conductance, dm^3/(s bar)
        self.supply: dict[int, float] = {}  # node -> supply gauge pressure, kPa (absent = nominal)
        self.dead: set[int] = set()
        self.inverted: set[int] = set()
        self.tubes = np.arange(N_NODES)  # node index -> muscle index its tube goes to
        self.ids: dict[int, int] = {}  # node -> the ID it is set to (absent: its own)
        self._was_active: set[int] = set()

    def update(self, t: float) -> list[tuple[can.Message, str]]:
        """Apply the node faults active at t; returns error frames to put on the bus (frame, source)."""
        isolated: set[int] = set()
        off: set[int] = set()
        stuck: set[int] = set()
        offset: dict[int, float] = {}
        leak: dict[int, float] = {}
        supply: dict[int, float] = {}
        dead: set[int] = set()
        inverted: set[int] = set()
        tubes = np.arange(N_NODES)
        ids: dict[int, int] = {}
        errors: list[tuple[can.Message, str]] = []
        for spec in self.specs:
            active = spec.active(t)
            was = spec.index in self._was_active
            if active != was:
                self.log.event(t, spec.label, "start" if active else "end")
                (self._was_active.add if active else self._was_active.discard)(spec.index)
                n_err = int(spec.params.get("error_frames", 0)) if spec.type == "bus_off" else 0
                if active and n_err:
                    errors += [(can.Message(is_error_frame=True, timestamp=t), f"node:{nn:02d}")
                               for nn in spec.nodes for _ in range(n_err)]
                    self.log.count(spec.label, "error frames", n_err * len(spec.nodes))
            if not active:
                continue
            nodes = set(spec.nodes)
            if spec.type in ISOLATING:
                isolated |= nodes
            elif spec.type == "node_reboot":
                off |= nodes
            elif spec.type == "stuck_valve":
                stuck |= nodes
            elif spec.type in ("sensor_bias", "sensor_drift"):
                value = (spec.params["bias_kpa"] if spec.type == "sensor_bias"
                         else spec.params["rate_kpa_s"] * (t - spec.start_s))
                for nn in nodes:
                    offset[nn] = offset.get(nn, 0.0) + float(value)
            elif spec.type == "leak":  # parallel leaks add their conductances
                for nn in nodes:
                    leak[nn] = leak.get(nn, 0.0) + float(spec.params["conductance_l_s_bar"])
            elif spec.type == "miswired" and spec.params["mode"] == "node_id":
                ids[spec.nodes[0]] = spec.nodes[1]  # node a set to b's ID (the later fault wins)
            elif spec.type == "miswired":  # tubes of the two nodes swapped (a second swap composes)
                a, b = spec.nodes[0] - 1, spec.nodes[1] - 1
                tubes[[a, b]] = tubes[[b, a]]
            elif spec.type == "sensor_dead":
                dead |= nodes
            elif spec.type == "sensor_inverted":
                inverted |= nodes
            elif spec.type == "supply_drop":  # the lowest supply wins
                for nn in nodes or range(1, N_NODES + 1):
                    supply[nn] = min(supply.get(nn, math.inf), float(spec.params["supply_kpa"]))
        h = self.hooks
        for nn in sorted(self.off - off):
            h.power_on(nn)
        for nn in sorted(off - self.off):
            h.power_off(nn)
        for nn in sorted(isolated ^ self.isolated):
            h.set_isolated(nn, nn in isolated)
        for nn in sorted(stuck ^ self.stuck):
            h.set_valve_stuck(nn, nn in stuck)
        for nn in sorted(set(offset) | set(self.offset)):
            if offset.get(nn, 0.0) != self.offset.get(nn, 0.0):
                h.set_sensor_offset(nn, offset.get(nn, 0.0))
        for nn in sorted(set(leak) | set(self.leak)):
            if leak.get(nn, 0.0) != self.leak.get(nn, 0.0):
                h.set_leak(nn, leak.get(nn, 0.0))
        for nn in sorted(set(supply) | set(self.supply)):
            if supply.get(nn) != self.supply.get(nn):
                h.set_supply_kpa(nn, supply.get(nn))
        for nn in sorted(dead ^ self.dead):
            h.set_sensor_dead(nn, nn in dead)
        for nn in sorted(inverted ^ self.inverted):
            h.set_sensor_inverted(nn, nn in inverted)
        if not np.array_equal(tubes, self.tubes):
            h.set_tubes(tubes)
        for nn in sorted(set(ids) | set(self.ids)):
            if ids.get(nn, nn) != self.ids.get(nn, nn):
                h.set_node_id(nn, ids.get(nn, nn))
        self.isolated, self.off, self.stuck, self.offset = isolated, off, stuck, offset
        self.leak, self.supply = leak, supply
        self.dead, self.inverted, self.tubes, self.ids = dead, inverted, tubes, ids
        return errors
