"""Pressure-target replay (paper Fig. 7): a short bench run made here (real host, emulated arm, CAN, BLF
trace) replayed into the bench reproduces its recorded joint angles; inputs are checked."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from experiments.replay import read_angles, read_trace, resolve_inputs, run_replay, sample_times
from host.config import HostConfig, LoggingConfig
from host.model import load_arm
from host.tasks import parse_task
from tools.cli import main
from umarm_errors import UmarmError

ARM = load_arm("baseline")
TASK = parse_task({"trajectory": {"kind": "point_to_point", "hold_s": 1.0, "waypoints": [
    {"at_s": 1.5, "position_m": [0.04, -0.03, 0.03]}, {"at_s": 3.0, "position_m": [-0.03, 0.03, 0.02]}]}},
    "replay-test")


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    from bench.system import run_system

    cfg = replace(HostConfig(), logging=LoggingConfig(trace_format="blf", rrd=False))
    res = run_system(ARM, TASK, out_dir=tmp_path_factory.mktemp("bench") / "run", host_config=cfg,
                     clock="virtual")
    assert res.exit_code == 0
    return res.run_dir


def test_bench_run_replayed_into_the_bench_reproduces_its_joint_angles(bench_run) -> None:
    res = run_replay(ARM, bench_run)
    ok = np.isfinite(res.t)
    assert ok.mean() > 0.99  # every control cycle found its HOST_SYNC in the trace
    moving = np.std(res.q_recorded[ok], axis=0)
    assert moving.max() > 0.02  # the run really moved the arm, so the check below means something
    # The recorded angles carry the mocap's 2 mrad noise; the recording run is itself lock-step (virtual
    # time, the deployed supervision), so what remains is how the replay feeds the traced targets in:
    # max 0.0031 rad per joint.
    assert np.all(res.joint_rmse_rad < 0.01)
    assert np.all(res.joint_rmse_rad < 0.5 * np.maximum(moving, 0.01))
    # a time-shifted comparison is much worse: the match is in time, not just in the mean posture
    shift = 60  # 0.4 s at 150 Hz
    lagged = np.sqrt(np.mean((res.q_simulated[shift:] - res.q_recorded[:-shift]) ** 2, axis=0))
    assert lagged.max() > 2.0 * res.joint_rmse_rad.max()


def test_ideal_sources_replay_too(bench_run) -> None:
    res = run_replay(ARM, bench_run, source="ideal")
    assert res.joint_rmse_rad.shape == (12,) and np.all(res.joint_rmse_rad < 0.05)


def test_trace_is_decoded_through_the_dbc(bench_run) -> None:
    trace, state = resolve_inputs(bench_run, None)
    assert trace.suffix == ".blf"
    rec = read_trace(trace)
    angles = read_angles(state)
    t, idx = sample_times(rec, angles)
    assert np.all(np.diff(t[np.isfinite(t)]) > 0)
    k = int(np.flatnonzero(idx >= 0)[len(idx) // 2])
    # the targets the trace carries at a cycle are what the host logged as commanded (0.5 kPa per bit)
    assert np.max(np.abs(rec.targets_kpa[idx[k]] - angles.p_cmd_kpa[k])) <= 0.26
    assert rec.rejected == {}


def test_cli_json_plot_and_recording(bench_run, tmp_path, capsys) -> None:
    import rerun as rr

    out_dir = tmp_path / "replay-run"
    assert main(["replay", str(bench_run), "--json", "--plot", str(tmp_path), "--out", str(out_dir)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["joint_rmse_rad"]) == 12 and out["source"] == "regulators"
    assert (tmp_path / "replay.png").stat().st_size > 10_000
    from PIL import Image

    with Image.open(tmp_path / "replay.png") as im:
        assert round(im.info["dpi"][0]) >= 150  # fit for a report, like every --plot figure
    assert json.loads((out_dir / "replay.json").read_text())["joint_rmse_rad"] == out["joint_rmse_rad"]
    # the recording holds both arms and every joint curve at every matched cycle (read back with rerun)
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(out["rrd"]).stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    assert rows["/joints/q00/recorded"] == rows["/joints/q11/simulated"] == out["samples"]
    assert rows["/arm/recorded"] == rows["/arm/simulated"] >= out["samples"] // 5
    assert {"/arm/path/recorded", "/arm/tip/simulated", "/error/tip_distance_mm"} <= set(rows)


def test_state_from_another_run_is_refused(bench_run, tmp_path) -> None:
    other = tmp_path / "state.csv"
    lines = (bench_run / "state.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    cols = header.split(",")
    first = cols.index("p_cmd00_kpa")
    bumped = []
    for r in rows:
        v = r.split(",")
        v[first:first + 24] = [f"{float(x) + 30.0:.2f}" for x in v[first:first + 24]]
        bumped.append(",".join(v))
    other.write_text("\n".join([header, *bumped]) + "\n")
    with pytest.raises(UmarmError, match="another run"):
        run_replay(ARM, bench_run / "can_trace.blf", other)


@pytest.mark.parametrize("make, needle", [
    (lambda d: d / "missing", "no such trace"),
    (lambda d: (d / "x.txt").write_text("not a trace") and d / "x.txt", "expected a CAN trace"),
    (lambda d: d, "no can_trace"),
])
def test_bad_inputs_exit_2(make, needle, tmp_path, capsys) -> None:
    assert main(["replay", str(make(tmp_path))]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_trace_without_state_names_the_option(bench_run, tmp_path, capsys) -> None:
    shutil.copy(bench_run / "can_trace.blf", tmp_path / "t.blf")
    assert main(["replay", str(tmp_path / "t.blf")]) == 2
    assert "--state" in capsys.readouterr().err
