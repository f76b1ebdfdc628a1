"""A stand-in host for harness self-tests: cyclic SYNC + targets over a real bus, in its own process.

Why not the umarm host: the harness tests check the transport and the bench process (every frame the
bench sends arrives, nodes come up, faults show), independent of the controller's own state. The frames
are the protocol's (``dbc`` senders), the checks the ``dbc`` receiver's.
"""

from __future__ import annotations

import itertools
import time

import can

from dbc.names import NMT, SYNC, NmtCommand, NodeState
from dbc.protocol import load_protocol


def run(interface: str, channel: str, seconds: float, pressure_kpa: float = 100.0,
        rate_hz: float = 150.0) -> dict:
    """Drive the bus for ``seconds``; per-node status counts, last states and pressures, rejections."""
    proto = load_protocol()
    sync, nmt, targets = proto.sender(SYNC), proto.sender(NMT), proto.targets_sender()
    rx = proto.receiver()
    kwargs = {"hop_limit": 0} if interface == "udp_multicast" else {}
    bus = can.Bus(interface=interface, channel=channel, **kwargs)
    print("READY", flush=True)
    period = 1.0 / rate_hz
    states: dict[int, int] = {}
    pressure: dict[int, float] = {}
    status_count: dict[int, int] = {}
    status_times: dict[int, list[float]] = {}
    first_all_operational = None
    own_ids = {m.frame_id for m in proto.messages if m.senders == ["HOST"]}
    echoes = 0
    last_nmt = -1.0
    t0 = time.monotonic()
    k = 0
    try:
        while (now := time.monotonic() - t0) < seconds:
            if now >= k * period:
                operational = len(states) == 24 and all(s == NodeState.OPERATIONAL for s in states.values())
                if operational and first_all_operational is None:
                    first_all_operational = now
                if not operational and now - last_nmt >= 0.1:
                    bus.send(nmt.encode({"command": int(NmtCommand.START), "node_id": 0}))
                    last_nmt = now
                bus.send(sync.encode({"cycle": k & 0xFFFF, "host_time_us": int(now * 1e6) & 0xFFFFFFFF}))
                for msg in targets.encode([pressure_kpa] * 24):
                    bus.send(msg)
                k += 1
            msg = bus.recv(timeout=max(0.0, min(k * period - (time.monotonic() - t0), 0.002)))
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
        bus.shutdown()
    gaps = {nn: max((b - a for a, b in itertools.pairwise(ts)), default=0.0)
            for nn, ts in status_times.items()}
    return {"cycles": k, "received": rx.received, "echoes": echoes, "accepted": rx.accepted,
            "rejected": rx.rejected_by_reason(), "states": {str(n): s for n, s in sorted(states.items())},
            "pressure_kpa": {str(n): p for n, p in sorted(pressure.items())},
            "status_count": {str(n): c for n, c in sorted(status_count.items())},
            "max_status_gap_s": {str(n): g for n, g in sorted(gaps.items())},
            "first_all_operational_s": first_all_operational}
