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
    the bench tests need: NMT START once the nodes have booted, then SYNC + 5 targets every cycle.
    """

    def __init__(self, bench, proto: Protocol, volume_ml: float = 100.0) -> None:
        from node_emulator.chamber import FixedVolumeChamber

        self.bench = bench
        self.proto = proto
        cfg = bench.bank.cfg
        self.chamber = FixedVolumeChamber(volume_ml, bench.bank.n, cfg.supply.temperature_k,
                                          cfg.supply.atmosphere_kpa_abs)
        self.nmt_tx = proto.sender("HOST_NMT")
        self.sync_tx = proto.sender("HOST_SYNC")
        self.targets_tx = proto.targets_sender()
        self.rx = proto.receiver()
        self.received = []  # (receive time, DecodedFrame)
        self.cycle = 0

    def nmt(self, command: int, node_id: int = 0) -> None:
        self.bench.from_host(self.nmt_tx.encode({"command": int(command), "node_id": node_id}))

    def run(self, seconds: float, targets_kpa: float | None = 100.0, dt: float = 1e-3,
            rate_hz: float = 150.0, send: bool = True) -> None:
        """Run ``seconds`` of bench time in steps of dt; with ``send`` the cyclic frames go out."""
        import numpy as np

        steps = round(seconds / dt)
        every = max(1, round(1.0 / (rate_hz * dt)))
        for _ in range(steps):
            if self.cycle_due(every) and send:
                self.bench.from_host(self.sync_tx.encode({"cycle": self.cycle % 65536, "host_time_us": 0}))
                if targets_kpa is not None:
                    for m in self.targets_tx.encode(np.full(24, targets_kpa)):
                        self.bench.from_host(m)
            self.chamber.step(dt, self.bench.advance(dt, self.chamber.gauge_pa))
            for msg in self.bench.take_to_host():
                frame = self.rx.receive(msg)
                if frame is not None:
                    self.received.append((msg.timestamp, frame))

    def run_until(self, t_end: float, **kwargs) -> None:
        self.run(max(t_end - self.bench.time, 0.0), **kwargs)

    _step = 0

    def cycle_due(self, every: int) -> bool:
        due = self._step % every == 0
        self._step += 1
        if due:
            self.cycle += 1
        return due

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
