"""``umarm demo`` end to end, shortened: the real host against the emulated arm, in virtual time.

One run (module fixture: 5 s settle + lead-in of the shipped task, then a quarter loop, lock-step) is
shared by the checks: the run folder's files, the trace readable by python-can and decodable with the DBC,
the --json keys and values. In virtual time the deployed host runs at exactly 150 Hz with its deployed
supervision whatever else the machine does, so the run finishes (exit 0), every deadline is met and the
figures are the same every time.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import can
import pytest

from dbc.protocol import load_protocol
from tools.cli import main
from tools.cmd_demo import DEMO_KEYS

PROTO = load_protocol()


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, dict, Path]:
    out = tmp_path_factory.mktemp("demo") / "run"
    capture = tmp_path_factory.mktemp("stdout") / "stdout.json"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["demo", "--cycles", "0.25", "--period", "4", "--out", str(out), "--json"])
    capture.write_text(buf.getvalue())
    return code, json.loads(buf.getvalue()), out


def test_json_has_exactly_the_documented_keys_with_sane_values(demo) -> None:
    code, js, out = demo
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0, summary["stop_cause"]
    assert "finished" in summary["stop_cause"]
    assert tuple(js) == DEMO_KEYS
    assert Path(js["run_dir"]) == out
    assert Path(js["trace"]).is_file() and Path(js["rrd"]).is_file()
    assert 0.0 < js["position_rmse_mm"] < 200.0
    assert 0.0 <= js["compliance_error"] < 10.0
    assert 10.0 < js["energy_J_mean"] < 2000.0
    # virtual time: the deployed rate and supervision, every deadline met by construction
    assert js["clock"] == "virtual" and js["loop_rate_hz"] == 150.0 and js["deadline_misses"] == 0
    assert js["supervision_lost_after_cycles"] == 3
    assert js["sim_speed"] > 0.0
    # measured on the modelled wire: SYNC + 5 targets + 24 status per cycle is 46 % at full rate
    assert 0.4 < js["bus_load"] < 0.55
    assert summary["demo"]["position_rmse_mm"] == js["position_rmse_mm"]
    # the figures cover the tracking phase (from the first full loop, 5 s in the shipped task), as
    # umarm figure8 and the paper's do -- not the settle and lead-in before it
    assert summary["demo"]["figures_from_s"] == 5.0
    import csv

    with (out / "state.csv").open(newline="") as fh:
        err = [float(r["tip_err_mm"]) for r in csv.DictReader(fh) if float(r["t_s"]) >= 5.0]
    assert js["position_rmse_mm"] == pytest.approx(math.sqrt(sum(e * e for e in err) / len(err)))
    # the task is 2 s settle + 3 s lead-in + a quarter of a 4 s loop = 6 s: exactly 900 cycles at 150 Hz
    assert summary["metrics"]["control_cycles"] == 900


def test_run_folder_holds_trace_recording_plots_and_reports(demo) -> None:
    _code, _js, out = demo
    for name in ("can_trace.asc", "run.rrd", "state.csv", "events.log", "summary.json", "bench_report.json",
                 "tip_path.png", "compliance_error.png", "energy.png", "pressures.png"):
        p = out / name
        assert p.is_file() and p.stat().st_size > 0, name
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_trace_is_readable_by_python_can_and_decodes_with_the_dbc(demo) -> None:
    _code, _js, out = demo
    summary = json.loads((out / "summary.json").read_text())
    frames = list(can.LogReader(str(out / "can_trace.asc")))
    assert len(frames) == summary["can"]["frames_rx"] + summary["can"]["frames_tx"]
    names = set()
    for m in frames:
        msg = PROTO.db.get_message_by_frame_id(m.arbitration_id)
        msg.decode(m.data)
        names.add(msg.name)
    assert {"HOST_SYNC", "HOST_TARGETS_1", "HOST_TARGETS_5", "HOST_NMT", "NODE_STATUS_01",
            "NODE_STATUS_24", "NODE_HEARTBEAT_12"} <= names
    # the bench measured the same bus the trace shows: every host frame reached the wire model
    bench = json.loads((out / "bench_report.json").read_text())
    assert bench["frames"]["from_host"] == summary["can"]["frames_tx"]


def test_bad_arguments_are_one_line_errors_with_exit_2(capsys: pytest.CaptureFixture[str],
                                                       tmp_path: Path) -> None:
    for argv, what in ((["--cycles", "-1"], "--cycles"), (["--period", "nan"], "--period"),
                       (["--arm", str(tmp_path / "nope.toml")], "nope.toml")):
        assert main(["demo", *argv, "--out", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0] and "Traceback" not in err[0], err


def test_period_override_keeps_the_switch_every_half_loop() -> None:
    from experiments.figure8 import figure8_task

    task = figure8_task(cycles=2, period_s=8.0)
    assert task.trajectory.period_s == 8.0 and task.trajectory.cycles == 2
    assert math.isclose(task.duration_s, 2.0 + 3.0 + 16.0)
    times = task.compliance.times_s
    assert len(times) >= 4 and math.isclose(times[1], 5.0 + 4.0)  # the first switch ends the first half-loop
    assert all(math.isclose(b - a, 4.0) for a, b in itertools.pairwise(times[1:]))
