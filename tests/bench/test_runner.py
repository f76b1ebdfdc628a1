"""The emulated arm on a python-can virtual bus: plant + nodes + wire + faults + mocap, one bus handle.

The host side here is the plant's ``CyclicTargets`` (SYNC + targets + NMT START through the DBC), not
the umarm host -- that one runs against ``umarm bench`` in hil_tests/. Lock-step, so deterministic.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator

import can
import numpy as np
import pytest

from bench.node_coupling import CyclicTargets
from bench.runner import BenchRunner, EmulatedArm
from bench.scenario import parse_scenario
from dbc.names import NodeState
from dbc.protocol import load_protocol
from host.model import load_arm
from host.pose_source import PoseSource
from plant.mocap_emulation import MocapConfig
from plant.mocap_udp import MocapSender


@pytest.fixture(scope="module")
def arm_model():
    return load_arm("baseline")


@contextlib.contextmanager
def _pose() -> Iterator[PoseSource]:
    """The host's pose source on a free loopback port."""
    source = PoseSource("udp://127.0.0.1:0", clock=time.monotonic)
    try:
        yield source
    finally:
        source.close()


def _drive(runner: BenchRunner, host_bus: can.BusABC, seconds: float, p0: np.ndarray,
           reader: PoseSource | None = None) -> list[tuple[float, object]]:
    proto = load_protocol()
    host = CyclicTargets(proto)
    host.set_pressures(p0)
    rx = proto.receiver()
    got = []
    arm = runner.arm
    for _ in range(round(seconds / arm.dt)):
        for msg in host.due(arm.time, arm.bank.states):
            host_bus.send(msg)
        runner.step()
        if reader is not None:
            reader.poll()
        while (msg := host_bus.recv(timeout=0.0)) is not None:
            frame = rx.receive(msg)
            if frame is not None:
                got.append((arm.time, frame))
    return got


def test_bench_on_a_virtual_bus_regulates_and_reports(arm_model) -> None:
    _, p0 = arm_model.default_state()
    with can.Bus(interface="virtual", channel="bench-runner-1") as bench_bus, \
            can.Bus(interface="virtual", channel="bench-runner-1") as host_bus, \
            _pose() as reader, MocapSender(port=reader.port) as sender:
        arm = EmulatedArm(arm_model, mocap=MocapConfig(dropout_prob=0.0))
        runner = BenchRunner(arm, bench_bus, sender)
        got = _drive(runner, host_bus, 1.2, p0, reader)
        assert set(arm.bank.states) == {NodeState.OPERATIONAL}
        last = {f.node: f.signals["pressure"] for _, f in got if f.kind == "NODE_STATUS"}
        np.testing.assert_allclose([last[nn] for nn in range(1, 25)], p0 * 1e-3, atol=3.0)
        report = runner.report()
        # Per-cycle traffic of CONVENTIONS.md (46.4 % worst case at 150 Hz) plus heartbeats.
        assert 0.40 < report["wire"]["load"] < 0.52
        assert report["wire"]["latency"]["NODE_STATUS_24"]["max_ms"] < 6.67
        assert report["bus"]["frames_to_bus"] == report["frames"]["to_host"]
        assert reader.datagrams > 120 and reader.missing == 0 and reader.stale_datagrams == 0
        assert max(report["max_chamber_kpa"]) < 1.2 * p0.max() * 1e-3


def test_scenario_faults_reach_the_host_side(arm_model) -> None:
    _, p0 = arm_model.default_state()
    sc = parse_scenario({"faults": [
        {"type": "frame_loss", "start_s": 0.6, "duration_s": 0.2, "messages": ["NODE_STATUS_05"]},
        {"type": "mocap_dropout", "start_s": 0.6, "duration_s": 0.2}]}, "<test>")
    with can.Bus(interface="virtual", channel="bench-runner-2") as bench_bus, \
            can.Bus(interface="virtual", channel="bench-runner-2") as host_bus, \
            _pose() as reader, MocapSender(port=reader.port) as sender:
        arm = EmulatedArm(arm_model, sc, mocap=MocapConfig(dropout_prob=0.0))
        runner = BenchRunner(arm, bench_bus, sender)
        got = _drive(runner, host_bus, 1.0, p0, reader)
    t5 = np.array([t for t, f in got if f.name == "NODE_STATUS_05"])
    assert not np.any((t5 > 0.605) & (t5 < 0.8))
    assert np.any(t5 > 0.81)
    assert reader.missing == pytest.approx(24, abs=1)  # 0.2 s of 120 Hz samples
    counts = runner.report()["faults"]["counts"]
    assert counts["faults[0] frame_loss"]["lost NODE_STATUS_05"] == 30  # 0.2 s at 150 Hz


def test_wait_for_host_ignores_echoes_and_keeps_the_clock_stopped(arm_model) -> None:
    proto = load_protocol()
    with can.Bus(interface="virtual", channel="bench-runner-3") as bench_bus, \
            can.Bus(interface="virtual", channel="bench-runner-3") as host_bus:
        runner = BenchRunner(EmulatedArm(arm_model, with_mocap=False), bench_bus)
        assert not runner.wait_for_host(0.05)
        host_bus.send(proto.sender("NODE_STATUS_03").encode(
            {"pressure": 0.0, "valve_cmd": 0.0, "state": 2, "fault": 0}))  # looks like our own echo
        host_bus.send(proto.sender("HOST_SYNC").encode({"cycle": 0, "host_time_us": 0}))
        assert runner.wait_for_host(1.0)
        assert (runner.echoes_ignored, runner.frames_from_bus, runner.arm.time) == (1, 1, 0.0)
