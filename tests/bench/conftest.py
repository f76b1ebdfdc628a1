"""Shared fixtures of the bench tests: the packaged protocol (immutable, loaded once)."""

from __future__ import annotations

import pytest

from dbc.protocol import Protocol, load_protocol


@pytest.fixture(scope="session")
def proto() -> Protocol:
    return load_protocol()


class BenchHost:
    """A minimal in-process host driving a BenchBus lock-step: real DBC senders and a checking receiver.

    Not the umarm host (that one is tested against the bench in hil_tests/); just the cyclic traffic
    the bench tests need, from ``bench.node_coupling.CyclicTargets`` (SYNC + 5 targets per cycle,
    encoded through the DBC) with its automatic NMT START off: the tests script the node states, so
    NMT goes out only when they call ``nmt`` (``start`` does it once the nodes have booted).
    """

    def __init__(self, bench, proto: Protocol, volume_ml: float = 100.0) -> None:
        from bench.node_coupling import CyclicTargets
        from node_emulator.chamber import FixedVolumeChamber

        self.bench = bench
        self.proto = proto
        cfg = bench.bank.cfg
        self.chamber = FixedVolumeChamber(volume_ml, bench.bank.n, cfg.supply.temperature_k,
                                          cfg.supply.atmosphere_kpa_abs)
        self.cyclic = CyclicTargets(proto, auto_start=False)
        self.rx = proto.receiver()
        self.received = []  # (receive time, DecodedFrame)

    def nmt(self, command: int, node_id: int = 0) -> None:
        self.bench.from_host(self.cyclic.nmt(command, self.bench.time, node_id))

    def run(self, seconds: float, targets_kpa: float | object | None = 100.0, dt: float = 1e-3,
            rate_hz: float = 150.0, send: bool = True) -> None:
        """Run ``seconds`` of bench time in steps of dt; with ``send`` the cyclic frames go out.

        A cycle starts on a step: every round(1 / (rate_hz dt)) steps (7 ms at the defaults), so the
        tests can predict each frame's phase exactly. Without ``send`` the cycles are skipped, not sent
        later as a burst.
        """
        import numpy as np

        self.cyclic.period = max(1, round(1.0 / (rate_hz * dt))) * dt
        self.cyclic.set_pressures(None if targets_kpa is None else
                                  np.broadcast_to(np.asarray(targets_kpa, dtype=float), (24,)) * 1e3)
        for _ in range(round(seconds / dt)):
            if send:
                for msg in self.cyclic.due(self.bench.time, self.bench.bank.states):
                    self.bench.from_host(msg)
            self.chamber.step(dt, self.bench.advance(dt, self.chamber.gauge_pa))
            for msg in self.bench.take_to_host():
                frame = self.rx.receive(msg)
                if frame is not None:
                    self.received.append((msg.timestamp, frame))

    def run_until(self, t_end: float, **kwargs) -> None:
        self.run(max(t_end - self.bench.time, 0.0), **kwargs)

    def start(self) -> None:
        """Boot (0.06 s), NMT START all, settle at 100 kPa until t = 0.4 s."""
        self.run(0.06, targets_kpa=None)
        self.nmt(1)
        self.run_until(0.4)

    def frames(self, kind: str, node: int | None = None, since: float = -1.0) -> list:
        return [f for t, f in self.received
                if f.kind == kind and (node is None or f.node == node) and t >= since]


@pytest.fixture
def make_bench(proto: Protocol):
    """Factory: BenchHost around a fresh NodeBank + BenchBus for a scenario (None = no faults)."""
    from bench.bus_side import BenchBus
    from node_emulator.bank import NodeBank

    def make(scenario=None, **kwargs) -> BenchHost:
        return BenchHost(BenchBus(NodeBank(protocol=proto), scenario, **kwargs), proto)

    return make
