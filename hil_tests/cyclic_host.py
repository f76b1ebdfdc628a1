"""A stand-in host for harness self-tests: cyclic SYNC + targets over a real bus, in its own process.

Why not the umarm host: the harness tests check the transport and the bench process (every frame the
bench sends arrives, nodes come up, faults show), independent of the controller's own state. The frames
are the protocol's (``dbc`` senders), the checks the ``dbc`` receiver's.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from bench.node_coupling import CyclicTargets
from bench.traces import host_ids
from dbc.names import CONTROL_RATE_HZ, NodeState
from dbc.protocol import load_protocol
from host.can_io import open_bus


def run(interface: str, channel: str, seconds: float, pressure_kpa: float = 100.0,
        rate_hz: float = CONTROL_RATE_HZ) -> dict:
    """Drive the bus for ``seconds``; per-node status counts, last states and pressures, rejections."""
    proto = load_protocol()
    cyclic = CyclicTargets(proto, rate_hz=rate_hz)  # SYNC + targets, START while nodes are not up
    cyclic.set_pressures(np.full(24, pressure_kpa * 1e3))
    rx = proto.receiver()
    bus = open_bus(f"{interface}:{channel}")  # udp_multicast: hop limit 0, as on the host's own bus
    print("READY", flush=True)
    states: dict[int, int] = {}
    pressure: dict[int, float] = {}
    status_count: dict[int, int] = {}
    status_times: dict[int, list[float]] = {}
    first_all_operational = None
    own_ids = host_ids(proto)
    echoes = 0
    t0 = time.monotonic()
    k = 0
    try:
        while (now := time.monotonic() - t0) < seconds:
            # a node not heard yet counts as needing START (BOOT would hold START back)
            known = [NodeState(states.get(nn, NodeState.PRE_OPERATIONAL)) for nn in range(1, 25)]
            if first_all_operational is None and all(st == NodeState.OPERATIONAL for st in known):
                first_all_operational = now
            frames = cyclic.due(now, known)
            for out in frames:
                bus.send(out)
            k += bool(frames)
            msg = bus.recv(timeout=0.001)
            while msg is not None:
                if msg.arbitration_id in own_ids:  # udp_multicast echoes a process's own frames
                    echoes += 1
                    msg = bus.recv(timeout=0.0)
                    continue
                frame = rx.receive(msg)
                if frame is not None and frame.node is not None:
                    if frame.kind in ("NODE_STATUS", "NODE_HEARTBEAT"):
                        states[frame.node] = int(frame.signals["state"])
                    if frame.kind == "NODE_STATUS":
                        status_count[frame.node] = status_count.get(frame.node, 0) + 1
                        pressure[frame.node] = float(frame.signals["pressure"])
                        status_times.setdefault(frame.node, []).append(time.monotonic() - t0)
                msg = bus.recv(timeout=0.0)
    finally:
        kernel_drops = _socket_drops(bus)
        bus.shutdown()
    gaps = {nn: max((b - a for a, b in itertools.pairwise(ts)), default=0.0)
            for nn, ts in status_times.items()}
    return {"cycles": k, "received": rx.received, "kernel_drops": kernel_drops, "echoes": echoes,
            "accepted": rx.accepted,
            "rejected": rx.rejected_by_reason(), "states": {str(n): s for n, s in sorted(states.items())},
            "pressure_kpa": {str(n): p for n, p in sorted(pressure.items())},
            "status_count": {str(n): c for n, c in sorted(status_count.items())},
            "max_status_gap_s": {str(n): g for n, g in sorted(gaps.items())},
            "first_all_operational_s": first_all_operational}


def _socket_drops(bus: object) -> int | None:
    """Datagrams the kernel dropped at this bus's socket because its receive buffer was full (the
    ``drops`` column of /proc/self/net/udp{,6} for the socket's inode); None where that cannot be read.
    Why: udp_multicast loses what a receiver that fell behind cannot buffer, and the count says so."""
    import os

    try:
        inode = str(os.fstat(bus.fileno()).st_ino)  # type: ignore[attr-defined]
        for table in ("/proc/self/net/udp", "/proc/self/net/udp6"):
            with open(table, encoding="ascii") as fh:
                for line in fh.readlines()[1:]:
                    cols = line.split()
                    if len(cols) > 12 and cols[9] == inode:
                        return int(cols[-1])
    except (OSError, ValueError, NotImplementedError):
        return None
    return None
