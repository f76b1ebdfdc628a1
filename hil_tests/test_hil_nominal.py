"""HIL, nominal runs: the real ``umarm host`` against ``umarm bench`` (udp_multicast, private netns).

What a safety reviewer asks of a run without faults: the host finishes its task (exit 0) without
declaring a healthy node lost, no pressure commanded, measured or physically reached beyond the node
limits, no frame lost or altered between the processes (host trace vs bench trace), the measured bus
load where the budget puts it, and the task done (tip error, compliance switch visible in the
pressures). Runs are shorter than the paper's experiments (seconds, not minutes) but long enough
to show each behaviour; the host runs at ``HIL_RATE_HZ`` (docs/hil.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil_tests import checks
from hil_tests.harness import HilRun, run_hil
from hil_tests.netns import PrivateNetwork
from tools.bus_budget import frame_bits

HOLD = """
[task]
name = "hil-hold"

[trajectory]
kind = "hold"
duration_s = 4.0
"""

STEP = """
[task]
name = "hil-step"

[trajectory]
kind = "point_to_point"
hold_s = 2.5
waypoints = [{ at_s = 1.5, position_m = [0.02, 0.0, 0.02] }]
"""

SWITCH = """
[task]
name = "hil-compliance-switch"

[trajectory]
kind = "hold"
duration_s = 5.0

[compliance]
blend_s = 0.3
schedule = [{ at_s = 0.0, profile = "all-soft" }, { at_s = 2.5, profile = "all-stiff" }]
"""

FIGURE8 = """
[task]
name = "hil-figure8-short"

[trajectory]
kind = "figure8"
amplitude_m = [0.05, 0.03]
period_s = 6.0
cycles = 1
plane = "xy"
center_offset_m = [0.0, 0.0, 0.03]
settle_s = 0.5
lead_in_s = 1.0

[compliance]
sequence = ["x-soft/y-stiff", "x-stiff/y-soft"]
start_s = 1.5
switch_every_s = 3.0
blend_s = 0.3
"""


def expected_load(rate_hz: float) -> float:
    """Worst-case-stuffing load of the periodic traffic at ``rate_hz`` (CONVENTIONS.md's cycle: SYNC +
    5 targets + 24 status) plus the 10 Hz heartbeats: what the bench's wire model should measure."""
    cycle_bits = frame_bits(8) + 5 * frame_bits(8) + 24 * frame_bits(4)
    return (cycle_bits * rate_hz + 24 * frame_bits(3) * 10.0) / 1e6


def nominal(run: HilRun) -> None:
    checks.check_nominal_exit(run)
    checks.check_limits(run)
    checks.check_frames(run)
    load, want = run.bench_report["wire"]["load"], expected_load(run.rate_hz)
    run.extra["bus_load_expected"] = want
    assert 0.85 * want < load < 1.15 * want, f"bus load {load:.3f}, budget {want:.3f}; {run.describe()}"
    cycles = run.host_summary["metrics"]["control_cycles"]
    duration = run.host_summary["timing"]["cycles"] / run.rate_hz
    assert cycles >= 0.95 * duration * run.rate_hz, run.describe()
    assert set(run.bench_report["node_states"].values()) <= {"OPERATIONAL", "SAFE"}, run.describe()


def test_posture_hold(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = run_hil(private_net, hil_run_dir, HOLD, host_duration_s=4.0)
    nominal(run)
    m = run.host_summary["metrics"]
    run.extra["tip_rmse_mm"] = m["tip_rmse_mm"]
    assert m["tip_rmse_mm"] < 10.0, f"posture hold tip RMSE {m['tip_rmse_mm']:.1f} mm; {run.describe()}"
    run.write_metrics()


def test_step(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = run_hil(private_net, hil_run_dir, STEP)
    nominal(run)
    st = run.state()
    t, err = st["t_s"], st["tip_err_mm"]
    moved = np.linalg.norm(np.stack([st["x_x"], st["x_y"], st["x_z"]], 1)[-1]
                           - np.stack([st["x_x"], st["x_y"], st["x_z"]], 1)[0]) * 1e3
    final = float(np.max(err[t >= t[-1] - 0.5]))
    run.extra.update({"step_moved_mm": moved, "step_final_err_mm": final})
    print(f"step: tip moved {moved:.1f} mm of 28.3 mm, error over the last 0.5 s <= {final:.1f} mm")
    assert moved > 0.6 * 28.3, f"tip moved {moved:.1f} mm of a 28.3 mm step; {run.describe()}"
    assert final < 15.0, f"final tip error {final:.1f} mm; {run.describe()}"
    run.write_metrics()


def test_compliance_switch(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = run_hil(private_net, hil_run_dir, SWITCH)
    nominal(run)
    st = run.state()
    t = st["t_s"]
    p_cmd = np.stack([st[f"p_cmd{i:02d}_kpa"] for i in range(24)], 1)
    before = p_cmd[(t > 1.5) & (t < 2.5)].mean()
    after = p_cmd[t > 4.0].mean()
    ce = st["compliance_err"]
    run.extra.update({"p_cmd_mean_soft_kpa": float(before), "p_cmd_mean_stiff_kpa": float(after),
                      "compliance_err_after_switch": float(np.mean(ce[t > 4.0]))})
    print(f"compliance switch: mean commanded pressure {before:.1f} kPa (all-soft) -> {after:.1f} kPa "
          f"(all-stiff); compliance error after {np.mean(ce[t > 4.0]):.3f}")
    # Stiffness is linear in pressure (K_q = G p): a stiffer profile needs more pressure.
    assert after > before + 5.0, f"pressures {before:.1f} -> {after:.1f} kPa; {run.describe()}"
    profiles = set(st["profile"])
    assert {"all-soft", "all-stiff"} <= profiles, f"profiles seen {profiles}; {run.describe()}"
    run.write_metrics()


def test_figure8_short(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = run_hil(private_net, hil_run_dir, FIGURE8)
    nominal(run)
    m = run.host_summary["metrics"]
    run.extra.update({"tip_rmse_mm": m["tip_rmse_mm"], "compliance_error_mean": m["compliance_error_mean"],
                      "energy_mean_j": m["system_energy_mean_j"]})
    print(f"figure-8 (1 cycle, 6 s): tip RMSE {m['tip_rmse_mm']:.1f} mm, compliance error "
          f"{m['compliance_error_mean']:.3f}, energy {m['system_energy_mean_j']:.0f} J")
    assert m["tip_rmse_mm"] < 70.5, f"worse than the paper's iterative 70.5 mm; {run.describe()}"
    run.write_metrics()
