"""The bench's wiring faults act as the hardware would: ``miswired``, ``sensor_dead``, ``sensor_inverted``.

On the node bank with 24 fixed-volume chambers (no plant: what the tubes and sensors do is the question),
driven by the DBC-encoded cyclic frames of ``tests/bench/conftest.BenchHost``.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.scenario import parse_scenario
from dbc.names import FaultFlag, NodeState, status_name
from umarm_errors import ConfigError


def _scenario(*faults: dict) -> object:
    return parse_scenario({"scenario": {"name": "wiring"}, "faults": list(faults)}, "<test>")


def test_swapped_tubes_put_each_nodes_valve_and_sensor_on_the_other_chamber(make_bench) -> None:
    h = make_bench(_scenario({"type": "miswired", "start_s": 0.0, "nodes": [7, 8]}))
    h.start()
    targets = np.full(24, 50.0)
    targets[6] = 150.0  # node 07
    h.run(0.6, targets_kpa=targets)
    chamber_kpa = h.chamber.gauge_pa * 1e-3
    assert chamber_kpa[7] == pytest.approx(150.0, abs=3.0)  # muscle 8's chamber: node 07's tube
    assert chamber_kpa[6] == pytest.approx(50.0, abs=3.0)
    status = {nn: h.frames("NODE_STATUS", nn)[-1].signals["pressure"] for nn in (6, 7, 8, 9)}
    assert status[7] == pytest.approx(150.0, abs=3.0)  # node 07 reports its tube: the pressure it made
    assert status[8] == pytest.approx(50.0, abs=3.0)
    assert np.abs(np.delete(chamber_kpa, [6, 7]) - 50.0).max() < 3.0  # nothing else changed


def test_a_dead_sensor_reads_zero_while_the_chamber_fills_and_an_inverted_one_faults(make_bench) -> None:
    h = make_bench(_scenario({"type": "sensor_dead", "start_s": 0.0, "nodes": [5]},
                             {"type": "sensor_inverted", "start_s": 0.0, "nodes": [8]}))
    h.start()
    h.run(0.3, targets_kpa=30.0)
    bank = h.bench.bank
    assert bank.measured_kpa[4] == 0.0  # the 0 kPa code, exactly: in range, no fault flag
    assert h.chamber.gauge_pa[4] * 1e-3 > 100.0  # while the regulator fills the chamber
    assert bank.nodes[4].state == NodeState.OPERATIONAL
    assert bank.nodes[7].state == NodeState.FAULT
    assert bank.nodes[7].flags & FaultFlag.SENSOR_FAULT
    healthy = np.delete(h.chamber.gauge_pa * 1e-3, [4, 7])
    assert np.abs(healthy - 30.0).max() < 3.0


def test_miswired_takes_exactly_two_nodes() -> None:
    with pytest.raises(ConfigError, match=r"faults\[0\]\.nodes = \[1, 2, 3\]: expected exactly 2 nodes"):
        _scenario({"type": "miswired", "start_s": 0.0, "nodes": [1, 2, 3]})
    with pytest.raises(ConfigError, match=r"faults\[0\]\.mode = 'ids'"):
        _scenario({"type": "miswired", "start_s": 0.0, "nodes": [1, 2], "mode": "ids"})


def test_a_node_set_to_another_id_drives_its_own_muscle_from_that_ids_target(make_bench) -> None:
    """Node 07 set to ID 08: it takes muscle 8's target but fills its own chamber (its tube is right);
    ID 07 goes silent from power-on and ID 08's frames come from two nodes, alive counters repeating."""
    h = make_bench(_scenario({"type": "miswired", "mode": "node_id", "start_s": 0.0, "nodes": [7, 8]}))
    h.start()
    targets = np.full(24, 50.0)
    targets[7] = 150.0  # muscle 8's slot: nodes 07 and 08 both regulate to it
    targets[6] = 20.0  # muscle 7's slot: no node takes it
    h.run(0.6, targets_kpa=targets)
    chamber_kpa = h.chamber.gauge_pa * 1e-3
    assert chamber_kpa[6] == pytest.approx(150.0, abs=3.0)
    assert chamber_kpa[7] == pytest.approx(150.0, abs=3.0)
    assert np.abs(np.delete(chamber_kpa, [6, 7]) - 50.0).max() < 3.0
    assert h.frames("NODE_STATUS", 7) == [] and h.frames("NODE_HEARTBEAT", 7) == []
    assert h.bench.bank.nodes[6].nn == 8 and h.bench.bank.nodes[6].i == 6
    repeated = h.rx.rejected_by_message(status_name(8))
    accepted = len(h.frames("NODE_STATUS", 8))
    own = len(h.frames("NODE_STATUS", 9))
    print(f"ID 08 status frames: {accepted} accepted, rejected {repeated}; node 09: {own}")
    # both answer every SYNC with the same alive counter: the second of each pair is a repeat
    assert repeated == {"counter_repeat": own} and accepted == own


def test_a_node_id_set_right_again_returns_after_its_reboot(make_bench) -> None:
    h = make_bench(_scenario({"type": "miswired", "mode": "node_id", "start_s": 0.0, "duration_s": 0.5,
                              "nodes": [7, 8]}))
    h.start()
    h.run_until(0.5, targets_kpa=50.0)
    assert h.frames("NODE_HEARTBEAT", 7) == []
    h.run(0.2, targets_kpa=50.0)
    back = h.frames("NODE_HEARTBEAT", 7, since=0.5)
    assert back and back[0].signals["state"] == NodeState.BOOT  # read its ID at power-on: a restart
    assert h.bench.bank.nodes[6].nn == 7
    assert h.bench.bank.nodes[6].state == NodeState.PRE_OPERATIONAL  # booted; waits for NMT START
