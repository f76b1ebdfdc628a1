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
    # one definition of each figure: what the demo prints is the host's summary.json metrics
    m = summary["metrics"]
    assert m["scored_from_s"] == 5.0 and m["scored_cycles"] == 150 and js["figures_over"] == "t >= 5 s"
    assert (js["position_rmse_mm"], js["compliance_error"], js["energy_J_mean"]) == (
        m["tip_rmse_mm"], m["compliance_error_mean"], m["system_energy_mean_j"])
    assert m["whole_run"]["tip_rmse_mm"] != m["tip_rmse_mm"]  # the settle and lead-in are not scored
    assert js["node_faults"] == [] and summary["node_faults"]["emcy_total"] == 0  # a clean run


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


# ----------------------------------------------------------------------------------------- plots
# The figures are built from a synthetic state.csv (no run needed): what they show is checked on the
# matplotlib Figure before saving, the saved PNG's resolution from its pixel size.

def _synthetic_state(path: Path, seconds: float = 12.0, switch_s: float = 8.0) -> Path:
    """A state log with every column: a large start-up transient (t < 2 s) in the compliance error, a
    profile switch at ``switch_s`` and pressures whose measured value lags the commanded one."""
    import csv

    from host.runlog.state_log import COLUMNS

    n = int(seconds * 150)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for k in range(n):
            t = k / 150.0
            row = {c: 0.0 for c in COLUMNS}
            row.update(t_s=t, cycle=k, profile="x-soft/y-stiff" if t < switch_s else "x-stiff/y-soft",
                       compliance_err=(2.0 if t < 2.0 else 0.05 + 0.01 * math.sin(t)),
                       energy_j=150.0 + t, x_x=0.01 * math.sin(t), x_y=0.01 * math.cos(t),
                       x_d_x=0.01 * math.sin(t), x_d_y=0.01 * math.cos(t))
            for i in range(24):
                row[f"p_cmd{i:02d}_kpa"] = 100.0 + 2 * i + 20.0 * math.sin(t + i)
                row[f"p{i:02d}_kpa"] = 100.0 + 2 * i + 20.0 * math.sin(t + i - 0.2)
            w.writerow([row[c] for c in COLUMNS])
    return path


def _columns(path: Path):
    import numpy as np

    from tools.cmd_demo import _read_state

    cols, profile = _read_state(path)
    return {k: np.asarray(v) for k, v in cols.items()}, profile


def test_pressures_plot_has_one_panel_per_axis_with_both_muscles_and_one_legend(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from tools.cmd_demo import PAIR_COLOURS, pressures_figure

    c, profile = _columns(_synthetic_state(tmp_path / "state.csv"))
    fig = pressures_figure(c["t_s"], c, profile)
    try:
        axes = fig.get_axes()
        assert len(axes) == 12
        for k, ax in enumerate(axes):  # k = 2j + a, muscles 4j + 2a (+) and 4j + 2a + 1 (-), node = i + 1
            j, a = divmod(k, 2)
            plus = 4 * j + 2 * a
            nodes = f"nodes {plus + 1:02d} (+) / {plus + 2:02d} (−)"
            assert ax.get_title() == f"joint {j} axis {a} (q{k}): {nodes}"
            data = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == c["t_s"].size]
            assert len(data) == 4  # measured and commanded of both muscles
            styles = [(ln.get_color(), ln.get_linestyle()) for ln in data]
            assert styles == [(PAIR_COLOURS[0], "-"), (PAIR_COLOURS[0], "--"),
                              (PAIR_COLOURS[1], "-"), (PAIR_COLOURS[1], "--")]
            np.testing.assert_array_equal(data[0].get_ydata(), c[f"p{plus:02d}_kpa"])
            np.testing.assert_array_equal(data[1].get_ydata(), c[f"p_cmd{plus:02d}_kpa"])
            np.testing.assert_array_equal(data[2].get_ydata(), c[f"p{plus + 1:02d}_kpa"])
            np.testing.assert_array_equal(data[3].get_ydata(), c[f"p_cmd{plus + 1:02d}_kpa"])
            assert ax.get_legend() is None  # one shared legend, not twelve
        assert axes[0].get_ylabel() == "gauge pressure [kPa]" and axes[-1].get_xlabel() == "t [s]"
        (legend,) = fig.legends
        labels = [t.get_text() for t in legend.get_texts()]
        assert labels[:4] == ["+ muscle (leading), measured", "+ muscle, commanded",
                              "− muscle (trailing), measured", "− muscle, commanded"]
        assert "compliance profile switch" in labels
    finally:
        plt.close(fig)


def test_compliance_plot_scales_to_the_scored_window_and_marks_it_and_the_switch(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.cmd_demo import compliance_figure

    c, profile = _columns(_synthetic_state(tmp_path / "state.csv", switch_s=8.0))
    fig = compliance_figure(c["t_s"], c["compliance_err"], profile, scored_from_s=5.0)
    try:
        (ax,) = fig.get_axes()
        lo, hi = ax.get_ylim()
        # the scored part peaks at 0.06; the 2.0 start-up transient is clipped, not squashing it
        assert lo == 0.0 and 0.06 <= hi < 0.2
        assert "clipped" in ax.get_title()
        assert ax.get_ylabel() == "relative compliance error [-]" and ax.get_xlabel() == "t [s]"
        (span,) = ax.patches  # the scored window, t >= 5 s to the end
        x0, x1 = span.get_x(), span.get_x() + span.get_width()
        assert x0 == pytest.approx(5.0) and x1 == pytest.approx(c["t_s"][-1])
        switches = [ln for ln in ax.get_lines() if ln.get_linestyle() == ":"]
        assert [ln.get_xdata()[0] for ln in switches] == [pytest.approx(8.0)]
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "scored window (t ≥ 5 s)" in labels and "compliance profile switch" in labels
        scored = c["compliance_err"][c["t_s"] >= 5.0]
        assert f"mean over the scored window: {scored.mean():.3f}" in labels
        texts = {t.get_text().strip() for t in ax.texts}
        assert {"x-soft/y-stiff", "x-stiff/y-soft"} <= texts  # each stretch named
    finally:
        plt.close(fig)


def test_write_plots_saves_every_figure_at_150_dpi_or_more(tmp_path: Path) -> None:
    from PIL import Image

    from tools.cmd_demo import write_plots

    files = write_plots(_synthetic_state(tmp_path / "state.csv"), tmp_path, scored_from_s=5.0)
    assert sorted(p.name for p in files) == ["compliance_error.png", "energy.png", "pressures.png",
                                             "tip_path.png"]
    for p in files:
        with Image.open(p) as im:
            dpi = im.info.get("dpi", (0, 0))
            assert round(dpi[0]) >= 150, (p.name, dpi)
    with Image.open(tmp_path / "pressures.png") as im:
        assert im.size[0] >= 15 * 150  # 15 in wide: twelve panels stay legible
