"""NodeBank: the 24 valve nodes as the plant and the bus see them.

Why one bank instead of 24 bus participants: 24 python-can handles on one bus each decode every frame
in Python, which two cores cannot keep up with. The bank is fed every frame from ONE bus handle and
dispatches by frame ID to the nodes whose acceptance filter holds that ID (what each node's CAN
controller hardware filter would pass); each node then runs its own receiver, state machine and
watchdog. What depends on the frame alone (frame type, DLC, CRC, decoding, value ranges) is checked
once per frame here (``dbc.receiver.FrameCheck``) instead of once per node: 24 cantools decodes of
every SYNC were most of the frame path. Each node's receiver still applies its own acceptance filter
and alive-counter policy to that result and counts exactly as if it had checked the frame alone.
The 1 kHz part of all nodes runs vectorised in ``NodeHardware``.

Coupling with the plant (which owns the chambers)::

    for each plant step:
        for msg in frames received from the bus: bank.receive(msg)
        mdot = bank.advance(dt, chamber_gauge_pa)    # kg/s into each chamber, mean over the step
        plant integrates dp/dt = (R T mdot - p_abs dV/dt) / V   (see node_emulator.chamber)
        for msg in bank.drain(): bus.send(msg)

Bench-side fault injection (``inject_*``, ``set_supply_kpa``) changes the emulated hardware, never the
firmware's logic; the firmware has to detect the fault itself, as on the real arm.
"""

from __future__ import annotations

import math

import can
import numpy as np

from dbc.names import NodeState
from dbc.protocol import Protocol, load_protocol
from node_emulator.config import NodeConfig, load_config
from node_emulator.firmware import NodeFirmware
from node_emulator.hardware import NodeHardware, warm_up
from umarm_errors import UmarmError


class NodeBankError(UmarmError):
    """A bench-side request that cannot be honoured (unknown node, bad pressure array)."""


