"""Who sends which frame, from the DBC: message name, direction and sending node per frame ID.

Why from the DBC (``BO_ ... SENDER``) and not from ID arithmetic: the fault injector matches frames by
direction and by sending node, and the DBC is the one source of the protocol.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbc.protocol import Protocol

HOST_TO_NODES = "host_to_nodes"
NODES_TO_HOST = "nodes_to_host"
UNKNOWN = "unknown"


@dataclass(frozen=True, slots=True)
class FrameInfo:
    name: str
    direction: str
    node: int | None  # sending node nn (1..24) for node frames


class FrameTable:
    """frame ID -> FrameInfo for every message of the protocol (unknown IDs get a hex name)."""

    def __init__(self, protocol: Protocol) -> None:
        self._by_id: dict[int, FrameInfo] = {}
        for m in protocol.messages:
            sender = m.senders[0] if m.senders else ""
            if sender.startswith("VALVE_"):
                info = FrameInfo(m.name, NODES_TO_HOST, int(sender.removeprefix("VALVE_")))
            else:
                info = FrameInfo(m.name, HOST_TO_NODES if sender == "HOST" else UNKNOWN, None)
            self._by_id[m.frame_id] = info

    def info(self, frame_id: int) -> FrameInfo:
        info = self._by_id.get(frame_id)
        if info is None:
            info = self._by_id[frame_id] = FrameInfo(f"0x{frame_id:03X}", UNKNOWN, None)
        return info

    def name(self, frame_id: int) -> str:
        return self.info(frame_id).name

    def node(self, frame_id: int) -> int | None:
        return self.info(frame_id).node
