"""What an operator sees of ``umarm monitor``: its screen in a terminal, captured with tmux, as rows.

Why tmux: the monitor redraws in place when its stdout is a terminal (cursor home, clear) and appends
tables when it is not; the screen a person reads is the terminal one, so the test runs it in a detached
tmux session on a private socket (``tmux -S RUN/tmux.sock``: no other tmux server is touched) and reads
the pane with ``capture-pane -p``. Where tmux is missing (pip cannot install it) ``PipeScreen`` reads the
last table the monitor appended to its piped stdout instead, and says so in ``how``; the manual check of
the terminal screen is in docs/deploy.md section 1.

``parse_screen`` turns the text into the header lines and one ``Row`` per ``VALVE_nn`` line.
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from hil_tests.transport import Transport

TABLE_START = "umarm monitor  bus "
# node, state, live, age, p, st/s, hb/s, crc, cnt, emcy, boots, faults (host/monitor_view.format_table)
_ROW = re.compile(r"^VALVE_(\d\d) +(\S+) +(\S+) +(\S+) +(\S+) +(\S+) +(\S+) +(\d+) +(\d+) +(\d+) +(\d+)"
                  r" +(\S+)")


@dataclass(frozen=True)
class Row:
    nn: int
    state: str  # as shown: "OPERATIONAL", or "[OPERATIONAL]" when STALE
    live: str
    age_s: str
    p_kpa: str
    status_per_s: float
    heartbeats_per_s: float
    crc: int
    counter: int
    emcy: int
    boots: int
    faults: str


@dataclass(frozen=True)
class Screen:
    text: str
    header: list[str]
    rows: dict[int, Row]

    def host_line(self) -> str:
        return self.header[1] if len(self.header) > 1 else ""


def parse_screen(text: str) -> Screen:
    """The last table in ``text``: its header lines (title, host line, rejected frames) and node rows."""
    start = text.rfind(TABLE_START)
    table = text[start:] if start >= 0 else ""
    lines = table.splitlines()
    rows = {}
    for line in lines:
        m = _ROW.match(line)
        if m:
            g = m.groups()
            rows[int(g[0])] = Row(int(g[0]), g[1], g[2], g[3], g[4], float(g[5]), float(g[6]), int(g[7]),
                                  int(g[8]), int(g[9]), int(g[10]), g[11])
    return Screen(table, lines[:3], rows)


class PipeScreen:
    """The monitor with its stdout piped to a file (no terminal): the last table it printed."""

    how = "tmux not installed: the monitor's tables read from its piped stdout (the terminal screen: " \
          "the manual check in docs/deploy.md section 1)"

    def __init__(self, transport: Transport, argv: Sequence[str], out: Path) -> None:
        self.out = out
        self._fh = out.open("w")
        self._proc = transport.popen(list(argv), stdout=self._fh, stderr=subprocess.STDOUT)
        self.pid = self._proc.pid

    def capture(self) -> str:
        return self.out.read_text(encoding="utf-8", errors="replace")

    def exited(self) -> int | None:
        return self._proc.poll()

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.send_signal(signal.SIGINT)
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=5)
        self._fh.close()


class TmuxScreen:
    """The monitor in a detached tmux session of a private server; ``capture`` is its pane's text."""

    how = "tmux: the monitor in a terminal, its screen read with capture-pane"

    def __init__(self, transport: Transport, argv: Sequence[str], run_dir: Path, width: int = 150,
                 height: int = 60) -> None:
        self.sock = str(run_dir / "tmux.sock")
        # remain-on-exit: a monitor that dies leaves its last words on the screen for the assertion.
        self._tmux("-f", "/dev/null", "new-session", "-d", "-s", "monitor", "-x", str(width), "-y",
                   str(height), *transport.command(list(argv)), ";",
                   "set-option", "-w", "-t", "monitor", "remain-on-exit", "on")
        self.pid = int(self._tmux("display-message", "-p", "-t", "monitor", "#{pane_pid}").strip())

    def _tmux(self, *args: str) -> str:
        res = subprocess.run(["tmux", "-S", self.sock, *args], capture_output=True, text=True, timeout=10,
                             check=False)
        if res.returncode != 0:
            raise RuntimeError(f"tmux {' '.join(args[:3])} failed: {res.stderr.strip()}")
        return res.stdout

    def capture(self) -> str:
        return self._tmux("capture-pane", "-p", "-t", "monitor")

    def exited(self) -> int | None:
        dead = self._tmux("display-message", "-p", "-t", "monitor", "#{pane_dead} #{pane_dead_status}")
        flag, _, status = dead.strip().partition(" ")
        return int(status or -1) if flag == "1" else None

    def close(self) -> None:
        """Ctrl-C to the monitor (its orderly exit), then end this test's own tmux server."""
        try:
            if self.exited() is None:
                self._tmux("send-keys", "-t", "monitor", "C-c")
                deadline = time.monotonic() + 5.0
                while self.exited() is None and time.monotonic() < deadline:
                    time.sleep(0.05)
        finally:
            subprocess.run(["tmux", "-S", self.sock, "kill-server"], capture_output=True, timeout=10,
                           check=False)
            Path(self.sock).unlink(missing_ok=True)


def open_screen(transport: Transport, argv: Sequence[str], run_dir: Path) -> TmuxScreen | PipeScreen:
    """The monitor in tmux where tmux is installed, else piped (``.how`` says which)."""
    if shutil.which("tmux"):
        return TmuxScreen(transport, argv, run_dir)
    return PipeScreen(transport, argv, run_dir / "monitor.out")


def wait_for(screen: TmuxScreen | PipeScreen, ok: Callable[[Screen], bool], timeout_s: float,
             poll_s: float = 0.2, until: subprocess.Popen | None = None) -> tuple[Screen, bool]:
    """Capture until ``ok(screen)`` holds or ``timeout_s`` passes, or process ``until`` (the host whose
    effect the screen should show) has exited; (the last screen, whether it held).

    Why poll: the monitor refreshes every 0.5 s and the rates need a window; the state it should reach
    (24 rows heard, a host seen or gone) arrives within a few refreshes, so a fixed sleep would be
    either too short on a loaded machine or slow on a quiet one."""
    deadline = time.monotonic() + timeout_s
    while True:
        s = parse_screen(screen.capture())
        if ok(s):
            return s, True
        if (time.monotonic() >= deadline or screen.exited() is not None
                or (until is not None and until.poll() is not None)):
            return s, False
        time.sleep(poll_s)
