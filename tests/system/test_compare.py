"""``umarm compare``: two run folders (summary.json or HIL metrics.json) side by side, bad folders exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools.cli import main


def _summary(folder: Path, rmse: float, misses: int, load: float) -> Path:
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({
        "exit_code": 0, "startup_s": 0.2, "listen_only": False,
        "metrics": {"control_cycles": 900, "tip_rmse_mm": rmse, "compliance_error_mean": None},
        "timing": {"deadline_misses": misses, "note": "text is not a metric"},
        "system": {"loop_rate_hz": 149.5, "bus_load": load, "bus_stuffing": "worst"},
        "can": {"frames_rx": 100, "rejected": {"crc": 0}},
        "events": [1, 2, 3],
    }))
    return folder


def test_json_has_both_sides_and_the_differences(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _summary(tmp_path / "a", 20.0, 3, 0.46)
    b = _summary(tmp_path / "b", 15.0, 5, 0.46)
    assert main(["compare", str(a), str(b), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["metrics"]
    assert rows["metrics.tip_rmse_mm"] == {"a": 20.0, "b": 15.0, "diff": -5.0, "rel": -0.25}
    assert rows["timing.deadline_misses"]["diff"] == 2
    assert rows["system.bus_load"]["diff"] == 0.0
    assert rows["can.rejected.crc"]["rel"] is None  # 0 on side A: no relative change
    assert "timing.note" not in rows and "system.bus_stuffing" not in rows
    assert "metrics.compliance_error_mean" not in rows  # null is not a number


def test_a_hil_metrics_file_compares_with_a_demo_summary(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    a = _summary(tmp_path / "demo", 20.0, 3, 0.46)
    hil = tmp_path / "hil"
    hil.mkdir()
    (hil / "metrics.json").write_text(json.dumps({
        "host_rc": 3, "bench_rc": 0, "host_metrics": {"tip_rmse_mm": 30.0, "control_cycles": 300},
        "host_timing": {"deadline_misses": 0}, "host_can": {"frames_rx": 50}, "bus_load": 0.40,
        "latency": {"NODE_STATUS_01": {"p99_ms": 0.6}}, "bench_pacing": {"max_lag_ms": 4.0},
        "faults": {"node_dropout": {"frames_dropped": 120}}, "scenario": "hil: node dropout",
        "detect_node_07_ms": 41.5, "stop_cause": "policy go-safe: node(s) VALVE_07 lost"}))
    assert main(["compare", str(a), str(hil), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["metrics"]
    assert rows["result.exit_code"] == {"a": 0, "b": 3, "diff": 3, "rel": None}
    assert rows["metrics.tip_rmse_mm"]["diff"] == pytest.approx(10.0)
    assert rows["system.bus_load"]["diff"] == pytest.approx(-0.06)
    assert rows["system.loop_rate_hz"]["b"] is None  # on one side only
    assert rows["system.bench_pacing.max_lag_ms"]["a"] is None
    # the test's own figures (detection time, fault counts, latencies) compare too
    assert rows["scenario.detect_node_07_ms"]["b"] == 41.5
    assert rows["scenario.faults.node_dropout.frames_dropped"]["b"] == 120
    assert rows["system.latency.NODE_STATUS_01.p99_ms"]["b"] == 0.6
    assert not any(k.startswith("scenario.host_") or k == "scenario.stop_cause" for k in rows)
    # the table names both files and every metric once
    assert main(["compare", str(a), str(hil)]) == 0
    out = capsys.readouterr().out
    assert str(a / "summary.json") in out and str(hil / "metrics.json") in out
    assert out.count("metrics.tip_rmse_mm") == 1


def test_folders_without_metrics_are_one_line_errors(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    good = _summary(tmp_path / "good", 1.0, 0, 0.4)
    empty = tmp_path / "empty"
    empty.mkdir()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "summary.json").write_text("{not json")
    for argv, what in (([str(good), str(empty)], "RUN_B"), ([str(tmp_path / "missing"), str(good)], "RUN_A"),
                       ([str(good), str(broken)], "not readable JSON")):
        assert main(["compare", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0], err
