"""Node faults reach the verdict: a run that finished with every node's watchdog holding says so.

The defect this guards: the shipped demo once had all 24 nodes in WATCHDOG_HOLD after a 47 ms host
stall, exited 0 and printed nothing about it. Here a 60 ms host stall (virtual time, so it happens
exactly) against a clean run of the same task: the stalled run's result line, summary.json and
``umarm compare`` all name the fault; the clean one says none.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.scenario import parse_scenario
from bench.system import run_system
from host.tasks import parse_task
from tools.cli import main
from tools.result_lines import figure_lines, verdict

HOLD = parse_task({"trajectory": {"kind": "hold", "duration_s": 2.0}}, "hold.toml")
STALL = parse_scenario({"scenario": {"name": "host stall 60 ms", "seed": 3},
                        "faults": [{"type": "host_stall", "start_s": 1.0, "duration_s": 0.06}]}, "<test>")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    root = tmp_path_factory.mktemp("result")
    return {"clean": run_system("baseline", HOLD, root / "clean", linger_s=0.0),
            "stall": run_system("baseline", HOLD, root / "stall", scenario=STALL, linger_s=0.0)}


def test_a_finished_run_with_node_faults_is_called_degraded(runs) -> None:
    stall = runs["stall"].summary
    assert stall["exit_code"] == 0  # the host rode the stall out
    nf = stall["node_faults"]
    assert nf["degraded"] == ["WATCHDOG_HOLD on all 24 nodes"]
    assert nf["emcy_by_kind"] == {"WATCHDOG_HOLD": 24}
    assert nf["emcy_by_node"]["07"] == {"WATCHDOG_HOLD": 1}
    assert verdict(stall) == "task finished, DEGRADED: WATCHDOG_HOLD on all 24 nodes"
    assert "node faults         WATCHDOG_HOLD on all 24 nodes" in figure_lines(stall)
    events = (runs["stall"].run_dir / "events.log").read_text()
    assert "emcy      VALVE_07: WATCHDOG_HOLD (flags now: WATCHDOG_HOLD)" in events
    assert "cleared   VALVE_07: fault cleared: WATCHDOG_HOLD" in events  # the hold ended, and says so
    clean = runs["clean"].summary
    assert verdict(clean) == "task finished, no node fault"
    assert "node faults         none" in figure_lines(clean)


def test_compare_shows_the_node_faults(runs, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", str(runs["clean"].run_dir), str(runs["stall"].run_dir), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["metrics"]
    assert rows["node_faults.emcy_total"] == {"a": 0, "b": 24, "diff": 24, "rel": None}
    assert rows["node_faults.emcy_by_kind.WATCHDOG_HOLD"]["b"] == 24
    assert rows["timing.loop_rate_hz"]["a"] == 150.0


def test_the_figures_lines_are_the_summary_figures(runs) -> None:
    s = runs["clean"].summary
    m = s["metrics"]
    lines = figure_lines(s)
    assert lines[0] == f"figures over        t >= 0 s, {m['control_cycles']} control cycles"
    assert f"{m['tip_rmse_mm']:.1f} mm" in lines[1]
    assert lines[3].startswith("loop rate           150.0 Hz of 150, deadline misses 0")
    assert Path(runs["clean"].run_dir / "summary.json").is_file()
