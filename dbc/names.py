"""Names and numbers of the protocol that code needs symbolically (docs/CONVENTIONS.md, CAN table).

The protocol table (:mod:`dbc.table`) is where they are written; this module is what code imports, so it
can say ``NodeState.SAFE`` instead of ``3`` and ``status_name(7)`` instead of spelling a message name.
``dbc.schema`` checks at load time that the DBC's value tables agree with the enums, so a renumbered DBC
fails at start instead of silently confusing states.
"""

from __future__ import annotations

from dbc.table import (
    BITRATE,
    CONTROL_RATE_HZ,
    ESTOP,
    IDENTIFY,
    N_NODES,
    N_TARGET_FRAMES,
    NMT,
    PRESSURE_MAX_KPA,
    PROTOCOL_VERSION,
    SYNC,
    TARGET_SIGNALS,
    TARGETS_PER_FRAME,
    EmcyErrorCode,
    EstopReason,
    FaultFlag,
    NmtCommand,
    NodeState,
)

__all__ = [
    "BITRATE", "CONTROL_RATE_HZ", "ESTOP", "IDENTIFY", "NMT", "N_NODES", "N_TARGET_FRAMES",
    "PRESSURE_MAX_KPA", "PROTOCOL_VERSION", "SYNC", "TARGETS_PER_FRAME", "TARGET_SIGNALS", "EmcyErrorCode",
    "EstopReason",
    "FaultFlag", "NmtCommand", "NodeState", "describe_flags", "emcy_code_name", "emcy_name", "fault_names",
    "heartbeat_name", "identity_name", "muscle_slot", "node_of_muscle", "slot_muscle", "split_name",
    "status_name", "targets_name",
]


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


def identity_name(nn: int) -> str:
    """Identity message of node ``nn`` (1..24): its answer to HOST_IDENTIFY."""
    return f"NODE_IDENTITY_{_check_node(nn):02d}"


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
