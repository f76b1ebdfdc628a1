"""Two-process udp_multicast probe: a sender and a receiver of real DBC frames, run in a private netns.

Why: DESIGN.md's claim that one udp_multicast bus carries a full control cycle (48 frames per 6.67 ms)
between two processes without loss is a property of this machine, so the suite measures it rather than
assuming it. Frames are encoded by the DBC senders and checked by a ``dbc`` receiver, so a lost or
reordered frame shows up as a counter skip, a duplicate as a repeat.

Run by hand (prints the figures): ``python -m hil_tests.mcast --seconds 5``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import can

from dbc.names import CONTROL_RATE_HZ, heartbeat_name, status_name
from dbc.protocol import load_protocol

PERIOD_S = 1.0 / CONTROL_RATE_HZ


def open_bus(channel: str, port: int) -> can.BusABC:
    from hil_tests.netns import HOP_LIMIT

    return can.Bus(interface="udp_multicast", channel=channel, port=port, hop_limit=HOP_LIMIT)


def receive(channel: str, port: int, expected: int, timeout_s: float = 30.0) -> dict:
    """Receive until ``expected`` frames arrived or 2 s pass without one; counts and rate."""
    proto = load_protocol()
    rx = proto.receiver()
    bus = open_bus(channel, port)
    print("READY", flush=True)
    n = 0
    first = last = None
    max_gap = 0.0
    deadline = time.monotonic() + timeout_s
    try:
        while n < expected and time.monotonic() < deadline:
            msg = bus.recv(timeout=2.0 if n else timeout_s)
            if msg is None:
                break
            now = time.monotonic()
            first = now if first is None else first
            if last is not None:
                max_gap = max(max_gap, now - last)
            last = now
            n += 1
            rx.receive(msg)
    finally:
        bus.shutdown()
    span = (last - first) if (first is not None and last is not None) else 0.0
    return {"received": n, "accepted": rx.accepted, "rejected": rx.rejected_by_reason(), "span_s": span,
            "frames_per_s": (n - 1) / span if span > 0 else 0.0, "max_gap_s": max_gap}


def send(channel: str, port: int, seconds: float, per_cycle: int = 48, period_s: float = PERIOD_S) -> dict:
    """Send ``per_cycle`` DBC frames (24 status + 24 heartbeat) every ``period_s`` for ``seconds``."""
    proto = load_protocol()
    senders = [proto.sender(status_name(nn)) for nn in range(1, 25)]
    senders += [proto.sender(heartbeat_name(nn)) for nn in range(1, 25)]
    senders = (senders * ((per_cycle + 47) // 48))[:per_cycle]
    status = {"pressure": 100.0, "valve_cmd": 0.0, "state": 2, "fault": 0}
    beat = {"state": 2, "fault_flags": 0}
    bus = open_bus(channel, port)
    cycles = round(seconds / period_s)
    late = 0
    sent = 0
    t0 = time.monotonic()
    try:
        for k in range(cycles):
            for s in senders:
                bus.send(s.encode(status if s.name.startswith("NODE_STATUS") else beat))
                sent += 1
            wait = t0 + (k + 1) * period_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            else:
                late += 1
    finally:
        bus.shutdown()
    return {"sent": sent, "cycles": cycles, "late_cycles": late, "wall_s": time.monotonic() - t0}


def measure(net: object, seconds: float, per_cycle: int = 48, port: int = 43117) -> dict:
    """Start a receiver and a sender in ``net`` (a PrivateNetwork); the receiver's and sender's figures."""
    from hil_tests.netns import GROUP, call_result

    cycles = round(seconds / PERIOD_S)
    recv = net.python_popen("hil_tests.mcast:receive", GROUP, port, cycles * per_cycle)  # type: ignore[attr-defined]
    # The receiver at real-time priority where permitted, as the HIL processes: at normal priority a
    # CPU-heavy job on the other core starved it and its socket buffer overflowed (7020 of 7200).
    from hil_tests.harness import prioritise

    priority = prioritise(recv.pid)
    line = recv.stdout.readline()
    if line.strip() != "READY":
        raise RuntimeError(f"receiver did not start: {line!r} {recv.stderr.read()[-1000:]}")
    sent = net.python_call("hil_tests.mcast:send", GROUP, port, seconds, per_cycle,  # type: ignore[attr-defined]
                           timeout=seconds + 30)
    got = call_result(recv, timeout=seconds + 30, target="hil_tests.mcast:receive")
    return {"sender": sent, "receiver": got, "receiver_priority": priority}


def main(argv: list[str] | None = None) -> int:
    from hil_tests.netns import NetnsUnavailableError, PrivateNetwork

    parser = argparse.ArgumentParser(description="measure udp_multicast frames/s between two processes")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--per-cycle", type=int, default=48)
    args = parser.parse_args(argv)
    try:
        with PrivateNetwork() as net:
            print(json.dumps(measure(net, args.seconds, args.per_cycle), indent=2))
    except NetnsUnavailableError as exc:
        print(f"cannot measure: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
