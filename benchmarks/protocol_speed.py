"""Per-frame cost of the protocol path in Python (prints figures; not a test, no assertions).

Run: ``python -m benchmarks.protocol_speed``. The host's budget per 6.67 ms cycle is ~7 encodes
(SYNC + 5 targets + the odd NMT) and ~30 decodes (24 status + heartbeats + EMCY).
"""

from __future__ import annotations

import time

import numpy as np

from dbc.names import N_NODES, status_name
from dbc.protocol import load_protocol


def per_call_us(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    t0 = time.perf_counter()
    proto = load_protocol()
    print(f"load + validate dbc/umarm.dbc: {(time.perf_counter() - t0) * 1e3:.1f} ms (cached afterwards)")
    n = 5000
    sync = proto.sender("HOST_SYNC")
    us = per_call_us(lambda: sync.encode({"cycle": 1, "host_time_us": 2}), n)
    print(f"Sender.encode HOST_SYNC (strict):       {us:6.1f} us/frame")
    targets = proto.targets_sender()
    p = np.linspace(0, 400, N_NODES)
    us = per_call_us(lambda: targets.encode(p), n)
    print(f"TargetsSender.encode (5 frames):        {us:6.1f} us/cycle")
    senders = [proto.sender(status_name(nn)) for nn in range(1, N_NODES + 1)]
    status = {"pressure": 150.0, "valve_cmd": 0.25, "state": 2, "fault": 0}
    frames = [s.encode(status) for _ in range(n // N_NODES) for s in senders]
    rx = proto.receiver()
    it = iter(frames)
    us = per_call_us(lambda: rx.receive(next(it)), len(frames))
    print(f"Receiver.receive NODE_STATUS_nn:        {us:6.1f} us/frame ({rx.accepted} accepted, "
          f"{rx.rejected_total} rejected)")
    node_rx = proto.receiver(accept=["HOST_ESTOP", "HOST_NMT", "HOST_SYNC", "HOST_TARGETS_1"])
    it = iter(frames)
    us = per_call_us(lambda: node_rx.receive(next(it)), len(frames))
    print(f"Receiver.receive, filtered by a node:   {us:6.1f} us/frame")
    host_rx = proto.receiver()
    cycle_frames = [[s.encode(status) for s in senders] for _ in range(200)]

    counter = iter(range(10**9))

    def host_cycle() -> None:
        i = next(counter)
        sync.encode({"cycle": i & 0xFFFF, "host_time_us": i})
        targets.encode(p)
        for f in cycle_frames[i % 200]:
            host_rx.receive(f)

    us = per_call_us(host_cycle, 200)
    print(f"host cycle (1 SYNC + 5 TARGETS encoded, 24 STATUS decoded): {us:.0f} us of the 6667 us cycle "
          f"({host_rx.rejected_total} rejected)")


if __name__ == "__main__":
    main()
