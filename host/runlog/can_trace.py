"""CAN trace of every frame in both directions, as python-can ASC (default) or BLF.

Both formats are read back by ``python -m can.player`` and by ``can.LogReader``, and decoded with
cantools against dbc/umarm.dbc, so a run can be replayed onto a bus or analysed offline.

One clock: every frame carries the host's time (seconds since the run started, on its event loop's
clock), stamped on arrival and on send by ``host.can_io``; so a trace is monotonic and, in a lock-step
run, a pure function of the run's inputs. The ASC header names the measurement start (``start``, the
wall-clock time the run began) instead of the moment the file was opened and 1970 (what the frames'
host time would otherwise turn into); ``trace_digest`` hashes the frames without those two header
lines, the regression oracle of a deterministic run.
"""

from __future__ import annotations

import hashlib
from datetime import datetime
from pathlib import Path

import can

HEADER_PREFIXES = (b"date ", b"Begin Triggerblock")


_BODY_MEMO_SIZE = 4096  # formatted frame bodies kept before the memo starts afresh (bounded memory)


class _AscWriter(can.ASCWriter):
    """python-can's ASC writer with the measurement start written where it writes wall-clock times.

    The per-frame path is python-can's own for everything but the commonest frame -- a classic data
    frame without a channel, after the header -- whose line it writes with python-can's own format
    strings, the text after the timestamp kept per (ID, direction, DLC, bytes): a lock-step run writes
    ~35 frames a cycle, and python-can's path re-formats ID, direction and hex data for each (a quarter
    of the host's per-frame receive time). Same bytes either way (tests/host/test_runlog.py)."""

    def __init__(self, path: str, start: datetime) -> None:
        self._start = start
        self._bodies: dict[tuple[int, bool, bool, int, bytes], str] = {}
        super().__init__(path)

    def _format_header_datetime(self, dt: datetime) -> str:
        return super()._format_header_datetime(self._start)

    def on_message_received(self, msg: can.Message) -> None:
        if (msg.channel is not None or msg.is_error_frame or msg.is_remote_frame or msg.is_fd
                or not self.header_written):
            super().on_message_received(msg)
            return
        key = (msg.arbitration_id, msg.is_extended_id, msg.is_rx, msg.dlc, bytes(msg.data))
        body = self._bodies.get(key)
        if body is None:
            if len(self._bodies) >= _BODY_MEMO_SIZE:
                self._bodies.clear()
            arb_id = f"{msg.arbitration_id:X}" + ("x" if msg.is_extended_id else "")
            body = self._bodies[key] = self.FORMAT_MESSAGE.format(
                channel=self.channel, id=arb_id, dir="Rx" if msg.is_rx else "Tx", dtype=f"d {msg.dlc:x}",
                data=msg.data.hex(" ").upper())
        timestamp = msg.timestamp  # log_event's arithmetic: relative to the first frame
        if timestamp >= self.started:
            timestamp -= self.started
        self.file.write(self.FORMAT_EVENT.format(timestamp=timestamp, message=body))


class CanTrace:
    def __init__(self, path: Path, start: datetime | None = None) -> None:
        self.path = path
        if path.suffix.lower() == ".blf":
            self._writer: can.Listener = can.BLFWriter(str(path))
        else:
            self._writer = _AscWriter(str(path), start or datetime.now())
        self.frames = 0
        self._closed = False

    def __call__(self, msg: can.Message) -> None:
        if not self._closed:
            self._writer.on_message_received(msg)
            self.frames += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.stop()


def trace_digest(path: Path) -> str:
    """sha256 of a trace file without its measurement-start header lines (hex)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for line in fh:
            if not line.startswith(HEADER_PREFIXES):
                h.update(line)
    return h.hexdigest()
