"""The host's ASC trace writer: its fast path for classic data frames writes python-can's bytes exactly.

``host.runlog.can_trace._AscWriter`` formats the commonest frame itself (with python-can's format
strings, the text after the timestamp memoised); the rest goes through python-can. A trace of mixed
frames -- both directions, standard and extended IDs, repeats, an error frame, a remote frame, a
channel name, timestamps before the first frame -- must be byte-identical to python-can's own writer's,
and the digest (the determinism oracle) identical with it.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import can

from host.runlog import can_trace
from host.runlog.can_trace import CanTrace, trace_digest


class _Reference(can_trace._AscWriter):
    on_message_received = can.ASCWriter.on_message_received  # python-can's path for every frame


def _frames() -> list[can.Message]:
    out = []
    for k in range(40):
        data = bytes([(k * 37 + j) & 0xFF for j in range(k % 9)])
        out.append(can.Message(timestamp=1.5 + k * 0.00123, arbitration_id=0x180 + k % 3, data=data,
                               dlc=len(data), is_extended_id=False, is_rx=bool(k % 2)))
    out += [can.Message(timestamp=1.0, arbitration_id=0x181, data=b"\x01\x02", dlc=2, is_rx=True),
            can.Message(timestamp=2.0, arbitration_id=0x1ABCDE, data=b"\xff", dlc=1, is_extended_id=True),
            can.Message(timestamp=2.1, is_error_frame=True),
            can.Message(timestamp=2.2, arbitration_id=0x700, is_remote_frame=True, dlc=3),
            can.Message(timestamp=2.3, arbitration_id=0x100, data=b"\x00" * 8, dlc=8, channel="can3"),
            *(can.Message(timestamp=2.4 + k, arbitration_id=0x80, data=b"\x00\x10", dlc=2) for k in range(3))]
    return out


def test_fast_path_writes_python_cans_bytes(tmp_path: Path, monkeypatch) -> None:
    start = datetime(2026, 1, 2, 3, 4, 5)
    ours, ref = tmp_path / "ours.asc", tmp_path / "ref.asc"
    trace = CanTrace(ours, start)
    for msg in _frames():
        trace(msg)
    trace.close()
    monkeypatch.setattr(can_trace, "_AscWriter", _Reference)
    trace = CanTrace(ref, start)
    for msg in _frames():
        trace(msg)
    trace.close()
    assert ours.read_bytes() == ref.read_bytes()
    assert trace_digest(ours) == trace_digest(ref)
    assert len(ours.read_text().splitlines()) > 45  # every frame written, not just the header
