"""Drivers that connect a NodeBank to a python-can bus for standalone runs (no plant).

``BusDriver.step`` is one lock-step: drain the ONE bus handle into the bank, advance the bank and its
fixed-volume chambers by ``dt``, send what the nodes queued. ``run`` repeats it, optionally paced to
the wall clock; ``run_async`` does the same inside an asyncio loop so a host coroutine can share the
thread. The plant's own loop does the same three things with its chambers instead (see ``bank``).

I/O only: the maths is in the bank and the chamber.

Standalone: ``python -m node_emulator.driver --interface virtual --channel umarm --seconds 10``.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time

import can

from node_emulator.bank import NodeBank
from node_emulator.chamber import FixedVolumeChamber
from node_emulator.volumes import standalone_volumes_ml
from umarm_errors import BusError, UmarmError


def open_bus(interface: str = "virtual", channel: str = "umarm", **kwargs: object) -> can.BusABC:
    """One python-can bus handle; a clear error naming interface and channel if it will not open."""
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusError(f"cannot open CAN bus interface={interface!r} channel={channel!r}: {exc}") from None


class BusDriver:
    """A bank, its chambers and one bus handle, stepped together."""

    def __init__(self, bank: NodeBank, bus: can.BusABC, chamber: FixedVolumeChamber | None = None,
                 dt: float = 1e-3) -> None:
        if not dt > 0:
            raise UmarmError(f"driver time step dt must be > 0 s, got {dt!r}")
        cfg = bank.cfg
        self.bank = bank
        self.bus = bus
        self.dt = dt
        self.chamber = chamber or FixedVolumeChamber(standalone_volumes_ml(cfg), bank.n,
                                                     cfg.supply.temperature_k, cfg.supply.atmosphere_kpa_abs)
        self.frames_received = 0
        self.frames_sent = 0

    def poll(self) -> int:
        """Hand every frame waiting on the bus to the bank; returns how many."""
        n = 0
        recv, receive = self.bus.recv, self.bank.receive
        while (msg := recv(timeout=0.0)) is not None:
            receive(msg)
            n += 1
        self.frames_received += n
        return n

    def flush(self) -> int:
        """Send the frames the nodes queued; returns how many."""
        frames = self.bank.drain()
        for msg in frames:
            try:
                self.bus.send(msg)
            except can.CanError as exc:
                raise BusError(f"cannot send 0x{msg.arbitration_id:03X} on the bus: {exc}") from None
        self.frames_sent += len(frames)
        return len(frames)

    def step(self) -> None:
        self.poll()
        self.chamber.step(self.dt, self.bank.advance(self.dt, self.chamber.gauge_pa))
        self.flush()

    def run(self, seconds: float, realtime: bool = False) -> None:
        """Step for ``seconds`` of bank time; with ``realtime`` sleep so bank time follows the wall clock."""
        steps = round(seconds / self.dt)
        start = time.perf_counter()
        t0 = self.bank.time
        for _ in range(steps):
            self.step()
            if realtime:
                lag = (self.bank.time - t0) - (time.perf_counter() - start)
                if lag > 0:
                    time.sleep(lag)

    async def run_async(self, seconds: float, realtime: bool = True) -> None:
        """As ``run``, yielding to the event loop after every step (and sleeping when ahead)."""
        steps = round(seconds / self.dt)
        start = time.perf_counter()
        t0 = self.bank.time
        for _ in range(steps):
            self.step()
            lag = (self.bank.time - t0) - (time.perf_counter() - start) if realtime else 0.0
            await asyncio.sleep(max(lag, 0.0))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run the 24 node emulators on a CAN bus (fixed volumes)")
    parser.add_argument("--interface", default="virtual")
    parser.add_argument("--channel", default="umarm")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    args = parser.parse_args(argv)
    try:
        bus = open_bus(args.interface, args.channel)
        try:
            BusDriver(NodeBank(), bus, dt=args.dt).run(args.seconds, realtime=True)
        finally:
            bus.shutdown()
    except UmarmError as exc:
        print(f"node_emulator.driver: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
