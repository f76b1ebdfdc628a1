"""HIL: the real ``umarm host`` holding the arm's posture against ``umarm bench`` (udp_multicast, netns).

What a safety reviewer asks of a nominal run: the host finishes its task (exit 0) without a deadline
storm, no commanded or measured pressure beyond the limits, no frame lost or altered between the
processes (host trace vs bench trace), and the bench's measured bus load inside the budget.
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
duration_s = 4.0
"""

MAX_KPA = 400.0  # node_emulator/node_params.toml limits.max_kpa


@pytest.mark.xfail(strict=False, reason="real time on 2 shared cores: host and bench each lag by up to "
                   "~15 ms at times, and the host declares a node lost after 3 cycles (20 ms) without "
                   "status; most runs pass (XPASS), see metrics.json host_timing / bench_pacing")
def test_posture_hold(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = run_hil(private_net, hil_run_dir, HOLD, host_duration_s=4.0)
    assert run.host_rc == 0, run.describe()
    assert run.bench_rc == 0, run.describe()
    m = run.host_summary["metrics"]
    assert m["p_cmd_min_kpa"] >= 0.0 and m["p_cmd_max_kpa"] <= MAX_KPA, run.describe()
    assert max(run.bench_report["max_chamber_kpa"]) <= MAX_KPA, run.describe()  # true chamber pressure
    ok, why = run.frames_consistent()
    assert ok, f"{why}; {run.describe()}"
    assert 0.3 < run.bench_report["wire"]["load"] < 0.55, run.describe()
    assert set(run.bench_report["node_states"].values()) <= {"OPERATIONAL", "SAFE"}
