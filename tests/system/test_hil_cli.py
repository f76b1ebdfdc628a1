"""``umarm hil``: a scenario file as a complete test case from the command line.

A case whose expectation fails exits 1 and its JSON names the expectation with the figure it was checked
on; the JSON has exactly the documented keys; bad input (a missing file, an unknown or mistyped
``[expect]`` field, a task that does not exist) is one line naming the file and field, exit 2, before
anything runs. The deployed-timing behaviour of every shipped case is the HIL suite's
(``hil_tests/test_hil_virtual.py``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.hil_case import KEYS
from tools.cli import main

DROPOUT = """
[scenario]
name = "node 7 drops out"
seed = 3

[[faults]]
type = "node_dropout"
start_s = 1.0
nodes = [7]

[hil]
duration_s = 2.0
linger_s = 0.2
[hil.task]
trajectory = { kind = "hold", duration_s = 2.0 }

[expect]
exit_code = 0          # wrong on purpose: go-safe stops on the lost node
lost_nodes = [7]
"""


def test_a_failed_expectation_exits_1_and_says_which(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    case = tmp_path / "case.toml"
    case.write_text(DROPOUT, encoding="utf-8")
    code = main(["hil", str(case), "--out", str(tmp_path / "run"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert tuple(k for k in out if k != "lost_nodes" and k != "clock") == KEYS
    verdicts = {e["name"]: e for e in out["expectations"]}
    assert verdicts["exit_code"] == {"name": "exit_code", "expected": 0, "actual": 3, "ok": False}
    assert verdicts["lost_nodes"]["ok"] and verdicts["limit_violations"]["ok"]
    assert verdicts["frames_unaccounted"]["ok"]
    assert (
        out["rate_hz"] == 150.0 and out["supervision_lost_after_cycles"] == 3 and out["deadline_misses"] == 0
    )
    assert (
        out["detections"][0]["fault"] == "faults[0] node_dropout"
        and out["detections"][0]["detect_cycles"] > 0
    )
    assert len(out["max_chamber_kpa"]) == 24 and len(out["trace_sha256"]) == 64
    assert json.loads((tmp_path / "run" / "hil.json").read_text()) == out


@pytest.mark.parametrize(
    "edit, needle",
    [
        (("exit_code = 0", 'exit_code = "zero"'), "expect.exit_code"),
        (("lost_nodes = [7]", "lost_node = [7]"), "unknown field 'expect.lost_node'"),
        (
            ('[hil.task]\ntrajectory = { kind = "hold", duration_s = 2.0 }', 'task = "no-such-task"'),
            "no-such-task",
        ),
        (("duration_s = 2.0\nlinger_s", "duration_s = -1.0\nlinger_s"), "hil.duration_s"),
    ],
)
def test_bad_case_files_are_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: tuple[str, str], needle: str
) -> None:
    case = tmp_path / "case.toml"
    assert edit[0] in DROPOUT
    case.write_text(DROPOUT.replace(*edit), encoding="utf-8")
    assert main(["hil", str(case), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and str(case) in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "run").exists()


def test_missing_scenario_and_bad_rate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["hil", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err
    shipped = Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "hil" / "nominal_hold.toml"
    assert main(["hil", str(shipped), "--rate-hz", "0"]) == 2
    assert "argument --rate-hz: expected a number > 0, got '0'" in capsys.readouterr().err


def test_the_real_time_bench_refuses_a_host_stall(capsys: pytest.CaptureFixture[str]) -> None:
    shipped = Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "host_stall.toml"
    assert main(["bench", "--bus", "virtual:stall", "--arm", "baseline", "--scenario", str(shipped)]) == 2
    assert "host_stall" in capsys.readouterr().err
