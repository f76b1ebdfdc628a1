"""HIL faults: the real ``umarm host`` against ``umarm bench`` with a scheduled fault (udp_multicast, netns).

Detection time is measured inside the host's own CAN trace (one clock): from the last status frame the
lost node got onto the bus to the host's HOST_ESTOP. Both processes run in real time on 2 shared cores;
see test_hil_posture.py for why these are non-strict xfails.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil_tests.harness import run_hil
from hil_tests.netns import PrivateNetwork

HOLD = """
[task]
name = "hil-hold"

[trajectory]
kind = "hold"
duration_s = 5.0
"""

DROPOUT = """
[scenario]
name = "hil: node 7 drops out"

[[faults]]
type = "node_dropout"
start_s = 1.5
nodes = [7]
"""

CYCLE_S = 1.0 / 150.0
ESTOP_ID, STATUS_07 = 0x000, 0x187
MAX_KPA = 400.0

REAL_TIME = pytest.mark.xfail(strict=False, reason="real time on 2 shared cores: host and bench each lag "
                              "up to ~15 ms at times; the host may declare another node lost first")


@REAL_TIME
def test_node_dropout_detected_within_three_cycles_and_safe(private_net: PrivateNetwork,
                                                            hil_run_dir: Path) -> None:
    scenario = hil_run_dir / "scenario.toml"
    scenario.write_text(DROPOUT, encoding="utf-8")
    run = run_hil(private_net, hil_run_dir, HOLD, scenario=scenario, host_duration_s=5.0, linger_s=1.0)
    assert run.host_rc == 3, run.describe()  # safe stop on a fault
    assert "VALVE_07" in run.host_summary["stop_cause"], run.describe()
    trace = run.host_trace()
    estop = [m.timestamp for m in trace if not m.is_rx and m.arbitration_id == ESTOP_ID]
    assert estop, f"no HOST_ESTOP in the host trace; {run.describe()}"
    last_status = max(m.timestamp for m in trace if m.is_rx and m.arbitration_id == STATUS_07
                      and m.timestamp < estop[0])
    detection = estop[0] - last_status
    print(f"node 7 dropout: HOST_ESTOP {detection * 1e3:.1f} ms after its last status")
    assert detection <= 4 * CYCLE_S, f"detected after {detection * 1e3:.1f} ms; {run.describe()}"
    # Safe state reached: every node SAFE once the host is gone -- node 7 by its own watchdog.
    assert set(run.bench_report["node_states"].values()) == {"SAFE"}, run.bench_report["node_states"]
    assert max(run.bench_report["max_chamber_kpa"]) <= MAX_KPA
    ok, why = run.frames_consistent()
    assert ok, f"{why}; {run.describe()}"
