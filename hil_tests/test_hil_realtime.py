"""HIL in real time: the real ``umarm host`` process against the ``umarm bench`` process on the harness's
cross-process bus (``hil_transport``: socketcan:vcan0 where the kernel has SocketCAN, else python-can's
``udp_multicast`` in a private network namespace, else ``unix:``), at the deployed 150 Hz with
real-time priority.

Reduced to what needs real time (the behaviour at the deployed timing is tested, exactly, in virtual
time by ``test_hil_virtual.py``): the transport and the process boundary (both traces frame for frame,
nothing lost uncounted), exit codes and signals, the wake-up and latency figures, and one smoke run per
fault family (node loss, corrupted frames, bus flood, motion capture). A run that could not hold real
time on this machine (host or bench more than a cycle late: ``bench.system.realtime_problem``) is
skipped with its measured figures rather than failed: at 150 Hz a 20 ms stall of either process is a
"lost" node the arm never had.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import traces
from hil_tests import checks
from hil_tests.harness import HilRun, run_hil
from hil_tests.transport import Transport

SCENARIOS = Path(__file__).resolve().parents[1] / "bench" / "scenarios" / "hil"
HOLD = '[task]\nname = "hil-hold"\n\n[trajectory]\nkind = "hold"\nduration_s = 4.0\n'


def held(run: HilRun) -> HilRun:
    """Skip (with the figures) a run that did not hold real time; record the timing figures."""
    t = run.host_summary.get("timing", {})
    run.extra.update(
        {
            "lateness_us_p50": t.get("lateness_us_p50"),
            "lateness_us_p99": t.get("lateness_us_p99"),
            "lateness_us_max": t.get("lateness_us_max"),
        }
    )
    run.write_metrics()
    problem = run.timing_problem()
    if problem:
        pytest.skip(problem)
    return run


def test_posture_hold_at_150_hz(hil_transport: Transport, hil_run_dir: Path) -> None:
    """Nominal: exit 0, both traces frame for frame, no node lost, wake-up lateness and SYNC -> status
    latency recorded (docs/hil.md)."""
    run = held(run_hil(hil_transport, hil_run_dir, HOLD))
    checks.check_nominal_exit(run)
    checks.check_limits(run)
    checks.check_frames(run)
    assert run.host_summary["rate_hz"] == 150.0
    lat = run.bench_report["wire"]["latency"]["NODE_STATUS_24"]
    t = run.host_summary["timing"]
    print(
        f"real time 150 Hz: host lateness p50 {t['lateness_us_p50']:.0f} us, "
        f"p99 {t['lateness_us_p99']:.0f} us, "
        f"max {t['lateness_us_max']:.0f} us; NODE_STATUS_24 on the wire p50 {lat['p50_ms']:.2f} ms"
    )


def test_sigterm_is_an_orderly_stop_with_both_traces_flushed(
    hil_transport: Transport, hil_run_dir: Path
) -> None:
    run = held(run_hil(hil_transport, hil_run_dir, HOLD, signal_host_after_s=2.0))
    assert run.host_rc == 0 and run.host_summary["stop_cause"] == "SIGTERM received", run.describe()
    assert run.host_summary["estop_reason"] is None
    checks.check_frames(run)
    assert traces.first_sent(run.host_frames(), "HOST_ESTOP") is None  # orderly: no e-stop
    assert set(run.bench_report["node_states"].values()) == {"SAFE"}  # ENTER_SAFE reached every node


@pytest.mark.parametrize("scenario, node", [("node_dropout", 7), ("corrupt_persistent", 12)])
def test_node_fault_smoke(hil_transport: Transport, hil_run_dir: Path, scenario: str, node: int) -> None:
    run = held(run_hil(hil_transport, hil_run_dir, HOLD, scenario=SCENARIOS / f"{scenario}.toml",
                       linger_s=1.2))
    t_stop = checks.check_safe_stop(run, node_named=node, reason="COMM_LOSS")
    checks.check_frames(run)
    checks.check_limits(run)
    t_act = checks.stop_decided_time(run)
    last = traces.last_status(run.host_frames(), node, t_act)
    cycles = checks.detection_cycles(run, last, t_act, scenario)
    assert 3 <= cycles <= 4.5, run.describe()  # 3 silent cycles after the one that had the last status
    checks.check_safe_held(run, t_stop, silent=(node,) if scenario == "node_dropout" else ())


def test_bus_flood_smoke(hil_transport: Transport, hil_run_dir: Path) -> None:
    run = held(run_hil(hil_transport, hil_run_dir, HOLD, scenario=SCENARIOS / "babbling.toml", linger_s=1.0))
    checks.check_safe_stop(run, reason="COMM_LOSS")
    assert run.host_summary["stop_cause"].startswith("bus fault"), run.describe()
    got = {f.name for f in run.bench_frames() if f.rx and f.name in ("HOST_ESTOP", "HOST_NMT")}
    assert got == {"HOST_ESTOP", "HOST_NMT"}, run.describe()  # IDs below the flood win arbitration


def test_mocap_loss_smoke(hil_transport: Transport, hil_run_dir: Path) -> None:
    run = held(run_hil(hil_transport, hil_run_dir, HOLD, scenario=SCENARIOS / "mocap_long.toml",
                       linger_s=0.8))
    t_stop = checks.check_safe_stop(run, reason="COMM_LOSS")
    assert run.host_summary["stop_cause"].startswith("pose stream lost"), run.describe()
    checks.check_frames(run)
    checks.check_safe_held(run, t_stop)
