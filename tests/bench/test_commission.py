"""``umarm commission --bench``: the commissioning procedure against the emulated arm in virtual time.

The nominal arm passes every node; each wiring fault of the bench (``miswired`` tubes, a node set to
another's ID, two nodes with each other's IDs, a dead and an inverted sensor) fails, naming the node(s)
and the likely cause. The fault cases commission only the
nodes concerned and their neighbours (``--nodes``): the procedure is the same per node, and a subset
keeps the simulated time (and the suite's time) short.
"""

from __future__ import annotations

import json

import pytest

from dbc.names import PROTOCOL_VERSION
from node_emulator.config import load_config
from tools.cli import main

SCENARIOS = "bench/scenarios/commission"


def _commission(capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, dict, str]:
    code = main(["commission", "--bench", "--json", *extra])
    out, err = capsys.readouterr()
    return code, json.loads(out), err


def _row(report: dict, node: int) -> dict:
    return next(r for r in report["nodes"] if r["node"] == node)


def test_the_nominal_bench_passes_every_node(capsys: pytest.CaptureFixture[str]) -> None:
    code, rep, _ = _commission(capsys)
    assert code == 0 and rep["passed"] and rep["failed_nodes"] == []
    rows = rep["nodes"]
    assert [r["node"] for r in rows] == list(range(1, 25))
    rise = [r["rise_s"] for r in rows]
    ratio = [r["motion_rad"] / r["expected_rad"] for r in rows]
    print(f"24 nodes in {rep['duration_s']} s simulated: rise 30->40 kPa {min(rise) * 1e3:.0f}.."
          f"{max(rise) * 1e3:.0f} ms, offsets {min(r['offset_kpa'] for r in rows):.1f}.."
          f"{max(r['offset_kpa'] for r in rows):.1f} kPa, motion/model {min(ratio):.2f}..{max(ratio):.2f}")
    assert all(r["heartbeats"] >= 2 and r["state"] == "PRE_OPERATIONAL" for r in rows)
    fw = load_config().identity
    assert {(r["protocol"], r["firmware"]) for r in rows} == {(PROTOCOL_VERSION,
                                                               f"{fw.firmware_major}.{fw.firmware_minor}")}
    assert all(r["tested_motion"] and r["rise_s"] and r["fall_s"] for r in rows)
    assert all(abs(r["step_error_kpa"]) < 3.0 for r in rows)
    assert rep["duration_s"] < 10.0


def test_swapped_tubes_of_antagonists_are_named(capsys: pytest.CaptureFixture[str]) -> None:
    code, rep, err = _commission(capsys, "--scenario", f"{SCENARIOS}/miswired_07_08.toml", "--nodes", "5-8")
    assert code == 1 and rep["failed_nodes"] == [7, 8]
    assert _row(rep, 7)["problems"] == ["node 07 moves joint 1 axis 1 -, expected joint 1 axis 1 +: tubes of "
                                        "nodes 07 and 08 swapped (or their IDs)?"]
    assert "tubes of nodes 07 and 08 swapped" in _row(rep, 8)["problems"][0]
    assert _row(rep, 5)["passed"] and _row(rep, 6)["passed"]
    assert "node 07 moves joint 1 axis 1 -" in err  # logged as it happens


def test_swapped_tubes_across_joints_are_named(capsys: pytest.CaptureFixture[str]) -> None:
    code, rep, _ = _commission(capsys, "--scenario", f"{SCENARIOS}/miswired_07_09.toml", "--nodes", "7-10")
    assert code == 1 and rep["failed_nodes"] == [7, 9]
    assert _row(rep, 7)["problems"] == ["node 07 moves joint 2 axis 0 +, expected joint 1 axis 1 +: tubes of "
                                        "nodes 07 and 09 swapped (or their IDs)?"]
    assert "expected joint 2 axis 0 +: tubes of nodes 07 and 09 swapped" in _row(rep, 9)["problems"][0]


def test_a_node_set_to_another_nodes_id_is_named_with_that_id(capsys: pytest.CaptureFixture[str]) -> None:
    code, rep, _ = _commission(capsys, "--scenario", f"{SCENARIOS}/node_id_07_as_08.toml", "--nodes", "5-8")
    assert code == 1 and rep["failed_nodes"] == [7, 8]
    assert _row(rep, 7)["heartbeats"] == 0
    assert _row(rep, 7)["problems"] == ["no heartbeat in 0.3 s: set to node 08's ID? (that ID answers "
                                        "twice); else not powered or not on the bus"]
    assert _row(rep, 8)["problems"][0].startswith("ID 08 answered by two nodes (")
    assert _row(rep, 8)["problems"][0].endswith("alive-counter/CRC errors): node 07 (silent) set to ID 08?")
    assert _row(rep, 5)["passed"] is _row(rep, 6)["passed"] is True
    assert "motion checks skipped" in rep["stopped_early"]  # no pretension without both of a pair


def test_two_nodes_set_to_each_others_ids_look_like_swapped_tubes(capsys: pytest.CaptureFixture[str]) -> None:
    """Every ID answers once: only the motion shows it, and the diagnosis says both ways it can be."""
    code, rep, _ = _commission(capsys, "--scenario", f"{SCENARIOS}/node_ids_07_08_swapped.toml",
                               "--nodes", "5-8")
    assert code == 1 and rep["failed_nodes"] == [7, 8]
    assert _row(rep, 7)["heartbeats"] > 0 and _row(rep, 8)["heartbeats"] > 0
    assert _row(rep, 7)["problems"] == ["node 07 moves joint 1 axis 1 -, expected joint 1 axis 1 +: tubes of "
                                        "nodes 07 and 08 swapped (or their IDs)?"]


def test_a_dead_and_an_inverted_sensor_are_named_and_their_nodes_stopped(
        capsys: pytest.CaptureFixture[str]) -> None:
    code, rep, err = _commission(capsys, "--scenario", f"{SCENARIOS}/sensor_faults.toml", "--nodes", "5-8")
    assert code == 1 and rep["failed_nodes"] == [5, 8]
    assert "sensor dead" in _row(rep, 5)["problems"][0]
    assert "stays at 0.0 kPa while commanded 30 kPa" in _row(rep, 5)["problems"][0]
    assert "state FAULT, flags SENSOR_FAULT): sensor inverted" in _row(rep, 8)["problems"][0]
    assert "node 05 stopped (NMT ENTER_SAFE)" in err
    assert "motion checks skipped" in rep["stopped_early"]
    assert not any(r["tested_motion"] for r in rep["nodes"])  # nothing moved on a failed pressure check
    assert _row(rep, 7)["notes"] == ["pretension not tested: its antagonist node 08 failed"]


@pytest.mark.parametrize(("argv", "message"), [
    (["commission"], "give --bench"),
    (["commission", "--bench", "--bus", "virtual:x"], "not both"),
    (["commission", "--bus", "virtual:x", "--scenario", "x.toml"], "--scenario is for --bench"),
    (["commission", "--bench", "--max-kpa", "300"], "low pressure, expected 5..100 kPa"),
    (["commission", "--bench", "--nodes", "0-3"], "distinct node numbers 1..24"),
    (["commission", "--bench", "--nodes", "a"], "expected node numbers like 1-8,13"),
    (["commission", "--bench", "--scenario", "nope.toml"], "nope.toml: scenario file not found"),
])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], message: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
