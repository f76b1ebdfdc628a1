"""Speed figures of the node bank (printed, never asserted in tests): ``python -m benchmarks.node_bank_speed``

Measures, on this machine, the cost the plant pays per lock-step: ``NodeBank.advance`` for all 24 nodes
at a 1 ms plant step, the frame path of one 150 Hz bus cycle (5 target frames + SYNC in, 24 status
frames out), and the resulting real-time factor of bank + fixed-volume chambers alone.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from dbc.protocol import load_protocol
from node_emulator.bank import NodeBank
from node_emulator.chamber import FixedVolumeChamber
from node_emulator.volumes import standalone_volumes_ml


def run(seconds: float = 3.0, dt: float = 1e-3, rate_hz: float = 150.0) -> dict[str, float]:
    proto = load_protocol()
    bank = NodeBank(protocol=proto)
    cfg = bank.cfg
    ch = FixedVolumeChamber(standalone_volumes_ml(cfg), bank.n, cfg.supply.temperature_k,
                            cfg.supply.atmosphere_kpa_abs)
    sync, nmt, tx = proto.sender("HOST_SYNC"), proto.sender("HOST_NMT"), proto.targets_sender()
    targets = np.linspace(20.0, 380.0, bank.n)
    steps = round(seconds / dt)
    period = 1.0 / rate_hz
    # Pre-encode the host's frames so only the bank is timed.
    n_cycles = int(seconds * rate_hz) + 2
    cycles = [[*tx.encode(targets), sync.encode({"cycle": c % 65536, "host_time_us": 0})]
              for c in range(n_cycles)]
    bank.receive(nmt.encode({"command": 1, "node_id": 0}))
    t_adv = t_rx = 0.0
    frames_out = 0
    next_cycle, c = 0.0, 0
    wall0 = time.perf_counter()
    for _ in range(steps):
        if bank.time >= next_cycle:
            a = time.perf_counter()
            for f in cycles[c]:
                bank.receive(f)
            frames_out += len(bank.drain())
            t_rx += time.perf_counter() - a
            c += 1
            next_cycle += period
        a = time.perf_counter()
        mdot = bank.advance(dt, ch.gauge_pa)
        t_adv += time.perf_counter() - a
        ch.step(dt, mdot)
    wall = time.perf_counter() - wall0
    frames_out += len(bank.drain())
    return {
        "sim_seconds": seconds,
        "plant_dt_s": dt,
        "advance_us_per_step": 1e6 * t_adv / steps,
        "bus_cycle_us": 1e6 * t_rx / max(c, 1),
        "frames_out_per_sim_s": frames_out / seconds,
        "realtime_factor_bank_and_chambers": seconds / wall,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    res = run(args.seconds, args.dt)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            print(f"{k:38s} {v:10.4g}")


if __name__ == "__main__":
    main()
