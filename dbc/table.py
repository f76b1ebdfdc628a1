"""The protocol table: every fact of the umarm CAN protocol, once (docs/CONVENTIONS.md, CAN table).

Why one table: the protocol's counts, value tables, DLCs, bit lengths, limits and rates used to be typed
in three places (the DBC generator, ``dbc.names`` and ``dbc.schema``), and a change had to be made in all
three. Now ``tools/gen_dbc.py`` renders this table into ``dbc/umarm.dbc`` (the file everything loads at
run time through cantools), ``dbc.names`` takes its counts and enums from here and ``dbc.schema`` its
required DLCs and bit lengths. ``tests/protocol/test_dbc_file.py`` checks that the committed DBC equals
the rendering of this table, so the table and the DBC cannot drift.

Pure data and stdlib only (no cantools): ``dbc.names`` imports it, and ``umarm host --help`` must not pay
for parsing a DBC. Layout rules (every message): ``crc`` is byte 0 (bits 0..7), ``alive`` bits 8..11,
payload signals from bit 12 upwards, all little-endian (Intel). A byte-aligned CRC lets the receiver zero
it with a mask derived from cantools instead of re-encoding.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum, IntFlag

N_NODES = 24
N_TARGET_FRAMES = 5
TARGETS_PER_FRAME = 5
TARGET_SIGNALS: tuple[str, ...] = tuple(f"target_{letter}" for letter in "abcde"[:TARGETS_PER_FRAME])
CONTROL_RATE_HZ = 150.0  # the DBC's UmarmControlRateHz: the host's control rate and every cyclic period
CONTROL_PERIOD_MS = round(1000.0 / CONTROL_RATE_HZ, 3)
BITRATE = 1_000_000  # the DBC's Baudrate
# Pressures on the bus (targets and status): 10 bit at 0.5 kPa, so 0 .. 511.5 kPa gauge. Every limit a
# configuration checks against "the bus range" is this one.
PRESSURE_BITS = 10
PRESSURE_SCALE_KPA = 0.5
PRESSURE_MAX_KPA = ((1 << PRESSURE_BITS) - 1) * PRESSURE_SCALE_KPA
# E2E MaxDeltaCounter (AUTOSAR E2E Profile 1/11): the largest alive-counter step a receiver still takes
# as fresh, the frames in between counted as lost (OK_SOME_LOST). Cyclic messages: two lost in a row
# and the third still accepted -- three missing is the 3-cycle liveness rule's to judge, not a reason
# to throw away the frame that did arrive. Event messages (e-stop, NMT, EMCY): any forward step, so a
# lost e-stop never makes the receiver refuse the next one; only a repeat (step 0) or a step back
# (15) is refused.
CYCLIC_MAX_DELTA = 3
EVENT_MAX_DELTA = 14
# E2E state machine (AUTOSAR E2E-SM style), the part every receiver applies the same way: CRC failures
# counted per sending node, cumulative over a run (the window is the run), after which the receiver
# treats that node as faulted (the host: the node counts as bad for the supervision policy). A protocol
# property, not one side's setting: it is what the sender's CRC protection is judged against.
E2E_MAX_CRC_ERRORS_PER_NODE = 10

# The protocol's version: the DBC's VERSION "umarm-N" and the ``protocol`` every node reports in its
# NODE_IDENTITY_nn. 2 added HOST_IDENTIFY / NODE_IDENTITY_nn (commissioning reads firmware and protocol).
PROTOCOL_VERSION = 2
ESTOP = "HOST_ESTOP"
NMT = "HOST_NMT"
SYNC = "HOST_SYNC"
IDENTIFY = "HOST_IDENTIFY"
# HOST_IDENTIFY (and so each answer) at most this often. Why 4 bytes and no serial number: the answer
# is the lowest-priority node frame, so its length is the blocking every per-cycle frame's worst case
# carries; at 8 bytes (135 bits, with a 24-bit serial) the highest control rate with 1 ms of jitter fell
# from 151.1 Hz to 150.0 Hz (`umarm bus-report --jitter-ms 1`), at 4 bytes (95 bits) it is 150.9 Hz.
IDENTITY_INTERVAL_MS = 2000
VALVES = [f"VALVE_{nn:02d}" for nn in range(1, N_NODES + 1)]


# -- value tables: the enums code uses are the DBC's VAL_TABLE_s (rendered from these classes) ----------
class NodeState(IntEnum):
    """CANopen-like node state (value table ``NodeState``)."""

    BOOT = 0
    PRE_OPERATIONAL = 1
    OPERATIONAL = 2
    SAFE = 3
    FAULT = 4


class NmtCommand(IntEnum):
    """HOST_NMT ``command`` (value table ``NmtCommand``); ``node_id`` 0 addresses every node."""

    START = 1
    STOP = 2
    RESET = 3
    ENTER_SAFE = 4


class EstopReason(IntEnum):
    """HOST_ESTOP ``reason`` (value table ``EstopReason``)."""

    UNSPECIFIED = 0
    OPERATOR = 1
    SUPERVISION = 2
    HOST_FAULT = 3
    COMM_LOSS = 4


class FaultFlag(IntFlag):
    """Bits of ``fault_flags`` (heartbeat and EMCY); the status frame only carries ``fault`` = any set."""

    OVERPRESSURE = 1 << 0
    SENSOR_FAULT = 1 << 1
    WATCHDOG_HOLD = 1 << 2
    WATCHDOG_SAFE = 1 << 3
    VALVE_FAULT = 1 << 4
    SUPPLY_LOW = 1 << 5
    E2E_ERRORS = 1 << 6
    TARGET_CLAMPED = 1 << 7


class EmcyErrorCode(IntEnum):
    """NODE_EMCY_nn ``error_code`` (value table ``EmcyErrorCode``): the fault that just appeared.

    Codes 1..8 are fault flag bits 0..7 plus one, by the same names (``tests/protocol`` checks it)."""

    NO_ERROR = 0
    OVERPRESSURE = 1
    SENSOR_FAULT = 2
    WATCHDOG_HOLD = 3
    WATCHDOG_SAFE = 4
    VALVE_FAULT = 5
    SUPPLY_LOW = 6
    E2E_ERRORS = 7
    TARGET_CLAMPED = 8
    INTERNAL = 9


# DBC value-table name -> the enum it is (the VAL_TABLE_ and VAL_ lines are rendered from these).
VALUE_TABLES: dict[str, type[IntEnum]] = {
    "NodeState": NodeState,
    "NmtCommand": NmtCommand,
    "EstopReason": EstopReason,
    "EmcyErrorCode": EmcyErrorCode,
}
FAULT_BITS = ", ".join(str(f.name).lower() for f in FaultFlag)  # for the DBC comments: "overpressure, ..."


# -- messages ----------------------------------------------------------------------------------------
@dataclass
class Sig:
    name: str
    start: int
    length: int
    signed: bool = False
    scale: float = 1.0
    offset: float = 0.0
    minimum: float = 0.0
    maximum: float | None = None  # None: the full raw range
    unit: str = ""
    choices: str | None = None  # value table name (a key of VALUE_TABLES)
    comment: str = ""

    def max_value(self) -> float:
        if self.maximum is not None:
            return self.maximum
        return ((1 << self.length) - 1) * self.scale + self.offset


@dataclass
class Msg:
    frame_id: int
    name: str
    dlc: int
    sender: str
    receivers: list[str]
    signals: list[Sig]
    comment: str
    cycle_ms: float = 0.0  # 0: event-driven
    min_interval_ms: int = 0  # event-driven: minimum inter-arrival time (GenMsgDelayTime)
    control_cycle: bool = False  # period follows the control rate
    e2e: list[Sig] = field(default_factory=list)

    @property
    def e2e_max_delta(self) -> int:
        return CYCLIC_MAX_DELTA if self.cycle_ms > 0 else EVENT_MAX_DELTA


def e2e_signals() -> list[Sig]:
    return [
        Sig("crc", 0, 8, comment="CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) over the 2 frame-ID "
            "bytes (big-endian) and the payload encoded with crc = 0."),
        Sig("alive", 8, 4, comment="Alive counter, +1 mod 16 per sent frame of this message."),
    ]


def _pressure(name: str, start: int, comment: str) -> Sig:
    return Sig(name, start, PRESSURE_BITS, scale=PRESSURE_SCALE_KPA, maximum=PRESSURE_MAX_KPA, unit="kPa",
               comment=comment)


def messages() -> list[Msg]:
    """Every message of the protocol, E2E signals included, in the DBC's order."""
    out: list[Msg] = []
    out.append(Msg(0x000, ESTOP, 2, "HOST", VALVES, [
        Sig("reason", 12, 4, maximum=int(max(EstopReason)), choices="EstopReason",
            comment="Why the host stopped the arm."),
    ], "Emergency stop broadcast at the highest priority: every node vents to its safe pressure and "
       "enters SAFE.", min_interval_ms=20))
    out.append(Msg(0x001, NMT, 3, "HOST", VALVES, [
        Sig("command", 12, 3, minimum=int(min(NmtCommand)), maximum=int(max(NmtCommand)),
            choices="NmtCommand", comment="Node management command."),
        Sig("node_id", 16, 5, maximum=N_NODES, comment="Addressed node nn (1..24); 0 addresses all nodes."),
    ], "Node management (CANopen-like NMT): start, stop, reset, enter-safe; per node or broadcast. SAFE is "
       "left only on START.", min_interval_ms=50))
    out.append(Msg(0x080, SYNC, 8, "HOST", VALVES, [
        Sig("cycle", 16, 16, unit="cycle", comment="Host control-cycle counter, wraps at 65536."),
        Sig("host_time_us", 32, 32, unit="us", comment="Host monotonic time, wraps at 2^32 us."),
    ], "Per-cycle synchronisation: opens each control cycle.", cycle_ms=CONTROL_PERIOD_MS,
        control_cycle=True))
    for nn in range(1, N_NODES + 1):
        out.append(Msg(0x080 + nn, f"NODE_EMCY_{nn:02d}", 4, VALVES[nn - 1], ["HOST"], [
            Sig("error_code", 16, 8, maximum=int(max(EmcyErrorCode)), choices="EmcyErrorCode",
                comment="The new fault (NO_ERROR when faults were cleared)."),
            Sig("fault_flags", 24, 8, comment=f"All fault flags now set, bit 0..7: {FAULT_BITS}."),
        ], f"Emergency message of node {nn:02d}, sent on every new fault (at most once per inhibit time).",
            min_interval_ms=500))
    for k in range(1, N_TARGET_FRAMES + 1):
        first = TARGETS_PER_FRAME * (k - 1)
        muscles = [i for i in range(first, first + TARGETS_PER_FRAME) if i < N_NODES]
        sigs = []
        for slot, name in enumerate(TARGET_SIGNALS):
            i = first + slot
            start = 12 + PRESSURE_BITS * slot
            if i < N_NODES:
                sigs.append(_pressure(name, start,
                                      f"Gauge pressure target of muscle {i} (node VALVE_{i + 1:02d})."))
            else:
                # [0|0] would mean "no limits" to DBC parsers, so the unused slot keeps the full range.
                sigs.append(_pressure(name, start, "Unused slot: sent as 0, ignored by every node."))
        out.append(Msg(0x0FF + k, f"HOST_TARGETS_{k}", 8, "HOST", [VALVES[i] for i in muscles], sigs,
                       f"Pressure targets of muscles {muscles[0]}..{muscles[-1]}, 5 per frame.",
                       cycle_ms=CONTROL_PERIOD_MS, control_cycle=True))
    for nn in range(1, N_NODES + 1):
        out.append(Msg(0x180 + nn, f"NODE_STATUS_{nn:02d}", 4, VALVES[nn - 1], ["HOST"], [
            _pressure("pressure", 12, "Measured gauge pressure."),
            Sig("valve_cmd", 22, 6, signed=True, scale=1 / 31, minimum=-1.0, maximum=1.0, unit="1",
                comment="Proportional valve command: -1 full exhaust, +1 full supply."),
            Sig("state", 28, 3, maximum=int(max(NodeState)), choices="NodeState", comment="Node state."),
            Sig("fault", 31, 1, comment="1 when any fault flag is set (details in heartbeat and EMCY)."),
        ], f"Per-cycle status of node {nn:02d}.", cycle_ms=CONTROL_PERIOD_MS, control_cycle=True))
    for nn in range(1, N_NODES + 1):
        out.append(Msg(0x700 + nn, f"NODE_HEARTBEAT_{nn:02d}", 3, VALVES[nn - 1], ["HOST"], [
            Sig("state", 12, 3, maximum=int(max(NodeState)), choices="NodeState", comment="Node state."),
            Sig("fault_flags", 16, 8, comment=f"Fault flags, bit 0..7: {FAULT_BITS}."),
        ], f"Heartbeat of node {nn:02d} (CANopen-like state).", cycle_ms=100.0))
    for nn in range(1, N_NODES + 1):
        out.append(Msg(0x740 + nn, f"NODE_IDENTITY_{nn:02d}", 4, VALVES[nn - 1], ["HOST"], [
            Sig("protocol", 12, 6, minimum=1, comment="Protocol version the firmware implements (the DBC's "
                "VERSION umarm-N)."),
            Sig("firmware_major", 18, 6, comment="Firmware version, major."),
            Sig("firmware_minor", 24, 8, comment="Firmware version, minor."),
        ], f"Identity of node {nn:02d}: the answer to HOST_IDENTIFY (CANopen LSS inquire-identity style).",
            min_interval_ms=IDENTITY_INTERVAL_MS))
    out.append(Msg(0x7E5, IDENTIFY, 3, "HOST", VALVES, [
        Sig("node_id", 16, 5, maximum=N_NODES, comment="Addressed node nn (1..24); 0 asks all nodes."),
    ], "Identity request (CANopen LSS inquire-identity style; at the LSS master's ID): the addressed "
       "nodes answer with NODE_IDENTITY_nn. Sent by commissioning, never by the control loop.",
        min_interval_ms=IDENTITY_INTERVAL_MS))
    for m in out:
        m.e2e = e2e_signals()
    return out
