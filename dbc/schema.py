"""What the code needs from a DBC, and the start-up check that the DBC provides it.

Host and emulators address messages and signals by name, so a DBC edited by hand (or an older one) that
lacks a message, resizes a signal or renumbers a state would otherwise fail deep inside a control cycle.
Checking once at load turns that into one clear :class:`~umarm_errors.ConfigError` naming the file and
every missing or wrong item.
"""

from __future__ import annotations

from pathlib import Path

import cantools

from dbc.names import (
    ENUM_SIGNALS,
    N_NODES,
    N_TARGET_FRAMES,
    TARGET_SIGNALS,
    emcy_name,
    heartbeat_name,
    split_name,
    status_name,
    targets_name,
)
from umarm_errors import ConfigError

E2E_SIGNALS: dict[str, int] = {"crc": 8, "alive": 4}


def required_messages() -> dict[str, tuple[int, dict[str, int]]]:
    """Message name -> (DLC, {signal: bit length}) for every message the code uses (E2E included)."""
    req: dict[str, tuple[int, dict[str, int]]] = {
        "HOST_ESTOP": (2, {"reason": 4}),
        "HOST_NMT": (3, {"command": 3, "node_id": 5}),
        "HOST_SYNC": (8, {"cycle": 16, "host_time_us": 32}),
    }
    for k in range(1, N_TARGET_FRAMES + 1):
        req[targets_name(k)] = (8, dict.fromkeys(TARGET_SIGNALS, 10))
    for nn in range(1, N_NODES + 1):
        req[emcy_name(nn)] = (4, {"error_code": 8, "fault_flags": 8})
        req[status_name(nn)] = (4, {"pressure": 10, "valve_cmd": 6, "state": 3, "fault": 1})
        req[heartbeat_name(nn)] = (3, {"state": 3, "fault_flags": 8})
    return {name: (dlc, {**E2E_SIGNALS, **sigs}) for name, (dlc, sigs) in req.items()}


def validate(db: cantools.database.can.Database, path: Path | str) -> None:
    """Raise ConfigError listing every required message/signal that is missing or has the wrong size."""
    problems: list[str] = []
    by_name = {m.name: m for m in db.messages}
    seen_ids: dict[int, str] = {}
    for m in db.messages:
        if m.frame_id in seen_ids:
            problems.append(f"frame ID 0x{m.frame_id:03X} used by both {seen_ids[m.frame_id]} and {m.name}")
        seen_ids[m.frame_id] = m.name
    for name, (dlc, signals) in required_messages().items():
        msg = by_name.get(name)
        if msg is None:
            problems.append(
                f"message {name} is missing (expected DLC {dlc} with signals {', '.join(signals)})"
            )
            continue
        if msg.is_extended_frame:
            problems.append(f"message {name} has an extended ID; expected an 11-bit standard ID")
        if msg.length != dlc:
            problems.append(f"message {name} has DLC {msg.length}; expected {dlc}")
        present = {s.name: s for s in msg.signals}
        for sig, bits in signals.items():
            s = present.get(sig)
            if s is None:
                problems.append(f"signal {name}.{sig} is missing (expected {bits} bit)")
            elif s.length != bits:
                problems.append(f"signal {name}.{sig} is {s.length} bit; expected {bits} bit")
        kind, _ = split_name(name)
        for (ekind, sig), enum in ENUM_SIGNALS.items():
            if ekind != kind or sig not in present:
                continue
            choices = present[sig].choices or {}
            for member in enum:
                label = choices.get(member.value)
                if label is None or str(label) != member.name:
                    problems.append(
                        f"signal {name}.{sig} value table maps {member.value} to "
                        f"{str(label) if label is not None else 'nothing'}; expected {member.name}"
                    )
    if problems:
        shown = problems[:12]
        more = f" (and {len(problems) - len(shown)} more)" if len(problems) > len(shown) else ""
        raise ConfigError(f"{path}: DBC does not provide what umarm needs: " + "; ".join(shown) + more)
