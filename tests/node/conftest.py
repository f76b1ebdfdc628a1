"""A minimal in-process host for the node tests: real DBC senders/receiver, real bank, real chambers."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from dbc.names import NmtCommand
from dbc.protocol import Protocol, load_protocol
from dbc.receiver import DecodedFrame
from node_emulator.bank import NodeBank
from node_emulator.chamber import FixedVolumeChamber
from node_emulator.config import NodeConfig, load_config


class Host:
    """Drives a NodeBank lock-step like the real host would over the bus, and decodes what the nodes send."""

    def __init__(self, bank: NodeBank, proto: Protocol, volume_ml: float = 100.0) -> None:
        self.bank = bank
        self.proto = proto
        cfg = bank.cfg
        self.chamber = FixedVolumeChamber(volume_ml, bank.n, cfg.supply.temperature_k,
                                          cfg.supply.atmosphere_kpa_abs)
        self.nmt_tx = proto.sender("HOST_NMT")
        self.sync_tx = proto.sender("HOST_SYNC")
        self.estop_tx = proto.sender("HOST_ESTOP")
        self.targets_tx = proto.targets_sender()
        self.rx = proto.receiver()
        self.received: list[DecodedFrame] = []
        self.cycle = 0

    def nmt(self, command: NmtCommand, node_id: int = 0) -> None:
        self.bank.receive(self.nmt_tx.encode({"command": int(command), "node_id": node_id}))

    def estop(self, reason: int = 1) -> None:
        self.bank.receive(self.estop_tx.encode({"reason": reason}))

    def sync(self) -> None:
        self.bank.receive(self.sync_tx.encode({"cycle": self.cycle % 65536,
                                               "host_time_us": int(self.bank.time * 1e6) % 2**32}))
        self.cycle += 1

    def targets(self, kpa: Sequence[float] | float) -> None:
        for frame in self.targets_tx.encode(np.broadcast_to(np.asarray(kpa, float), (self.bank.n,))):
            self.bank.receive(frame)

    def collect(self) -> None:
        for msg in self.bank.drain():
            frame = self.rx.receive(msg)
            assert frame is not None, f"node frame 0x{msg.arbitration_id:03X} failed the host's checks"
            self.received.append(frame)

    def run(self, seconds: float, targets: Sequence[float] | float | None = None, rate_hz: float = 150.0,
            dt: float = 1e-3, sync: bool = True) -> None:
        """Run the bank; every 1/rate_hz send the targets (if given) and a SYNC."""
        steps = round(seconds / dt)
        every = max(1, round(1.0 / (rate_hz * dt)))
        for k in range(steps):
            if k % every == 0:
                if targets is not None:
                    self.targets(targets)
                if sync:
                    self.sync()
            self.chamber.step(dt, self.bank.advance(dt, self.chamber.gauge_pa))
            self.collect()

    def frames(self, kind: str, node: int | None = None) -> list[DecodedFrame]:
        return [f for f in self.received if f.kind == kind and (node is None or f.node == node)]


@pytest.fixture(scope="session")
def proto() -> Protocol:
    return load_protocol()


@pytest.fixture(scope="session")
def cfg() -> NodeConfig:
    return load_config()


@pytest.fixture(scope="session")
def make_host(proto: Protocol) -> Callable[..., Host]:
    """Factory: a Host around a fresh NodeBank built from the given config."""

    def make(config: NodeConfig, volume_ml: float = 100.0) -> Host:
        return Host(NodeBank(config, proto), proto, volume_ml)

    return make


@pytest.fixture
def host(cfg: NodeConfig, make_host: Callable[..., Host]) -> Host:
    return make_host(cfg)


@pytest.fixture
def operational(host: Host) -> Host:
    """All nodes booted and started, regulating 100 kPa."""
    host.run(0.06)
    host.nmt(NmtCommand.START)
    host.run(0.3, targets=100.0)
    return host
