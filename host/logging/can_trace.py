"""CAN trace of every frame in both directions, as python-can ASC (default) or BLF.

Both formats are read back by ``python -m can.player`` and by ``can.LogReader``, and decoded with
cantools against dbc/umarm.dbc, so a run can be replayed onto a bus or analysed offline.
"""

from __future__ import annotations

from pathlib import Path

import can


class CanTrace:
    def __init__(self, path: Path) -> None:
        self.path = path
        if path.suffix.lower() == ".blf":
            self._writer: can.Listener = can.BLFWriter(str(path))
        else:
            self._writer = can.ASCWriter(str(path))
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
