"""Generate ``dbc/umarm.dbc`` from the compact message table of docs/CONVENTIONS.md.

The DBC is the committed single source that everything loads at run time; this script exists only
because 80 near-identical messages (24 nodes x 3 node messages) are easy to get wrong by hand. Run
``python -m tools.gen_dbc`` after changing the table below, then commit the regenerated DBC.
``tests/protocol`` checks that the committed file equals this script's output, so the two cannot drift.

Layout rules (every message): ``crc`` is byte 0 (bits 0..7), ``alive`` bits 8..11, payload signals
from bit 12 upwards, all little-endian (Intel). A byte-aligned CRC lets the receiver zero it with a mask
derived from cantools instead of re-encoding.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

N_NODES = 24
N_TARGET_FRAMES = 5
TARGETS_PER_FRAME = 5
CONTROL_RATE_HZ = 150.0
CONTROL_PERIOD_MS = round(1000.0 / CONTROL_RATE_HZ, 3)
BITRATE = 1_000_000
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

VALVES = [f"VALVE_{nn:02d}" for nn in range(1, N_NODES + 1)]

# Value tables (name -> {raw: label}); the Python enums in dbc/names.py are checked against these at load.
NODE_STATE = {0: "BOOT", 1: "PRE_OPERATIONAL", 2: "OPERATIONAL", 3: "SAFE", 4: "FAULT"}
NMT_COMMAND = {1: "START", 2: "STOP", 3: "RESET", 4: "ENTER_SAFE"}
ESTOP_REASON = {0: "UNSPECIFIED", 1: "OPERATOR", 2: "SUPERVISION", 3: "HOST_FAULT", 4: "COMM_LOSS"}
EMCY_ERROR = {
    0: "NO_ERROR",
    1: "OVERPRESSURE",
    2: "SENSOR_FAULT",
    3: "WATCHDOG_HOLD",
    4: "WATCHDOG_SAFE",
    5: "VALVE_FAULT",
    6: "SUPPLY_LOW",
    7: "E2E_ERRORS",
    8: "TARGET_CLAMPED",
    9: "INTERNAL",
}
VALUE_TABLES = {
    "NodeState": NODE_STATE,
    "NmtCommand": NMT_COMMAND,
    "EstopReason": ESTOP_REASON,
    "EmcyErrorCode": EMCY_ERROR,
}
FAULT_BITS = ("overpressure, sensor_fault, watchdog_hold, watchdog_safe, valve_fault, supply_low, "
              "e2e_errors, target_clamped")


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
    choices: str | None = None  # value table name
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


def messages() -> list[Msg]:
    out: list[Msg] = []
    out.append(Msg(0x000, "HOST_ESTOP", 2, "HOST", VALVES, [
        Sig("reason", 12, 4, maximum=4, choices="EstopReason", comment="Why the host stopped the arm."),
    ], "Emergency stop broadcast at the highest priority: every node vents to its safe pressure and "
       "enters SAFE.", min_interval_ms=20))
    out.append(Msg(0x001, "HOST_NMT", 3, "HOST", VALVES, [
        Sig("command", 12, 3, minimum=1, maximum=4, choices="NmtCommand", comment="Node management command."),
        Sig("node_id", 16, 5, maximum=N_NODES, comment="Addressed node nn (1..24); 0 addresses all nodes."),
    ], "Node management (CANopen-like NMT): start, stop, reset, enter-safe; per node or broadcast. SAFE is "
       "left only on START.", min_interval_ms=50))
    out.append(Msg(0x080, "HOST_SYNC", 8, "HOST", VALVES, [
        Sig("cycle", 16, 16, unit="cycle", comment="Host control-cycle counter, wraps at 65536."),
        Sig("host_time_us", 32, 32, unit="us", comment="Host monotonic time, wraps at 2^32 us."),
    ], "Per-cycle synchronisation: opens each control cycle.", cycle_ms=CONTROL_PERIOD_MS,
        control_cycle=True))
    for nn in range(1, N_NODES + 1):
        out.append(Msg(0x080 + nn, f"NODE_EMCY_{nn:02d}", 4, VALVES[nn - 1], ["HOST"], [
            Sig("error_code", 16, 8, maximum=max(EMCY_ERROR), choices="EmcyErrorCode",
                comment="The new fault (NO_ERROR when faults were cleared)."),
            Sig("fault_flags", 24, 8, comment=f"All fault flags now set, bit 0..7: {FAULT_BITS}."),
        ], f"Emergency message of node {nn:02d}, sent on every new fault (at most once per inhibit time).",
            min_interval_ms=500))
    letters = "abcde"
    for k in range(1, N_TARGET_FRAMES + 1):
        first = TARGETS_PER_FRAME * (k - 1)
        muscles = [i for i in range(first, first + TARGETS_PER_FRAME) if i < N_NODES]
        sigs = []
        for slot, letter in enumerate(letters):
            i = first + slot
            if i < N_NODES:
                sigs.append(Sig(f"target_{letter}", 12 + 10 * slot, 10, scale=0.5, maximum=511.5, unit="kPa",
                                comment=f"Gauge pressure target of muscle {i} (node VALVE_{i + 1:02d})."))
            else:
                # [0|0] would mean "no limits" to DBC parsers, so the unused slot keeps the full range.
                sigs.append(Sig(f"target_{letter}", 12 + 10 * slot, 10, scale=0.5, maximum=511.5, unit="kPa",
                                comment="Unused slot: sent as 0, ignored by every node."))
        out.append(Msg(0x0FF + k, f"HOST_TARGETS_{k}", 8, "HOST", [VALVES[i] for i in muscles], sigs,
                       f"Pressure targets of muscles {muscles[0]}..{muscles[-1]}, 5 per frame.",
                       cycle_ms=CONTROL_PERIOD_MS, control_cycle=True))
    for nn in range(1, N_NODES + 1):
        out.append(Msg(0x180 + nn, f"NODE_STATUS_{nn:02d}", 4, VALVES[nn - 1], ["HOST"], [
            Sig("pressure", 12, 10, scale=0.5, maximum=511.5, unit="kPa", comment="Measured gauge pressure."),
            Sig("valve_cmd", 22, 6, signed=True, scale=1 / 31, minimum=-1.0, maximum=1.0, unit="1",
                comment="Proportional valve command: -1 full exhaust, +1 full supply."),
            Sig("state", 28, 3, maximum=max(NODE_STATE), choices="NodeState", comment="Node state."),
            Sig("fault", 31, 1, comment="1 when any fault flag is set (details in heartbeat and EMCY)."),
        ], f"Per-cycle status of node {nn:02d}.", cycle_ms=CONTROL_PERIOD_MS, control_cycle=True))
    for nn in range(1, N_NODES + 1):
        out.append(Msg(0x700 + nn, f"NODE_HEARTBEAT_{nn:02d}", 3, VALVES[nn - 1], ["HOST"], [
            Sig("state", 12, 3, maximum=max(NODE_STATE), choices="NodeState", comment="Node state."),
            Sig("fault_flags", 16, 8, comment=f"Fault flags, bit 0..7: {FAULT_BITS}."),
        ], f"Heartbeat of node {nn:02d} (CANopen-like state).", cycle_ms=100.0))
    for m in out:
        m.e2e = e2e_signals()
    return out


def _num(x: float) -> str:
    """Shortest exact text of a number, so 1/31 survives the round trip through every parser."""
    if float(x).is_integer():
        return str(int(x))
    return repr(float(x))


def _quote(text: str) -> str:
    return '"' + text.replace('"', "'") + '"'


def render() -> str:
    msgs = messages()
    lines = ['VERSION "umarm-1"', "", "", "NS_ :"]
    for kw in ("NS_DESC_", "CM_", "BA_DEF_", "BA_", "VAL_", "BA_DEF_DEF_", "VAL_TABLE_", "BO_TX_BU_"):
        lines.append(f"\t{kw}")
    lines += ["", "BS_:", "", "BU_: HOST " + " ".join(VALVES), ""]
    for tname, table in VALUE_TABLES.items():
        body = " ".join(f'{v} "{label}"' for v, label in sorted(table.items(), reverse=True))
        lines.append(f"VAL_TABLE_ {tname} {body} ;")
    lines.append("")
    for m in msgs:
        lines.append(f"BO_ {m.frame_id} {m.name}: {m.dlc} {m.sender}")
        for s in m.e2e + m.signals:
            sign = "-" if s.signed else "+"
            lines.append(
                f" SG_ {s.name} : {s.start}|{s.length}@1{sign} ({_num(s.scale)},{_num(s.offset)}) "
                f"[{_num(s.minimum)}|{_num(s.max_value())}] {_quote(s.unit)} {','.join(m.receivers)}"
            )
        lines.append("")
    lines.append("")
    lines.append('CM_ "umarm CAN protocol: host <-> 24 valve-embedded nodes. Generated by tools/gen_dbc.py '
                 'from the table in docs/CONVENTIONS.md.";')
    lines.append('CM_ BU_ HOST "Host controller (IK, IC, dual-loop PID, supervision).";')
    for nn, v in enumerate(VALVES, start=1):
        variant = "high-flow" if nn <= 8 else "standard"
        lines.append(f'CM_ BU_ {v} "Valve node {nn:02d}, drives muscle {nn - 1} ({variant} valve).";')
    for m in msgs:
        lines.append(f"CM_ BO_ {m.frame_id} {_quote(m.comment)};")
        for s in m.e2e + m.signals:
            lines.append(f"CM_ SG_ {m.frame_id} {s.name} {_quote(s.comment)};")
    lines += [
        'BA_DEF_  "BusType" STRING ;',
        'BA_DEF_  "Baudrate" INT 10000 1000000;',
        'BA_DEF_  "UmarmControlRateHz" FLOAT 1 10000;',
        'BA_DEF_ BU_  "UmarmNodeNumber" INT 0 24;',
        'BA_DEF_ BO_  "GenMsgSendType" ENUM  "Cyclic","Event";',
        'BA_DEF_ BO_  "GenMsgCycleTime" FLOAT 0 65535;',
        'BA_DEF_ BO_  "GenMsgDelayTime" INT 0 65535;',
        'BA_DEF_ BO_  "UmarmControlCycle" INT 0 1;',
        'BA_DEF_ BO_  "E2EMaxDeltaCounter" INT 1 14;',
        'BA_DEF_  "E2EMaxCrcErrorsPerNode" INT 1 65535;',
        'BA_DEF_DEF_  "BusType" "CAN";',
        f'BA_DEF_DEF_  "Baudrate" {BITRATE};',
        f'BA_DEF_DEF_  "UmarmControlRateHz" {_num(CONTROL_RATE_HZ)};',
        'BA_DEF_DEF_  "UmarmNodeNumber" 0;',
        'BA_DEF_DEF_  "GenMsgSendType" "Cyclic";',
        'BA_DEF_DEF_  "GenMsgCycleTime" 0;',
        'BA_DEF_DEF_  "GenMsgDelayTime" 0;',
        'BA_DEF_DEF_  "UmarmControlCycle" 0;',
        'BA_DEF_DEF_  "E2EMaxDeltaCounter" 1;',
        f'BA_DEF_DEF_  "E2EMaxCrcErrorsPerNode" {E2E_MAX_CRC_ERRORS_PER_NODE};',
        'BA_ "BusType" "CAN";',
        f'BA_ "Baudrate" {BITRATE};',
        f'BA_ "UmarmControlRateHz" {_num(CONTROL_RATE_HZ)};',
        f'BA_ "E2EMaxCrcErrorsPerNode" {E2E_MAX_CRC_ERRORS_PER_NODE};',
    ]
    for nn, v in enumerate(VALVES, start=1):
        lines.append(f'BA_ "UmarmNodeNumber" BU_ {v} {nn};')
    for m in msgs:
        if m.cycle_ms > 0:
            lines.append(f'BA_ "GenMsgSendType" BO_ {m.frame_id} 0;')
            lines.append(f'BA_ "GenMsgCycleTime" BO_ {m.frame_id} {_num(m.cycle_ms)};')
        else:
            lines.append(f'BA_ "GenMsgSendType" BO_ {m.frame_id} 1;')
            lines.append(f'BA_ "GenMsgDelayTime" BO_ {m.frame_id} {m.min_interval_ms};')
        if m.control_cycle:
            lines.append(f'BA_ "UmarmControlCycle" BO_ {m.frame_id} 1;')
        lines.append(f'BA_ "E2EMaxDeltaCounter" BO_ {m.frame_id} {m.e2e_max_delta};')
    for m in msgs:
        for s in m.signals:
            if s.choices:
                table = VALUE_TABLES[s.choices]
                body = " ".join(f'{v} "{label}"' for v, label in sorted(table.items(), reverse=True))
                lines.append(f"VAL_ {m.frame_id} {s.name} {body} ;")
    return "\n".join(lines) + "\n"


DEFAULT_OUT = Path(__file__).resolve().parents[1] / "dbc" / "umarm.dbc"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else DEFAULT_OUT
    out.write_text(render(), encoding="ascii")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
