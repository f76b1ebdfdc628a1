"""What the code needs from a DBC, and the start-up check that the DBC provides it.

Host and emulators address messages and signals by name, so a DBC edited by hand (or an older one) that
lacks a message, resizes a signal or renumbers a state would otherwise fail deep inside a control cycle.
Checking once at load turns that into one clear :class:`~umarm_errors.ConfigError` naming the file and
every missing or wrong item.
"""

from __future__ import annotations

from pathlib import Path

import cantools

from dbc.table import VALUE_TABLES, messages
from umarm_errors import ConfigError


def required_messages() -> dict[str, tuple[int, dict[str, int]]]:
    """Message name -> (DLC, {signal: bit length}) for every message of the protocol table (E2E included)."""
    return {m.name: (m.dlc, {s.name: s.length for s in m.e2e + m.signals}) for m in messages()}


def _value_tables() -> dict[str, dict[str, type]]:
    """Message name -> {signal: enum} for every signal the table gives a value table."""
    return {m.name: {s.name: VALUE_TABLES[s.choices] for s in m.signals if s.choices} for m in messages()}


def validate(db: cantools.database.can.Database, path: Path | str) -> None:
    """Raise ConfigError listing every required message/signal that is missing or has the wrong size."""
    problems: list[str] = []
    by_name = {m.name: m for m in db.messages}
    seen_ids: dict[int, str] = {}
    for m in db.messages:
        if m.frame_id in seen_ids:
            problems.append(f"frame ID 0x{m.frame_id:03X} used by both {seen_ids[m.frame_id]} and {m.name}")
        seen_ids[m.frame_id] = m.name
    enums = _value_tables()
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
        for sig, enum in enums[name].items():
            if sig not in present:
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
