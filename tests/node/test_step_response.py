"""Regulator step response into a fixed volume: the acceptance goals, for both node variants."""

from __future__ import annotations

import json

import numpy as np
import pytest

from node_emulator.step_response import OVERSHOOT_GOAL, SS_ERROR_GOAL_KPA, step_metrics, step_response
from tools.cli import main


@pytest.mark.parametrize(("p0", "p1", "volume_ml"), [(50.0, 250.0, 100.0), (300.0, 20.0, 100.0),
                                                     (0.0, 400.0, 150.0)])
def test_step_goals_standard_and_high_flow(cfg, p0, p1, volume_ml):
    results = step_response(cfg, p0, p1, nodes=(1, 9), volume_ml=volume_ml, duration_s=1.5)
    for m in results:
        print(f"node {m.node:02d} {m.variant:9s} {p0:g}->{p1:g} kPa @ {volume_ml:g} ml: "
              f"rise {m.rise_time_s * 1e3:.1f} ms, overshoot {m.overshoot * 100:.2f} %, "
              f"ss error {m.steady_state_error_kpa:.2f} kPa")
        assert np.isfinite(m.rise_time_s)
        assert m.overshoot <= OVERSHOOT_GOAL
        assert m.steady_state_error_kpa <= SS_ERROR_GOAL_KPA
    high, std = results
    assert (high.variant, std.variant) == ("high_flow", "standard")
    assert high.rise_time_s < std.rise_time_s / 2  # the larger valve is what makes node 01..08 faster


def test_goals_hold_at_the_plants_2_ms_step(cfg):
    for m in step_response(cfg, 50.0, 250.0, nodes=(1, 9), duration_s=1.0, dt=2e-3):
        assert m.overshoot <= OVERSHOOT_GOAL and m.steady_state_error_kpa <= SS_ERROR_GOAL_KPA


def test_step_through_the_bus_path(operational):
    """The same step commanded the way the host does it: HOST_TARGETS frames at 150 Hz."""
    h = operational
    h.run(0.5, targets=50.0)
    trace, times = [], []
    t0 = h.bank.time
    for _ in range(150):  # one target frame set per control cycle, about 1 s
        h.run(1 / 150, targets=250.0)
        trace.append(h.chamber.gauge_kpa.copy())
        times.append(h.bank.time - t0)
    p, t = np.array(trace), np.array(times)
    for nn in (1, 9):
        rise, over, sse, _ = step_metrics(t, p[:, nn - 1], 50.0, 250.0)
        assert over <= OVERSHOOT_GOAL and sse <= SS_ERROR_GOAL_KPA and rise < 0.3


def test_metrics_on_a_known_trace():
    t = np.linspace(0.0, 1.0, 1001)
    p = 100.0 * (1.0 - np.exp(-t / 0.05)) + 0.4  # first order, tau 50 ms, settles 0.4 above target
    rise, over, sse, _ = step_metrics(t, p, 0.0, 100.0)
    # 10 % and 90 % are crossed where 100 (1 - exp(-t/tau)) = 9.6 and 89.6 (the 0.4 offset).
    assert rise == pytest.approx(0.05 * np.log(0.904 / 0.104), abs=2e-3)
    assert over == pytest.approx(0.004, abs=1e-4)
    assert sse == pytest.approx(0.4, abs=1e-3)


def test_cli_json(capsys):
    assert main(["step-response", "--json", "--duration-s", "1.0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["meets_goals"] is True
    assert [n["variant"] for n in out["nodes"]] == ["high_flow", "standard"]
    assert set(out["nodes"][0]) >= {"rise_time_s", "overshoot", "steady_state_error_kpa"}


def test_cli_rejects_targets_outside_limits(capsys):
    assert main(["step-response", "--to-kpa", "450"]) == 2
    err = capsys.readouterr().err
    assert "--to-kpa 450.0" in err and "limits" in err and "Traceback" not in err
