"""One valve node's event-rate firmware: CAN identity, acceptance filter, state machine, watchdog, faults.

Each ``NodeFirmware`` is one node's independent firmware: its own receiver (alive-counter state and
rejection counters), its own senders (alive counters), its own timers measured on its own drifting
clock. What runs at 1 kHz (sensor, regulator, valve) lives vectorised in ``NodeHardware``; this
object only writes that node's entry of the regulator's mode and target arrays, so whatever arrives
on the bus, the regulator only ever sees a target inside the node's limits (``NodeConfig.limits_of``:
its muscle's limits from the arm description when the bank was built for an arm, else
``[limits.min_kpa, limits.max_kpa]``).

State machine (docs/node_emulator.md has the diagram)::

    BOOT --boot.duration_s--> PRE_OPERATIONAL --NMT START--> OPERATIONAL
    OPERATIONAL --NMT STOP--> PRE_OPERATIONAL
    PRE_OPERATIONAL/OPERATIONAL --NMT ENTER_SAFE | HOST_ESTOP | watchdog safe--> SAFE
    SAFE --NMT START--> OPERATIONAL                   (only an explicit host command; RESET reboots)
    any --latched hardware fault--> FAULT (vent);  any --NMT RESET--> BOOT
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import can

from dbc.names import (
    ESTOP,
    IDENTIFY,
    NMT,
    PRESSURE_MAX_KPA,
    PROTOCOL_VERSION,
    SYNC,
    EmcyErrorCode,
    FaultFlag,
    NmtCommand,
    NodeState,
    emcy_name,
    heartbeat_name,
    identity_name,
    muscle_slot,
    status_name,
)
from node_emulator.fault_bits import (
    E2E_ERRORS,
    LATCHED,
    SUPPLY_LOW,
    TARGET_CLAMPED,
    WATCHDOG_HOLD,
    WATCHDOG_SAFE,
)
from node_emulator.regulator import CLOSED, REGULATE, VENT

if TYPE_CHECKING:
    from dbc.protocol import Protocol
    from dbc.receiver import FrameCheck
    from node_emulator.config import NodeConfig
    from node_emulator.hardware import NodeHardware

# Hardware faults that clear by themselves when the monitor no longer sees them.
SELF_CLEARING_HW = SUPPLY_LOW
HW_BITS = LATCHED | SELF_CLEARING_HW
# (bit, EMCY error code) in bit order: the EMCY of each newly set bit.
EMCY_CODES: tuple[tuple[int, EmcyErrorCode], ...] = tuple((int(f), EmcyErrorCode[f.name]) for f in FaultFlag)
NEVER = float("inf")
BOOT = NodeState.BOOT
OPERATIONAL = NodeState.OPERATIONAL


class NodeFirmware:
    """Firmware of valve node ``nn`` (1..24); frames in via ``on_frame``, frames out to ``outbox`` as
    (position, frame).

    ``nn`` is the node's CAN identity (its DIP switches or flash ID): the frames it accepts and sends,
    its target slot, its limits, the NMT node ID it obeys. ``position`` (0..23, default ``nn - 1``) is
    where it sits on the arm: the valve, sensor and clock it drives in ``NodeHardware``. The two differ
    only on a miswired arm (``miswired`` mode ``node_id`` on the bench: a node set to another's ID).
    """

    def __init__(self, nn: int, cfg: NodeConfig, proto: Protocol, hw: NodeHardware,
                 outbox: list[tuple[int, can.Message]], position: int | None = None,
                 t: float = 0.0) -> None:
        self.nn = nn
        self.i = nn - 1 if position is None else position
        self.cfg = cfg
        self.hw = hw
        self.outbox = outbox
        self.targets_message, self.target_signal = muscle_slot(nn - 1)
        self._proto = proto
        # The config is frozen: the per-frame path reads these plain attributes, not attribute chains.
        # This node's clamp: its muscle's limits from the arm description, else the [limits] defaults.
        self._min_kpa, self._max_kpa = cfg.limits_of(nn)
        self._hold_after_s, self._safe_after_s = cfg.watchdog.hold_after_s, cfg.watchdog.safe_after_s
        self._accept = (ESTOP, NMT, SYNC, IDENTIFY, self.targets_message)
        self.accept_ids: frozenset[int] = frozenset(proto.message(name).frame_id for name in self._accept)
        self.tx_ids: frozenset[int] = frozenset(
            proto.message(name(nn)).frame_id for name in (status_name, heartbeat_name, emcy_name,
                                                          identity_name))
        self._new_comms()
        pressure = proto.message(status_name(nn)).get_signal_by_name("pressure")
        self._status_max_kpa = float(pressure.maximum) if pressure.maximum is not None else PRESSURE_MAX_KPA
        # the EMCY inhibit time the bus budget assumes (the DBC's GenMsgDelayTime); 0 if it gives none
        self.emcy_inhibit_s = proto.min_interval_s(emcy_name(nn)) or 0.0
        self.sent: dict[str, int] = {"status": 0, "heartbeat": 0, "emcy": 0, "status_fallback": 0,
                                     "identity": 0}
        ident = cfg.identity
        self._identity_values = {"protocol": PROTOCOL_VERSION, "firmware_major": ident.firmware_major,
                                 "firmware_minor": ident.firmware_minor}
        # a SYNC this long overdue and the status goes out anyway, once ([sync] in node_params.toml)
        self._sync_fallback_s = cfg.sync.status_fallback_after_periods * (proto.period_s(SYNC) or 0.0)
        # (local time, from, to, why), the most recent transitions: what a debugger looks at first.
        self.transitions: deque[tuple[float, NodeState, NodeState, str]] = deque(maxlen=256)
        self._power_on(hw.clocks.local_time_of(self.i, t), t)  # powered on at bench time t

    # -- lifecycle -----------------------------------------------------------------------------------
    def _new_comms(self) -> None:
        """A fresh receiver (counters and counter references) and senders with alive counters at 0."""
        proto, nn = self._proto, self.nn
        self.rx = proto.receiver(accept=self._accept)
        self._rejected_seen = 0
        self._status_tx = proto.sender(status_name(nn))
        self._heartbeat_tx = proto.sender(heartbeat_name(nn))
        self._emcy_tx = proto.sender(emcy_name(nn))
        self._identity_tx = proto.sender(identity_name(nn))

    def halt(self) -> None:
        """Power loss: the firmware stops and the valve solenoids de-energise (valve closed)."""
        self._set_mode(CLOSED)

    def reboot(self, local: float, t: float) -> None:
        """Power back: RAM is gone, so receiver state and alive counters start afresh; then BOOT."""
        self._new_comms()
        self.transitions.append((local, self.state, NodeState.BOOT, "power on"))
        self._power_on(local, t)

    def _power_on(self, local: float, t: float) -> None:
        """Power-on and NMT RESET: firmware state cleared, BOOT, boot-up heartbeat (CANopen style)."""
        self.state = NodeState.BOOT
        self.flags = 0  # FaultFlag bits
        self.hw.reset_node(self.i)
        self.last_target_kpa: float | None = None
        self.last_target_local = -NEVER
        self.boot_done_local = local + self.cfg.boot.duration_s
        self.next_heartbeat_local = local
        self.e2e_clear_local = NEVER
        self._emcy_pending: deque[EmcyErrorCode] = deque(maxlen=len(FaultFlag))
        self._emcy_allowed_local = local  # CANopen EMCY inhibit: earliest time of the next EMCY
        self._local = local
        self._watchdog_hold_local = NEVER
        self._watchdog_safe_local = NEVER  # the valve: closed by hw.reset_node above
        self._sync_fallback_local = NEVER  # armed by each SYNC
        self._heartbeat(local, t)

    @property
    def next_event_local(self) -> float:
        """Local time of this node's next timer (boot end, heartbeat, watchdog, e2e flag clear)."""
        # Plain comparisons instead of min(): the bank reads this after every frame of every node.
        nxt = self.next_heartbeat_local
        if self._sync_fallback_local < nxt:
            nxt = self._sync_fallback_local
        if self.e2e_clear_local < nxt:
            nxt = self.e2e_clear_local
        if self._emcy_pending and self._emcy_allowed_local < nxt:
            nxt = self._emcy_allowed_local
        state = self.state
        if state == BOOT:
            if self.boot_done_local < nxt:
                nxt = self.boot_done_local
        elif state == OPERATIONAL:
            if self._watchdog_hold_local < nxt:
                nxt = self._watchdog_hold_local
            if self._watchdog_safe_local < nxt:
                nxt = self._watchdog_safe_local
        return nxt

    def on_time(self, local: float, t: float) -> None:
        """Run every timer that expired by local time ``local`` (global time ``t`` stamps frames)."""
        self._local = local
        if self.state == NodeState.BOOT and local >= self.boot_done_local:
            if self.flags & LATCHED:  # the self-test found a hardware fault
                self._enter(NodeState.FAULT, local, f"self-test: {FaultFlag(self.flags & LATCHED)!r}")
            else:
                self._enter(NodeState.PRE_OPERATIONAL, local, "boot complete")
        if self.state == NodeState.OPERATIONAL:
            if local >= self._watchdog_safe_local:
                self._raise(WATCHDOG_SAFE, t)
                self._enter(NodeState.SAFE, local, "watchdog: no valid target")
            elif local >= self._watchdog_hold_local:
                self._watchdog_hold_local = NEVER
                self._raise(WATCHDOG_HOLD, t)  # the regulator keeps the last target
        if local >= self.e2e_clear_local:
            self.e2e_clear_local = NEVER
            self.flags &= ~E2E_ERRORS
        if local >= self.next_heartbeat_local:
            self._heartbeat(local, t)
        if local >= self._sync_fallback_local:  # the SYNC that was due did not come: answer it anyway
            self._sync_fallback_local = NEVER
            if self.state != BOOT:
                self._status(t)
                self.sent["status_fallback"] += 1
        if self._emcy_pending and local >= self._emcy_allowed_local:
            self._emcy(self._emcy_pending.popleft(), t)

    def on_hardware(self, detected: int, local: float, t: float) -> None:
        """The hardware monitors' bits changed: raise new faults, clear self-clearing ones."""
        self._local = local
        bits = int(detected) & HW_BITS
        if not bits & SELF_CLEARING_HW:
            self.flags &= ~SELF_CLEARING_HW
        self._raise(bits, t)
        if self.flags & LATCHED and self.state not in (NodeState.FAULT, NodeState.BOOT):
            self._enter(NodeState.FAULT, local, f"hardware fault {FaultFlag(self.flags & LATCHED)!r}")

    # -- frames in -------------------------------------------------------------------------------
    def on_frame(self, msg: can.Message, local: float, t: float, checked: FrameCheck | None = None) -> None:
        """Check one frame through this node's receiver and act on it (never raises on bad input).

        ``checked``: the frame-intrinsic checks of ``msg`` already run once by the bank for every node
        (see ``dbc.receiver.FrameCheck``); this node's receiver still applies its own acceptance
        filter, alive-counter policy and counts.
        """
        self._local = local
        rx = self.rx
        frame = rx.receive(msg, checked)
        if frame is None:
            if rx.rejected_total != self._rejected_seen:  # dropped by a check, not filtered
                self._rejected_seen = rx.rejected_total
                self._raise(E2E_ERRORS, t)
                self.e2e_clear_local = local + self.cfg.faults.e2e_clear_after_s
            return
        if self.state == BOOT:
            return  # the self-test is running: frames are checked and counted, not acted on
        kind = frame.kind
        if kind == "HOST_SYNC":
            self._status(t)
            if self._sync_fallback_s > 0:
                self._sync_fallback_local = local + self._sync_fallback_s
        elif kind == "HOST_TARGETS":
            self._on_target(float(frame.signals[self.target_signal]), local, t)
        elif kind == "HOST_NMT":
            node_id = int(frame.signals["node_id"])
            if node_id in (0, self.nn):
                self._on_nmt(NmtCommand(int(frame.signals["command"])), local, t)
        elif kind == "HOST_IDENTIFY":
            if int(frame.signals["node_id"]) in (0, self.nn):
                self._identity(t)
        elif kind == "HOST_ESTOP" and self.state in (NodeState.PRE_OPERATIONAL, NodeState.OPERATIONAL):
            self._enter(NodeState.SAFE, local, f"HOST_ESTOP reason {int(frame.signals['reason'])}")

    def _on_target(self, value_kpa: float, local: float, t: float) -> None:
        clamped = min(max(value_kpa, self._min_kpa), self._max_kpa)
        if clamped != value_kpa:
            self._raise(TARGET_CLAMPED, t)
        else:
            self.flags &= ~TARGET_CLAMPED
        self.last_target_kpa = clamped
        self.last_target_local = local
        if self.state == OPERATIONAL:
            self.flags &= ~WATCHDOG_HOLD
            self._watchdog_hold_local = local + self._hold_after_s  # _arm_watchdog(local), inlined
            self._watchdog_safe_local = local + self._safe_after_s
            self.hw.regulator.target_kpa[self.i] = clamped

    def _on_nmt(self, cmd: NmtCommand, local: float, t: float) -> None:
        s = self.state
        if cmd == NmtCommand.RESET:
            self.transitions.append((local, s, NodeState.BOOT, "NMT RESET"))
            self.rx.forget()
            self._power_on(local, t)
        elif s == NodeState.FAULT:
            return  # only RESET leaves FAULT
        elif cmd == NmtCommand.START and s in (NodeState.PRE_OPERATIONAL, NodeState.SAFE):
            self._enter(NodeState.OPERATIONAL, local, "NMT START")
        elif cmd == NmtCommand.STOP and s == NodeState.OPERATIONAL:
            self._enter(NodeState.PRE_OPERATIONAL, local, "NMT STOP")
        elif cmd == NmtCommand.ENTER_SAFE and s in (NodeState.PRE_OPERATIONAL, NodeState.OPERATIONAL):
            self._enter(NodeState.SAFE, local, "NMT ENTER_SAFE")

    # -- state ---------------------------------------------------------------------------------------
    def _enter(self, new: NodeState, local: float, why: str) -> None:
        old = self.state
        if new == old:
            return
        self.transitions.append((local, old, new, why))
        self.state = new
        reg = self.hw.regulator
        if old == NodeState.SAFE:
            self.flags &= ~WATCHDOG_SAFE
        self._watchdog_hold_local = self._watchdog_safe_local = NEVER
        if new == NodeState.OPERATIONAL:
            # A target received within the hold time is current; otherwise hold what the chamber has.
            fresh = (self.last_target_kpa is not None
                     and local - self.last_target_local < self._hold_after_s)
            if fresh:
                target = self.last_target_kpa
            else:
                measured = float(self.hw.sensor.measured_kpa[self.i])
                target = min(max(measured, self._min_kpa), self._max_kpa)
            reg.target_kpa[self.i] = target
            self.flags &= ~WATCHDOG_HOLD
            self._arm_watchdog(self.last_target_local if fresh else local)
            self._set_mode(REGULATE)
        elif new == NodeState.SAFE:
            reg.target_kpa[self.i] = self.cfg.watchdog.safe_pressure_kpa
            self._set_mode(REGULATE)
        elif new == NodeState.FAULT:
            self._set_mode(VENT)
        else:
            self._set_mode(CLOSED)

    def _arm_watchdog(self, since_local: float) -> None:
        self._watchdog_hold_local = since_local + self._hold_after_s
        self._watchdog_safe_local = since_local + self._safe_after_s

    def _set_mode(self, mode: int) -> None:
        self.hw.regulator.set_mode(self.i, mode)

    def _raise(self, bits: int, t: float) -> None:
        """Set fault bits; one EMCY per bit that was not set before."""
        new = bits & ~self.flags
        self.flags |= bits
        if not new:
            return
        for bit, code in EMCY_CODES:
            if bit & new:
                if not self._emcy_pending and self._local >= self._emcy_allowed_local:
                    self._emcy(code, t)
                else:  # inside the inhibit time: queued, sent when it expires
                    self._emcy_pending.append(code)

    # -- frames out ----------------------------------------------------------------------------------
    def _status(self, t: float) -> None:
        measured, command = self.hw.snapshot()
        pressure = measured[self.i]
        pressure = 0.0 if pressure < 0.0 else (self._status_max_kpa if pressure > self._status_max_kpa
                                               else pressure)
        valve = command[self.i]
        valve = -1.0 if valve < -1.0 else (1.0 if valve > 1.0 else valve)
        self.outbox.append((self.i, self._status_tx._encode_trusted(
            {"pressure": pressure, "valve_cmd": valve, "state": int(self.state),
             "fault": 1 if self.flags else 0}, t)))
        self.sent["status"] += 1

    def _heartbeat(self, local: float, t: float) -> None:
        self.outbox.append((self.i, self._heartbeat_tx.encode(
            {"state": int(self.state), "fault_flags": int(self.flags)}, t)))
        self.sent["heartbeat"] += 1
        period = self.cfg.heartbeat.period_s
        self.next_heartbeat_local = max(self.next_heartbeat_local + period, local)

    def _identity(self, t: float) -> None:
        """The answer to HOST_IDENTIFY: in every state after BOOT, as CANopen LSS answers in any NMT state
        (commissioning asks before it starts the nodes)."""
        self.outbox.append((self.i, self._identity_tx.encode(self._identity_values, t)))
        self.sent["identity"] += 1

    def _emcy(self, code: EmcyErrorCode, t: float) -> None:
        self.outbox.append((self.i, self._emcy_tx.encode({"error_code": int(code),
                                                          "fault_flags": int(self.flags)}, t)))
        self.sent["emcy"] += 1
        self._emcy_allowed_local = self._local + self.emcy_inhibit_s

