"""Names and numbers of the protocol that code needs symbolically (docs/CONVENTIONS.md, CAN table).

The DBC is the source of truth; these enums exist so code can say ``NodeState.SAFE`` instead of ``3``.
``dbc.schema`` checks at load time that the DBC's value tables agree with them, so a renumbered DBC fails
at start instead of silently confusing states.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag

N_NODES = 24
N_TARGET_FRAMES = 5
TARGETS_PER_FRAME = 5
TARGET_SIGNALS: tuple[str, ...] = ("target_a", "target_b", "target_c", "target_d", "target_e")

ESTOP = "HOST_ESTOP"
NMT = "HOST_NMT"
SYNC = "HOST_SYNC"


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


class EmcyErrorCode(IntEnum):
    """NODE_EMCY_nn ``error_code`` (value table ``EmcyErrorCode``): the fault that just appeared."""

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



def fault_names(flags: int) -> list[str]:
    """The set bits of a ``fault_flags`` byte by name (``WATCHDOG_HOLD``), lowest bit first.

    Why names: an operator reading ``0x04`` must look up the bit order; the names are the DBC's
    ``EmcyErrorCode`` value-table names (``node_emulator.firmware`` maps each bit to its code by name)."""
    return [f.name for f in FaultFlag if int(flags) & int(f) and f.name is not None]


def describe_flags(flags: int) -> str:
    """``fault_flags`` for a log line: ``"WATCHDOG_HOLD, TARGET_CLAMPED"``, or ``"none"``."""
    return ", ".join(fault_names(flags)) or "none"


def emcy_code_name(code: int) -> str:
    """An EMCY ``error_code`` by its value-table name, ``UNKNOWN(n)`` for a value outside the table."""
    try:
        return EmcyErrorCode(int(code)).name
    except ValueError:
        return f"UNKNOWN({int(code)})"

# The value tables the DBC must carry, signal by signal (checked by dbc.schema).
# Keyed by (message kind, signal), the kind being the name without its _nn / _k suffix.
ENUM_SIGNALS: dict[tuple[str, str], type[IntEnum]] = {
    ("HOST_ESTOP", "reason"): EstopReason,
    ("HOST_NMT", "command"): NmtCommand,
    ("NODE_EMCY", "error_code"): EmcyErrorCode,
    ("NODE_STATUS", "state"): NodeState,
    ("NODE_HEARTBEAT", "state"): NodeState,
}


def _check_node(nn: int) -> int:
    if not 1 <= int(nn) <= N_NODES:
        raise ValueError(f"node number {nn!r} outside 1..{N_NODES}")
    return int(nn)


def status_name(nn: int) -> str:
    """Per-cycle status message of node ``nn`` (1..24)."""
    return f"NODE_STATUS_{_check_node(nn):02d}"


def heartbeat_name(nn: int) -> str:
    """Heartbeat message of node ``nn`` (1..24)."""
    return f"NODE_HEARTBEAT_{_check_node(nn):02d}"


def emcy_name(nn: int) -> str:
    """Emergency message of node ``nn`` (1..24)."""
    return f"NODE_EMCY_{_check_node(nn):02d}"


def targets_name(k: int) -> str:
    """Targets frame ``k`` (1..5)."""
    if not 1 <= int(k) <= N_TARGET_FRAMES:
        raise ValueError(f"targets frame {k!r} outside 1..{N_TARGET_FRAMES}")
    return f"HOST_TARGETS_{int(k)}"


def node_of_muscle(i: int) -> int:
    """Valve node ``nn = i + 1`` drives muscle ``i``."""
    if not 0 <= int(i) < N_NODES:
        raise ValueError(f"muscle index {i!r} outside 0..{N_NODES - 1}")
    return int(i) + 1


def muscle_slot(i: int) -> tuple[str, str]:
    """(targets message name, signal name) carrying the target of muscle ``i`` (0..23)."""
    node_of_muscle(i)
    k, slot = divmod(int(i), TARGETS_PER_FRAME)
    return targets_name(k + 1), TARGET_SIGNALS[slot]


def slot_muscle(frame_name: str, signal: str) -> int | None:
    """Muscle index carried by ``signal`` of targets frame ``frame_name``; None for the unused slot."""
    k = int(frame_name.rsplit("_", 1)[1])
    i = TARGETS_PER_FRAME * (k - 1) + TARGET_SIGNALS.index(signal)
    return i if i < N_NODES else None


def split_name(name: str) -> tuple[str, int | None]:
    """``NODE_STATUS_07`` -> (``NODE_STATUS``, 7); ``HOST_SYNC`` -> (``HOST_SYNC``, None)."""
    head, _, tail = name.rpartition("_")
    if head and tail.isdigit():
        return head, int(tail)
    return name, None
