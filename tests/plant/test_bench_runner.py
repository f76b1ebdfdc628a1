"""The emulated arm on a python-can virtual bus: a host-side handle drives it and reads mocap on loopback."""

import can
import numpy as np

from dbc.names import NodeState
from dbc.protocol import load_protocol
from host.model import ArmModel
from plant.arm_plant import ArmPlant
from plant.bench_runner import PlantBench
from plant.mocap_emulation import MocapConfig
from plant.mocap_stream import MocapStream
from plant.mocap_udp import MocapReader, MocapSender
from plant.node_coupling import CyclicTargets


def test_host_on_the_bus_regulates_the_plant_and_sees_status_and_poses(arm: ArmModel) -> None:
    proto = load_protocol()
    _, p0 = arm.default_state()
    with can.Bus(interface="virtual", channel="plant-bench-test") as bench_bus, \
            can.Bus(interface="virtual", channel="plant-bench-test") as host_bus, \
            MocapReader(port=0) as reader, MocapSender(port=reader.port) as sender:
        plant = ArmPlant(arm)
        bench = PlantBench(plant, bench_bus, MocapStream(plant, sender, MocapConfig(dropout_prob=0.0)))
        host = CyclicTargets(proto)
        host.set_pressures(p0)
        rx = proto.receiver()
        pressures = {}
        for _ in range(750):  # 1.5 s
            for msg in host.due(plant.time, bench.nodes.bank.states):
                host_bus.send(msg)
            bench.step()
            reader.poll()
            while (msg := host_bus.recv(timeout=0.0)) is not None:
                frame = rx.receive(msg)
                if frame is not None and frame.kind == "NODE_STATUS":
                    pressures[frame.node] = float(frame.signals["pressure"])
        assert set(bench.nodes.bank.states) == {NodeState.OPERATIONAL}
        assert len(pressures) == 24
        np.testing.assert_allclose([pressures[nn] for nn in range(1, 25)], p0 * 1e-3, atol=2.0)
        frame = reader.latest
        assert frame is not None and reader.stats.received > 170 and reader.stats.missing == 0
        assert abs(frame.timestamp_s - plant.time) < 0.02
