"""Figure-8 benchmark (paper Fig. 5): the global baseline as a Controller compliance update, and one very
short whole-system run of both methods (real host, emulated arm, CAN) checking keys and sanity."""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
import pytest

from experiments.batch_compliance import relative_errors
from experiments.figure8 import figure8_task, run_figure8
from experiments.global_compliance import GlobalDeCompliance
from experiments.ic_solvers import SolverConfig
from host.controller import Controller, ControllerConfig, Measurement
from host.controller.reference_model import evaluate_reference
from host.model import load_arm
from host.model.arm import LEADING_MUSCLES
from tools.cli import main

ARM = load_arm("baseline")
KEYS = {"position_rmse_mm", "compliance_error", "energy_J_mean", "update_rate_hz"}


def test_de_worker_returns_a_banded_solution_that_beats_the_start() -> None:
    q = np.zeros(12)
    q[0::4] = 0.05
    u0 = np.full(12, 200e3)
    ref = evaluate_reference(ARM, q, u0)
    task = figure8_task(1.0)
    C_d, w, _ = task.c_d(task.compliance.times_s[-1] + 1.0)
    span = ARM.p_max - ARM.p_min
    lo, hi = ARM.p_min + 0.1 * span, ARM.p_max - 0.1 * span
    with GlobalDeCompliance(ARM, SolverConfig(de_maxiter=20, de_popsize=5), margin=0.0) as de:
        assert de(ref, C_d, w, lo, hi) is None  # first call only submits: never blocks the loop
        deadline = time.monotonic() + 60.0
        u = None
        while u is None and time.monotonic() < deadline:
            time.sleep(0.01)
            u = de(ref, C_d, w, lo, hi)
        assert u is not None and de.stats.solutions == 1 and de.stats.requests == 2
    p = ARM.trailing_pressures(q, u)
    assert np.all(p >= lo - 1e-6) and np.all(p <= hi + 1e-6)
    err = relative_errors(np.stack([ARM.evaluate(q, p).C_x, ref.C_x]), C_d, w)
    assert err[0] < err[1]


def test_controller_holds_leading_pressures_between_strategy_updates() -> None:
    """The hook replaces the IC step: None keeps u, a returned u becomes the reference's, both counted."""
    answers = iter([None, None, np.full(12, 180e3)] + [None] * 10)
    seen = []

    def strategy(ref, C_d, w, lo, hi):
        seen.append(ref.u.copy())
        return next(answers)

    task = figure8_task(1.0)
    cfg = replace(ControllerConfig(), compliance_update=strategy)
    ctl = Controller(ARM, task, cfg, 150.0)
    q, p = ARM.default_state()
    for k in range(5):
        ctl.step(Measurement(q, p), k / 150.0)
    assert np.array_equal(seen[1], seen[0]) and np.array_equal(seen[2], seen[0])
    assert np.allclose(seen[3], 180e3) and np.allclose(ctl.ref.u, 180e3)
    assert ctl.compliance_updates == 1
    default = Controller(ARM, task, ControllerConfig(), 150.0)
    for k in range(5):
        default.step(Measurement(q, p), k / 150.0)
    assert default.compliance_updates == 5
    assert not np.allclose(default.ref.u, p[LEADING_MUSCLES])  # the IC step moved u every cycle


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory):
    """Both methods in real time (the DE baseline's update rate is wall-clock time). On a loaded machine
    the runs may not hold 150 Hz (a node then 'lost' to a lagging bench, tracking spoilt): the tests
    using them skip with the measured figures rather than judge what the machine decided."""
    from bench.system import realtime_problem

    task = figure8_task(cycles=1.0, period_s=3.0, settle_s=0.5, lead_in_s=0.5)
    runs = run_figure8(ARM, task, tmp_path_factory.mktemp("figure8"),
                       solver=SolverConfig(de_maxiter=30, de_popsize=6))
    for m, r in runs.items():
        # the budget of a 15-cycle rule (87 ms), tighter than the runs' own 30: the tracking these tests
        # bound is spoilt by lags the supervision still tolerates (168 mm RMSE seen behind a 150 ms lag)
        why = realtime_problem(r.summary["timing"], r.summary["system"]["bench_pacing"], 150.0, 15)
        if why:
            pytest.skip(f"{m}: {why}")
    return runs


def test_short_run_keys_and_sanity(short_runs) -> None:
    it, gl = short_runs["iterative"].figures, short_runs["global"].figures
    for f in (it, gl):
        assert f.keys() >= KEYS
        assert f["exit_code"] == 0
        assert 0.0 < f["position_rmse_mm"] < 150.0  # followed the path (amplitudes 100 / 60 mm)
        assert 0.0 < f["compliance_error"] < 1.0
        assert f["energy_J_mean"] > 10.0
    # one IC step per control cycle; the DE baseline updates only when a solution is ready
    assert it["update_rate_hz"] == pytest.approx(it["loop_rate_hz"], rel=1e-9)
    assert it["updates_per_cycle"] == 1.0 and it["update_rate_hz"] > 100.0
    assert 0.0 < gl["update_rate_hz"] < 0.5 * it["update_rate_hz"]
    assert gl["de_solutions"] >= 1
    for r in short_runs.values():
        names = {p.name for p in r.run_dir.iterdir()}
        assert {"can_trace.asc", "state.csv", "run.rrd", "summary.json", "bench_report.json"} <= names
        s = r.series
        assert s.t.size == r.figures["control_cycles"]
        assert {"x-soft/y-stiff", "x-stiff/y-soft"} <= set(s.profile)


