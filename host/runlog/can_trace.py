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


class _AscWriter(can.ASCWriter):
    """python-can's ASC writer with the measurement start written where it writes wall-clock times.

    The per-frame path is python-can's own for everything but the commonest frame -- a classic data
    frame without a channel, after the header -- whose line it writes in one f-string that spells out
    python-can's ``FORMAT_EVENT`` around ``FORMAT_MESSAGE`` (instead of two ``str.format`` calls and
    ``log_event``): a lock-step run traces ~35 frames a cycle. Same bytes either way
    (tests/host/test_can_trace.py compares the two paths)."""

    def __init__(self, path: str, start: datetime) -> None:
        self._start = start
        super().__init__(path)
        if (self.FORMAT_MESSAGE, self.FORMAT_EVENT) != _FORMATS:  # another python-can: its own path
            self.on_message_received = super().on_message_received  # type: ignore[method-assign]

    def _format_header_datetime(self, dt: datetime) -> str:
        return super()._format_header_datetime(self._start)

    def on_message_received(self, msg: can.Message) -> None:
        if (msg.channel is not None or msg.is_error_frame or msg.is_remote_frame or msg.is_fd
                or not self.header_written):
            super().on_message_received(msg)
            return
        timestamp = msg.timestamp  # log_event's arithmetic: relative to the first frame
        if timestamp >= self.started:
            timestamp -= self.started
        arb_id = f"{msg.arbitration_id:X}x" if msg.is_extended_id else f"{msg.arbitration_id:X}"
        self.file.write(f"{timestamp: 9.6f} {self.channel}  {arb_id:<15} {'Rx' if msg.is_rx else 'Tx':<4} "
                        f"d {msg.dlc:x} {msg.data.hex(' ').upper()}\n")


#: The python-can formats the f-string above spells out.
_FORMATS = ("{channel}  {id:<15} {dir:<4} {dtype} {data}", "{timestamp: 9.6f} {message}\n")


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
