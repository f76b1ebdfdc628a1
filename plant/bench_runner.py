"""The emulated arm on a bus: plant + 24 node emulators + mocap on one python-can handle.

This is what a host (``socketcan``/``can0`` on the real arm) talks to on the bench: the nodes answer on
the bus exactly as the valve nodes would, the mocap datagrams arrive on loopback as from the mocap bridge.
One bus handle receives everything and the bank dispatches by ID (DESIGN.md: 24 handles cannot keep up).

Per physics step: hand every waiting frame to the nodes, step nodes and plant together, send what the
nodes queued, publish mocap. I/O only; the physics is in ``plant.arm_plant`` and ``node_emulator``.

Standalone: ``python -m plant.bench_runner --interface virtual --channel umarm --seconds 10 --realtime``.
"""

from __future__ import annotations

import argparse
import sys

import can

from host.errors import UmarmError
from plant.arm_plant import ArmPlant
from plant.mocap_emulation import MocapConfig
from plant.mocap_stream import MocapStream
from plant.mocap_udp import DEFAULT_PORT, MocapSender
from plant.node_coupling import NodeDrivenPlant
from plant.pacing import PacingReport, run_lockstep, run_realtime


class PlantBench:
    def __init__(self, plant: ArmPlant, bus: can.BusABC, mocap: MocapStream | None = None) -> None:
        self.plant = plant
        self.bus = bus
        self.nodes = NodeDrivenPlant(plant)
        self.mocap = mocap
        self.frames_in = 0
        self.frames_out = 0

    def step(self) -> None:
        recv, receive = self.bus.recv, self.nodes.receive
        while (msg := recv(timeout=0.0)) is not None:
            receive(msg)
            self.frames_in += 1
        self.nodes.step()
        for msg in self.nodes.drain():
            try:
                self.bus.send(msg)
            except can.CanError as exc:
                raise UmarmError(f"bench bus: cannot send 0x{msg.arbitration_id:03X}: {exc}") from exc
            self.frames_out += 1
        if self.mocap is not None:
            self.mocap.after_step()

    def run(self, seconds: float, realtime: bool = False) -> PacingReport:
        dt = self.plant.dt
        if realtime:
            return run_realtime(self.step, dt, seconds)
        return run_lockstep(self.step, dt, round(seconds / dt))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m plant.bench_runner", description=__doc__.splitlines()[0])
    ap.add_argument("--arm", default="baseline")
    ap.add_argument("--interface", default="virtual", help="python-can interface (virtual, udp_multicast, "
                                                           "socketcan)")
    ap.add_argument("--channel", default="umarm")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--realtime", action="store_true", help="pace to the wall clock (default: lock-step)")
    ap.add_argument("--mocap-port", type=int, default=DEFAULT_PORT, help="loopback UDP port (0 = no mocap)")
    ap.add_argument("--mocap-rate", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        try:
            bus = can.Bus(interface=args.interface, channel=args.channel)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise UmarmError(f"cannot open CAN bus interface={args.interface!r} channel={args.channel!r}: "
                             f"{exc}") from None
        plant = ArmPlant(args.arm)
        sender = MocapSender(args.mocap_port) if args.mocap_port else None
        cfg = MocapConfig(rate_hz=args.mocap_rate, seed=args.seed)
        mocap = MocapStream(plant, sender, cfg) if sender is not None else None
        try:
            report = PlantBench(plant, bus, mocap).run(args.seconds, args.realtime)
        finally:
            bus.shutdown()
            if sender is not None:
                sender.close()
    except UmarmError as exc:
        print(f"bench_runner: error: {exc}", file=sys.stderr)
        return exc.exit_code
    print(report.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
