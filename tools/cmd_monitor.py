"""``umarm monitor --bus INTERFACE[:CHANNEL]``: a live table of the 24 valve nodes (state, pressure,
frame rates, E2E errors), refreshing in place. Listen-only: it never sends a frame.
"""

from __future__ import annotations

import argparse
import sys
import time


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", required=True, help="INTERFACE[:CHANNEL], e.g. socketcan:can0 or virtual:bench")
    p.add_argument("--refresh-s", type=float, default=0.5, help="table refresh period (default 0.5 s)")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--dbc", help="DBC file (default: the packaged dbc/umarm.dbc)")


def run(args: argparse.Namespace) -> int:
    from dbc.protocol import load_protocol
    from host.can_io import TxRx, open_bus
    from host.errors import UmarmError
    from host.monitor_view import RateMeter, format_table
    from host.supervision import NodeSupervisor, SupervisionConfig

    if args.refresh_s <= 0:
        raise UmarmError(f"--refresh-s {args.refresh_s:g}: expected a positive period in seconds")
    proto = load_protocol(args.dbc)
    bus = open_bus(args.bus, proto.bitrate)
    sup = NodeSupervisor(SupervisionConfig(), period_s=1.0 / proto.control_rate_hz)
    io = TxRx(bus, proto, sup, listen_only=True, clock=time.monotonic)
    meter = RateMeter()
    tty = sys.stdout.isatty()
    t0 = time.monotonic()
    next_refresh = t0
    cycle_s = 1.0 / proto.control_rate_hz
    try:
        while True:
            io.poll()
            now = time.monotonic()
            # Count liveness in bus cycles so "LOST" means what it means to the host.
            sup.end_cycle(now - t0, running=False)
            if now >= next_refresh:
                next_refresh += args.refresh_s
                sr, hr = meter.update(now, sup)
                table = format_table(sup, sr, hr, args.bus, io.frames_rx, io.rejected_by_reason())
                sys.stdout.write(("\x1b[H\x1b[J" if tty else "") + table + "\n")
                sys.stdout.flush()
            if args.duration is not None and now - t0 >= args.duration:
                return 0
            time.sleep(cycle_s)
    except KeyboardInterrupt:
        return 0
    finally:
        bus.shutdown()