@pytest.mark.parametrize("argv, needle", [
    (["figure8", "--cycles", "0"], "--cycles"),
    (["figure8", "--period", "-1"], "--period"),
    (["figure8", "--methods", "iterative,newton"], "--methods"),
    (["figure8", "--arm", "/nonexistent/arm.toml"], "arm.toml"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0]


def test_json_has_both_methods(short_runs, tmp_path, capsys, monkeypatch) -> None:
    """The CLI's JSON shape, from the runs already made (run_figure8 patched to hand them back)."""
    import tools.cmd_figure8 as cmd

    monkeypatch.setattr(cmd, "run_figure8", lambda *a, **k: short_runs)
    assert main(["figure8", "--cycles", "1", "--period", "3", "--out", str(tmp_path / "r"), "--json",
                 "--plot", str(tmp_path / "plots")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["iterative"].keys() >= KEYS and out["global"].keys() >= KEYS
    assert out["goals"]["iterative_compliance_error_max"] == 0.064
    assert out["goals"]["update_every_cycle"] is True
    assert (tmp_path / "plots" / "figure8.png").stat().st_size > 10_000


def test_plot_scales_to_the_scored_window_marks_switches_and_has_units(tmp_path, monkeypatch) -> None:
    """figure8.png from synthetic runs (no real-time run needed), inspected before saving."""
    from pathlib import Path

    import tools.cmd_figure8 as cmd
    import tools.plotting
    from experiments.figure8 import MethodRun, Series

    t = np.arange(0, 10, 1 / 150)
    ce = np.where(t < 2.0, 3.0, 0.05 + 0.01 * np.sin(t))  # a start-up transient 50x the tracking error
    x = np.stack([0.05 * np.sin(t), 0.03 * np.sin(2 * t), np.zeros_like(t)], axis=1)
    series = Series(t=t, tip_err_mm=np.full_like(t, 5.0), compliance_err=ce, energy_j=np.full_like(t, 200.0),
                    x=x, x_d=x, profile=["a" if ti < 7.0 else "b" for ti in t])
    runs = {m: MethodRun(m, Path("."), 0, series, {}) for m in ("iterative", "global")}
    seen = {}

    def keep(fig, path):
        seen["fig"] = fig
        return tools.plotting.save_figure(fig, path)

    monkeypatch.setattr(cmd, "save_figure", keep)
    path = cmd._plot(tmp_path, runs, 5.0)
    a_pos, a_ce, a_en, a_xy = seen["fig"].get_axes()
    assert 0.06 < a_ce.get_ylim()[1] < 0.2  # the tracking phase fills the panel
    for ax in (a_pos, a_ce, a_en):
        assert ax.get_xlabel() == "t [s]" and "[" in ax.get_ylabel()
        labels = [tx.get_text() for tx in ax.get_legend().get_texts()]
        assert {"iterative", "global", "profile switch", "not scored (t < 5 s)"} <= set(labels)
        assert [ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_linestyle() == ":"] == [
            pytest.approx(7.0)]
    assert a_xy.get_xlabel().startswith("x [mm]") and a_xy.get_ylabel().startswith("y [mm]")
    from PIL import Image

    with Image.open(path) as im:
        assert round(im.info["dpi"][0]) >= 150


def test_a_run_that_stopped_during_start_up_still_plots(tmp_path) -> None:
    """A method whose host stopped before its first control cycle (a fault, or real time not held on a
    loaded machine: seen in a fresh clone's suite under a busy loop) wrote a state log with its header
    only: it reads as an empty series (run_method keeps the run and its summary instead of raising), and
    figure8.png is drawn with the other method's curves."""
    from pathlib import Path

    import tools.cmd_figure8 as cmd
    from experiments.figure8 import MethodRun, Series, read_series_or_empty
    from host.runlog.state_log import StateLog

    log = StateLog(tmp_path / "state.csv")  # the host's writer, closed before any cycle
    log.close()
    empty = read_series_or_empty(log.path)
    assert empty.t.size == 0 and empty.x.shape == (0, 3)
    t = np.arange(0, 3, 1 / 150)
    x = np.zeros((t.size, 3))
    ok = Series(t=t, tip_err_mm=t, compliance_err=t, energy_j=t, x=x, x_d=x, profile=["a"] * t.size)
    runs = {"iterative": MethodRun("iterative", Path("."), 3, empty, {}),
            "global": MethodRun("global", Path("."), 0, ok, {})}
    assert cmd._plot(tmp_path, runs, 1.0).is_file()


@pytest.mark.parametrize(("option", "value", "words"), [
    ("--modes", "umarm,algorithm1", "--modes 'umarm,algorithm1'"),
    ("--mismatch", "exact", "--mismatch 'exact'"),
])
def test_bad_mode_or_mismatch_is_one_line_exit_2(capsys: pytest.CaptureFixture[str], option: str, value: str,
                                                 words: str) -> None:
    from tools.cli import main

    assert main(["figure8", option, value]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err
