"""``umarm commission``: check every node, tube and sensor one muscle at a time, before the first closed loop.

    umarm commission --bus socketcan:can0 --pose udp://127.0.0.1:47120 --arm baseline [--max-kpa 40]
    umarm commission --bench [--scenario bench/scenarios/commission/miswired_07_08.toml] [--json]

The procedure is ``host.commission`` (listen, start, offsets, balanced pretension at 0.75 x --max-kpa,
then each node stepped to --max-kpa and back while the pose shows which joint moved); ``--bench`` runs it
in virtual time against the emulated arm with the scenario's faults (``bench.commission``). Prints one
line per node (pass, or what is wrong); exit 0 when every node passed, 1 on any failure, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys

from tools.argtypes import positive_float


def _nodes(text: str) -> tuple[int, ...]:
    """``1-8,13`` -> (1, ..., 8, 13)."""
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, sep, hi = part.partition("-")
            out += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected node numbers like 1-8,13, got {text!r}") from None
    return tuple(out)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", help="INTERFACE[:CHANNEL] of the real arm, e.g. socketcan:can0")
    p.add_argument("--pose", help="the pose bridge's stream, udp://127.0.0.1:PORT (with --bus)")
    p.add_argument("--bench", action="store_true",
                   help="run against the emulated arm in virtual time (no --bus/--pose)")
    p.add_argument("--scenario", help="with --bench: scenario TOML with the faults to inject")
    p.add_argument("--arm", default="baseline", help="arm morphology (default baseline)")
    p.add_argument("--max-kpa", type=positive_float, default=40.0,
                   help="the step pressure (default 40 kPa; the pretension is 0.75 x this)")
    p.add_argument("--nodes", type=_nodes, help="commission only these nodes, e.g. 5-8 (default all 24)")
    p.add_argument("--json", action="store_true", help="print the report as JSON instead of the table")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from host.commission import CommissionConfig, format_table
    from host.model import load_arm
    from umarm_errors import UmarmError

    if args.bench == bool(args.bus):
        raise UmarmError("give --bench (the emulated arm) or --bus and --pose (the real arm), not both or "
                         "neither")
    if args.scenario and not args.bench:
        raise UmarmError("--scenario is for --bench (faults are injected on the bench side)")
    arm = load_arm(args.arm)
    cfg = replace(CommissionConfig(max_kpa=args.max_kpa), **({"nodes": args.nodes} if args.nodes else {}))
    cfg.check(arm)

    def log(line: str) -> None:
        print(f"umarm commission: {line}", file=sys.stderr, flush=True)

    if args.bench:
        from bench.commission import commission_bench

        report, _bench = commission_bench(arm, args.scenario, cfg, log)
        where = f"bench{' scenario ' + args.scenario if args.scenario else ''}, virtual time"
    else:
        if not args.pose:
            raise UmarmError("--bus needs --pose udp://ADDRESS:PORT (the pose bridge's stream)")
        report = _run_real(arm, args.bus, args.pose, cfg, log)
        where = args.bus
    out = report.as_dict()
    if args.json:
        print(json.dumps(out))
    else:
        for line in format_table(report):
            print(line)
        failed = ", ".join(f"{n:02d}" for n in out["failed_nodes"])
        early = f"; {report.stopped_early}" if report.stopped_early else ""
        verdict = "PASS" if report.passed else f"FAIL: node(s) {failed}{early}"
        print(f"umarm commission: {len(report.nodes)} nodes on {where}, {report.simulated_s:.1f} s, "
              f"step {report.base_kpa:g} -> {report.max_kpa:g} kPa: {verdict}")
    return 0 if report.passed else 1


def _run_real(arm: object, bus_text: str, pose_url: str, cfg: object, log: object) -> object:
    import asyncio

    from dbc.protocol import load_protocol
    from host.can_io import open_bus
    from host.commission import Commissioning
    from host.pose_source import PoseSource

    proto = load_protocol()
    pose = PoseSource(pose_url)
    bus = None
    try:
        bus = open_bus(bus_text, proto.bitrate)
        com = Commissioning(arm, bus, pose, proto, cfg, log)  # type: ignore[arg-type]
        return asyncio.run(com.run())
    finally:
        pose.close()
        if bus is not None:
            bus.shutdown()
