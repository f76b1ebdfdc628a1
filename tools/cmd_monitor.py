"""``umarm monitor --bus INTERFACE[:CHANNEL]``: a live table of the 24 valve nodes (state, liveness, data
age, pressure, frame rates, E2E errors) and of the host's SYNC, refreshing in place.

Listen-only: it never sends a frame, so it can watch the real arm next to a running host. This module is
the I/O half (bus, clock, screen); what the table says is decided in :mod:`host.monitor_view`, which is
fed each frame with the time it arrived here.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

EXAMPLES = """\
examples (each command in its own terminal; the bus must reach across processes):
  umarm bench --bus unix:/tmp/umarm-bus --arm baseline   # the emulated arm on a local AF_UNIX bus
  umarm monitor --bus unix:/tmp/umarm-bus                # watch it (any number of monitors may join)
  umarm monitor --bus socketcan:can0                     # the real arm (or socketcan:vcan0)

virtual:NAME (python-can's in-process bus) reaches only buses opened by the same process: a monitor
started from a shell sees nothing there.

The legend under the table explains the columns: live OK / QUIET (heartbeats only: expected without a
host) / NO-STATUS / STALE (nothing at all: lost), age = seconds since the node's last frame, [p] = a
pressure from an old status frame, counters since the node's last restart (boot-up heartbeat).
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter  # keep the examples' line breaks
    p.epilog = EXAMPLES
    p.add_argument("--bus", required=True,
                   help="INTERFACE[:CHANNEL], e.g. unix:/tmp/umarm-bus or socketcan:can0")
    p.add_argument("--refresh-s", type=float, default=0.5, help="table refresh period (default 0.5 s)")
    p.add_argument("--duration", type=float,
                   help="stop after this many seconds, printing the table once more (default: until Ctrl-C)")
    p.add_argument("--dbc", help="DBC file (default: the packaged dbc/umarm.dbc)")


def run(args: argparse.Namespace) -> int:
    from dbc.protocol import load_protocol
    from host.can_io import open_bus
    from host.monitor_view import MonitorState, format_table
    from umarm_errors import UmarmError

    if not (math.isfinite(args.refresh_s) and args.refresh_s > 0):
        raise UmarmError(f"--refresh-s {args.refresh_s:g}: expected a positive period in seconds")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UmarmError(f"--duration {args.duration:g}: expected a positive number of seconds")
    proto = load_protocol(args.dbc)
    bus = open_bus(args.bus, proto.bitrate)
    clock = time.monotonic  # the monitor's one clock: frame arrival times and table times
    tty = sys.stdout.isatty()
    t0 = clock()
    state = MonitorState(proto, t0)
    end = math.inf if args.duration is None else t0 + args.duration
    next_refresh = t0 + args.refresh_s  # the first table after one period: the rates need a window

    def show(now: float) -> None:
        table = format_table(state.snapshot(now), args.bus)
        sys.stdout.write(("\x1b[H\x1b[J" if tty else "") + table + "\n")
        sys.stdout.flush()

    try:
        while True:
            now = clock()
            if now >= end:
                show(now)
                return 0
            if now >= next_refresh:
                show(now)
                next_refresh += args.refresh_s
                if next_refresh <= now:  # the screen fell behind: skip the missed tables, do not pile up
                    next_refresh = now + args.refresh_s
            # Block for the next frame rather than sleep and drain: each frame is stamped when it
            # arrives, so a data age never includes the monitor's own sleep.
            msg = bus.recv(timeout=max(min(next_refresh, end) - now, 0.0))
            if msg is not None:
                state.on_message(msg, clock())
    except KeyboardInterrupt:
        return 0
    finally:
        bus.shutdown()