class NodeBank:
    """24 independent node firmwares over one vectorised hardware layer, one frame inbox, one outbox."""

    def __init__(self, cfg: NodeConfig | None = None, protocol: Protocol | None = None) -> None:
        self.cfg = cfg or load_config()
        self.protocol = protocol or load_protocol()
        self._check = self.protocol.frame_checker.check
        warm_up()  # the compiled tick loop loaded now, not inside the first plant step
        self.hardware = NodeHardware(self.cfg)
        self.n = self.hardware.n
        self.time = 0.0
        self._outbox: list[tuple[int, can.Message]] = []  # (position of the sender, frame)
        self.nodes = [NodeFirmware(nn, self.cfg, self.protocol, self.hardware, self._outbox)
                      for nn in range(1, self.n + 1)]
        self.node_ids = np.arange(1, self.n + 1)  # bench: the ID each position is set to (power-on)
        self._route()
        self._next_event = np.array([node.next_event_local for node in self.nodes])
        self.offline = np.zeros(self.n, dtype=bool)  # bench: neither receives nor gets frames out
        self.powered = np.ones(self.n, dtype=bool)  # bench: power switched off = firmware halted
        self.undelivered = np.zeros(self.n, dtype=np.int64)  # frames a silent node did not receive
        self.discarded = np.zeros(self.n, dtype=np.int64)  # frames a silent node queued, never sent
        self._silent = np.zeros(self.n, dtype=bool)
        self._any_silent = False
        self._local: list[float] = []
        self._local_at = float("nan")
        self.unrouted = 0  # frames no node's acceptance filter passes (extended IDs, foreign IDs)

    def _route(self) -> None:
        """Frame ID -> the nodes whose acceptance filter passes it (two, for one ID set on two nodes)."""
        routes: dict[int, list[NodeFirmware]] = {}
        for node in self.nodes:
            for fid in node.accept_ids:
                routes.setdefault(fid, []).append(node)
        self._routes = {fid: tuple(nodes) for fid, nodes in routes.items()}

    # -- bus side ------------------------------------------------------------------------------------
    def receive(self, msg: can.Message) -> None:
        """Deliver one received frame, at the bank's current time, to the nodes that accept its ID."""
        if msg.is_error_frame:
            targets = self.nodes  # an error frame is seen by every controller on the bus
        elif msg.is_extended_id:
            targets = ()
        else:
            targets = self._routes.get(msg.arbitration_id, ())
        if not targets:
            self.unrouted += 1
            return
        t = self.time
        if self._local_at != t:  # every frame between two steps shares one set of local times
            self._local = self.hardware.clocks.local_time(t).tolist()
            self._local_at = t
        local = self._local
        next_event = self._next_event
        silent = self._silent if self._any_silent else None
        # Frame type, DLC, CRC, decode and ranges depend on the frame alone: check them once here, not
        # in each of the up to 24 receivers; each node still runs its own counter policy and counts.
        checked = None if msg.is_error_frame else self._check(msg)
        for node in targets:
            i = node.i
            if silent is not None and silent[i]:
                self.undelivered[i] += 1
                continue
            node.on_frame(msg, local[i], t, checked)
            next_event[i] = node.next_event_local

    def drain(self) -> list[can.Message]:
        """The frames the nodes sent since the last call, in the order they were queued."""
        box = self._outbox
        if self._any_silent:
            out = []
            for i, msg in box:
                if self._silent[i]:
                    self.discarded[i] += 1
                else:
                    out.append(msg)
        else:
            out = [msg for _, msg in box]
        box.clear()
        return out

    # -- plant side ----------------------------------------------------------------------------------
    def advance(self, dt: float, chamber_gauge_pa: np.ndarray) -> np.ndarray:
        """Advance every node by ``dt`` seconds at the given chamber pressures; return valve mass flows.

        Returns kg/s into each chamber (shape (24,)), the time average over the step.
        """
        p = np.asarray(chamber_gauge_pa, dtype=float)
        if p.shape != (self.n,) or not math.isfinite(p.sum()):  # one reduction: NaN/inf anywhere
            raise NodeBankError(f"chamber_gauge_pa must be {self.n} finite gauge pressures in Pa, "
                             f"got shape {p.shape}")
        if not math.isfinite(dt) or dt < 0:  # math, not numpy: a scalar check on every plant step
            raise NodeBankError(f"dt must be a finite time step >= 0 s, got {dt!r}")
        hw = self.hardware
        mdot = hw.advance(self.time, dt, p)
        self.time += dt
        t = self.time
        changed = hw.detected != hw.reported
        local = hw.clocks.local_time(t)
        due = (local >= self._next_event) | changed
        if np.count_nonzero(due):
            for i in np.flatnonzero(due):
                node = self.nodes[i]
                if not self.powered[i]:  # firmware halted: nothing runs until power_on
                    hw.reported[i] = hw.detected[i]
                    self._next_event[i] = np.inf
                    continue
                if changed[i]:
                    hw.reported[i] = hw.detected[i]
                    node.on_hardware(int(hw.detected[i]), float(local[i]), t)
                if local[i] >= node.next_event_local:
                    node.on_time(float(local[i]), t)
                self._next_event[i] = node.next_event_local
        return mdot

    # -- views ---------------------------------------------------------------------------------------
    @property
    def states(self) -> list[NodeState]:
        return [node.state for node in self.nodes]

    @property
    def measured_kpa(self) -> np.ndarray:
        return self.hardware.sensor.measured_kpa.copy()

    @property
    def targets_kpa(self) -> np.ndarray:
        """What each regulator is regulating to now (only meaningful where the mode is REGULATE)."""
        return self.hardware.regulator.target_kpa.copy()

    @property
    def valve_commands(self) -> np.ndarray:
        return self.hardware.regulator.command.copy()

    def node(self, nn: int) -> NodeFirmware:
        if not 1 <= nn <= self.n:
            raise NodeBankError(f"node number {nn!r} outside 1..{self.n}")
        return self.nodes[nn - 1]

    # -- bench fault injection -------------------------------------------------------------------------
    def isolate(self, nn: int, offline: bool = True) -> None:
        """Cut node ``nn`` off the bus (dropout, bus-off): it receives nothing and what it queues is
        discarded, while its firmware keeps running (so its watchdog has to act)."""
        self.offline[self.node(nn).i] = bool(offline)
        self._update_silent()

    def cut_power(self, nn: int) -> None:
        """Node ``nn`` loses power: silent, firmware halted, valve de-energised (closed)."""
        node = self.node(nn)
        self.powered[node.i] = False
        node.halt()
        self._next_event[node.i] = np.inf
        self._update_silent()

    def restore_power(self, nn: int) -> None:
        """Node ``nn`` gets power back: the firmware restarts in BOOT with fresh receiver state and
        alive counters at 0, as after a real power loss."""
        node = self.node(nn)
        if self.powered[node.i]:
            return
        self.powered[node.i] = True
        self._update_silent()
        if self.node_ids[node.i] != node.nn:  # its ID was changed while it had no power
            self._boot_with_id(node.i)
            return
        node.reboot(self.hardware.clocks.local_time_of(node.i, self.time), self.time)
        self._next_event[node.i] = node.next_event_local

    def set_node_id(self, nn: int, node_id: int) -> None:
        """Node ``nn`` (its place on the arm: valve, sensor, muscle tube) is set to answer as ``node_id``
        (a DIP switch or flash ID set wrong; ``node_id == nn`` sets it right again). The firmware reads
        its ID at power-on: a powered node restarts in BOOT with it now, as after switching the ID and
        power cycling; an unpowered one takes it at ``restore_power``. Two nodes with one ID then both
        accept that ID's frames and both send its frames; the ID they left is silent."""
        if not 1 <= node_id <= self.n:
            raise NodeBankError(f"node ID {node_id!r} outside 1..{self.n}")
        i = self.node(nn).i
        self.node_ids[i] = node_id
        if self.powered[i]:
            self._boot_with_id(i)

    def _boot_with_id(self, i: int) -> None:
        """Position ``i``'s firmware powered on now with the ID it is set to. What its controller had
        queued and not yet sent is gone with the reset (an empty transmit buffer after power-on)."""
        self._outbox[:] = [entry for entry in self._outbox if entry[0] != i]
        node = NodeFirmware(int(self.node_ids[i]), self.cfg, self.protocol, self.hardware, self._outbox,
                            position=i, t=self.time)
        self.nodes[i] = node
        self._route()
        self._next_event[i] = node.next_event_local

    def _update_silent(self) -> None:
        self._silent = self.offline | ~self.powered
        self._any_silent = bool(self._silent.any())

    def inject_sensor_fault(self, nn: int, rail_fraction: float | None = 0.0,
                            offset_kpa: float = 0.0) -> None:
        """Force node ``nn``'s sensor output to a rail fraction (0 open wire, 1 short; None = healthy)
        and/or add a calibration offset."""
        self.hardware.sensor.force(self.node(nn).i, rail_fraction, offset_kpa)

    def inject_sensor_inverted(self, nn: int, inverted: bool = True) -> None:
        """Node ``nn``'s sensor reads minus the chamber pressure (the bench's ``sensor_inverted``)."""
        self.hardware.sensor.set_inverted(self.node(nn).i, inverted)

    def inject_valve_stuck(self, nn: int, stuck: bool = True) -> None:
        """Freeze (or free) node ``nn``'s valve spool where it is."""
        self.hardware.valve.stuck[self.node(nn).i] = bool(stuck)

    def inject_leak(self, nn: int, conductance_l_s_bar: float) -> None:
        """Node ``nn``'s chamber leaks to atmosphere through this sonic conductance, dm^3/(s bar)."""
        if not math.isfinite(conductance_l_s_bar) or conductance_l_s_bar < 0:
            raise NodeBankError(f"leak conductance must be a finite number >= 0 dm^3/(s bar), "
                             f"got {conductance_l_s_bar!r}")
        self.hardware.set_leak(self.node(nn).i, conductance_l_s_bar)

    def set_supply_kpa(self, kpa: float, nn: int | None = None) -> None:
        """Change the supply gauge pressure of one node (or of all with ``nn=None``)."""
        if not np.isfinite(kpa) or kpa < 0:
            raise NodeBankError(f"supply pressure must be a finite gauge pressure >= 0 kPa, got {kpa!r}")
        idx = slice(None) if nn is None else self.node(nn).i
        self.hardware.supply_gauge_pa[idx] = kpa * 1e3
