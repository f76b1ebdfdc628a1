"""Fault injectors against the real node bank, through the wire model, with a minimal in-process host.

Each test runs about a second of simulated time lock-step and asserts what the fault must do -- and
that the frames it removed are counted, never silently missing.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.scenario import parse_scenario
from dbc.names import NodeState


def _scenario(*faults: dict, seed: int = 0, **bus):
    data = {"scenario": {"name": "t", "seed": seed}, "faults": list(faults)}
    if bus:
        data["bus"] = bus
    return parse_scenario(data, "<test>")


def test_status_loss_removes_exactly_the_counted_frames(make_bench) -> None:
    h = make_bench(_scenario({"type": "frame_loss", "start_s": 0.4, "duration_s": 0.2,
                              "messages": ["NODE_STATUS_05"], "probability": 1.0}))
    h.start()
    h.run(0.4)
    h.run(0.005, send=False)  # let the last cycle's frames leave the wire
    times5 = [t for t, f in h.received if f.name == "NODE_STATUS_05"]
    gap = np.diff(times5).max()
    assert 0.19 < gap < 0.22  # nothing from node 5 during the 0.2 s window
    lost = h.bench.faults.log.counts["faults[0] frame_loss"]["lost NODE_STATUS_05"]
    # The first frame after the gap is a counter skip: the receiver drops it and resynchronises.
    assert h.rx.rejected_by_message("NODE_STATUS_05") == {"counter_skip": 1}
    assert len(times5) + lost + 1 == h.bench.bank.node(5).sent["status"]
    # The other nodes were not touched.
    assert len(h.frames("NODE_STATUS", 6)) == h.bench.bank.node(6).sent["status"]
    assert h.rx.rejected_total == 1


def test_latency_on_host_frames_delays_the_status_replies(make_bench) -> None:
    def phase(h) -> float:
        t = [t for t, f in h.received if f.name == "NODE_STATUS_01"][-20:]
        return float(np.median(np.mod(t, 0.007)))  # BenchHost cycles every 7 steps of 1 ms

    base = make_bench()
    base.start()
    delayed = make_bench(_scenario({"type": "latency", "start_s": 0.0, "direction": "host_to_nodes",
                                    "latency_s": 0.002}))
    delayed.start()
    # SYNC (135 bits), the 5 targets frames (lower IDs, queued with SYNC), then its own 95 bits.
    assert phase(base) == pytest.approx(0.000905, abs=1e-6)
    assert phase(delayed) == pytest.approx(0.002905, abs=1e-6)


def test_corrupted_crc_is_caught_by_the_addressed_nodes_only(make_bench) -> None:
    h = make_bench(_scenario({"type": "corrupt_crc", "start_s": 0.4, "duration_s": 0.1,
                              "messages": ["HOST_TARGETS_2"], "mode": "crc"}))
    h.start()
    h.run(0.15)
    done = h.bench.faults.log.counts["faults[0] corrupt_crc"]["crc HOST_TARGETS_2"]
    assert done > 5
    for nn in range(6, 11):  # HOST_TARGETS_2 carries muscles 5..9 = nodes 6..10
        assert h.bench.bank.node(nn).rx.rejected_by_reason()["crc"] == done
    assert h.bench.bank.node(1).rx.rejected_by_reason()["crc"] == 0


def test_bitflip_is_rejected_by_some_check(make_bench) -> None:
    h = make_bench(_scenario({"type": "corrupt_crc", "start_s": 0.4, "duration_s": 0.1,
                              "messages": ["NODE_STATUS_03"], "mode": "bitflip"}))
    h.start()
    h.run(0.15)
    flipped = h.bench.faults.log.counts["faults[0] corrupt_crc"]["bitflip NODE_STATUS_03"]
    rejected = sum(h.rx.rejected_by_reason().values())
    assert flipped > 5
    assert rejected >= flipped  # CRC-8 catches every single-bit error; a skip may follow


def test_counter_repeat_passes_crc_and_fails_the_counter_check(make_bench) -> None:
    h = make_bench(_scenario({"type": "corrupt_counter", "start_s": 0.4, "duration_s": 0.1,
                              "messages": ["NODE_STATUS_03"], "probability": 0.5, "mode": "repeat"},
                             seed=3))
    h.start()
    h.run(0.15)
    reasons = h.rx.rejected_by_reason()
    n = h.bench.faults.log.counts["faults[0] corrupt_counter"]["counter repeat NODE_STATUS_03"]
    assert reasons["crc"] == 0
    assert reasons["counter_repeat"] == n > 5  # every repeated counter is one rejection
    assert reasons["counter_skip"] > 0  # the true counter after a repeat looks like a skip


def test_dropout_node_goes_silent_and_its_watchdog_makes_it_safe(make_bench) -> None:
    h = make_bench(_scenario({"type": "node_dropout", "start_s": 0.4, "duration_s": 0.6, "nodes": [7]}))
    h.start()
    h.run(0.7)
    assert not [f for t, f in h.received if f.node == 7 and 0.405 < t < 1.0]
    assert h.bench.bank.node(7).state == NodeState.SAFE  # firmware ran on: no targets for 0.5 s
    assert h.bench.bank.node(8).state == NodeState.OPERATIONAL
    assert h.bench.hooks.discarded[7] > 0
    h.run(0.2)  # back on the bus: its heartbeat reports SAFE
    beats = [f for t, f in h.received if f.name == "NODE_HEARTBEAT_07" and t > 1.0]
    assert beats and beats[-1].signals["state"] == NodeState.SAFE


def test_reboot_returns_in_boot_then_pre_operational(make_bench) -> None:
    h = make_bench(_scenario({"type": "node_reboot", "start_s": 0.4, "duration_s": 0.2, "nodes": [8]}),
                   keep_transmissions=True)
    h.start()
    h.run_until(0.65)  # off from 0.4 s; the power comes back at 0.6 s
    h.run_until(0.75)
    beats = [tx.msg for tx in h.bench.transmissions if tx.name == "NODE_HEARTBEAT_08" and tx.start >= 0.6]
    first = h.proto.message("NODE_HEARTBEAT_08").decode(bytes(beats[0].data), decode_choices=False)
    assert (first["state"], first["alive"]) == (NodeState.BOOT, 0)  # boot-up heartbeat, fresh counter
    # The host's receiver takes the boot-up frame as the node's restart: accepted, counters resynchronised,
    # nothing of node 8 rejected before or after it.
    assert h.rx.restarts == 1
    assert not h.rx.rejected_by_message("NODE_HEARTBEAT_08")
    assert not h.rx.rejected_by_message("NODE_STATUS_08")
    boot = next(f for t, f in h.received if f.name == "NODE_HEARTBEAT_08" and t > 0.6)
    assert boot.signals["state"] == NodeState.BOOT
    assert h.bench.bank.node(8).state == NodeState.PRE_OPERATIONAL
    assert not [f for t, f in h.received if f.node == 8 and 0.405 < t < 0.6]


def test_babbling_node_starves_lower_priority_frames(make_bench) -> None:
    h = make_bench(_scenario({"type": "babbling_node", "start_s": 0.4, "duration_s": 0.1, "nodes": [2]}))
    h.start()
    h.bench.wire.reset_stats()
    h.run(0.1)
    stats = h.bench.wire.stats()
    assert stats.load > 0.99  # the bus never idles
    window = [f.name for t, f in h.received if 0.402 < t < 0.5]
    assert "NODE_STATUS_24" not in window and "HOST_TARGETS_1" not in window
    assert "NODE_EMCY_02" in window
    h.run(0.1)
    assert [t for t, f in h.received if f.name == "NODE_STATUS_24" and t > 0.5]


def test_bus_off_puts_error_frames_on_the_bus_then_silence(make_bench) -> None:
    h = make_bench(_scenario({"type": "bus_off", "start_s": 0.4, "duration_s": 0.1, "nodes": [4],
                              "error_frames": 32}))
    h.start()
    h.run(0.15)
    assert h.rx.rejected_by_reason()["frame_type"] == 32  # the host saw the error frames
    assert not [f for t, f in h.received if f.node == 4 and 0.41 < t < 0.5]
    assert [f for t, f in h.received if f.node == 4 and t > 0.5]


def test_stuck_valve_and_sensor_faults_act_and_clear(make_bench) -> None:
    h = make_bench(_scenario(
        {"type": "stuck_valve", "start_s": 0.4, "duration_s": 0.1, "nodes": [6]},
        {"type": "sensor_bias", "start_s": 0.4, "nodes": [9], "bias_kpa": 20.0},
        {"type": "sensor_drift", "start_s": 0.4, "duration_s": 0.2, "nodes": [9, 10], "rate_kpa_s": 50.0}))
    h.start()
    h.run(0.05)
    hw = h.bench.bank.hardware
    assert hw.valve.stuck[5] and not hw.valve.stuck[6]
    assert hw.sensor.extra_offset_kpa[9] == pytest.approx(50.0 * 0.049, abs=1e-6)
    h.run(0.5)
    assert not hw.valve.stuck[5]
    assert hw.sensor.extra_offset_kpa[8] == 20.0 and hw.sensor.extra_offset_kpa[9] == 0.0
    # The regulator holds the *measured* 100 kPa, so the real chamber sits 20 kPa low.
    p = h.chamber.gauge_pa * 1e-3
    assert p[8] == pytest.approx(80.0, abs=3.0)
    assert p[10] == pytest.approx(100.0, abs=3.0)


def test_lockstep_runs_repeat_exactly(make_bench) -> None:
    sc = _scenario({"type": "frame_loss", "start_s": 0.1, "probability": 0.05},
                   {"type": "latency", "start_s": 0.1, "latency_s": 0.0, "jitter_s": 0.001}, seed=11,
                   stuffing="actual")
    runs = []
    for _ in range(2):
        h = make_bench(sc)
        h.run(0.3)
        runs.append(([(t, f.name, f.signals.get("pressure")) for t, f in h.received],
                     h.bench.faults.log.counts))
    assert runs[0] == runs[1]
    assert runs[0][1]["faults[0] frame_loss"]
