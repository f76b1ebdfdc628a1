"""The bench's wiring faults act as the hardware would: ``miswired``, ``sensor_dead``, ``sensor_inverted``.

On the node bank with 24 fixed-volume chambers (no plant: what the tubes and sensors do is the question),
driven by the DBC-encoded cyclic frames of ``tests/bench/conftest.BenchHost``.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.scenario import parse_scenario
from dbc.names import FaultFlag, NodeState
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
