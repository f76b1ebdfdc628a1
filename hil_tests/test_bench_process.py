"""``umarm bench`` as its own process on udp_multicast in a private namespace, a host process opposite.

What a safety reviewer would ask of the harness itself: the nodes come up on the cross-process bus,
every frame the bench reports having sent arrived at the host process (nothing lost uncounted), a
scheduled fault shows on the host side, and the bench exits 0 with its report and trace written.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_tests.netns import GROUP, PrivateNetwork, call_result

HOST_S = 9.0  # the cyclic host's run, s: the bench's 5 s plus up to 4 s of its start-up

SCENARIO = """
[scenario]
name = "harness: status loss on node 5"
seed = 1

[[faults]]
type = "frame_loss"
start_s = 2.5
duration_s = 0.5
messages = ["NODE_STATUS_05"]
"""


def test_bench_process_against_a_host_process(private_net: PrivateNetwork, tmp_path: Path,
                                              record_property: pytest.RecordProperty) -> None:
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    out = tmp_path / "bench"
    # The host side listens first, so every frame the bench sends has a receiver.
    # The host runs HOST_S, the bench 5 s after its start-up (imports, the arm, numba's cache, the heap
    # freeze): the host must still be reading when the bench's last frame goes out, or the count below
    # misses the tail (110 and 156 frames of about 18 000 missing, none dropped by the kernel, with 7 s).
    host = private_net.python_popen("hil_tests.cyclic_host:run", "udp_multicast", GROUP, HOST_S)
    assert host.stdout.readline().strip() == "READY"
    bench = private_net.popen([sys.executable, "-m", "tools.cli", "bench", "--bus", f"udp_multicast:{GROUP}",
                               "--arm", "baseline", "--scenario", str(scenario), "--seconds", "5",
                               "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _stdout, stderr = bench.communicate(timeout=60)
        got = call_result(host, timeout=30, target="hil_tests.cyclic_host:run")
    finally:
        for proc in (bench, host):
            if proc.poll() is None:
                proc.kill()
    assert bench.returncode == 0, f"umarm bench failed (run folder {out}): {stderr[-2000:]}"
    report = json.loads((out / "bench_report.json").read_text(encoding="utf-8"))
    record_property("bench_report", json.dumps(report["wire"]))
    print(json.dumps({"wire_load": report["wire"]["load"], "frames": report["bus"],
                      "status24": report["wire"]["latency"].get("NODE_STATUS_24"), "host": got["rejected"],
                      "kernel_drops": got["kernel_drops"]}))
    assert (out / "bench_trace.asc").stat().st_size > 0
    # .get: a starved host sends no SYNC in the loss window, so no NODE_STATUS_05 is there to lose and the
    # fault has no count (a KeyError before the real-time skip, seen beside another CPU-heavy job)
    lost = report["faults"]["counts"].get("faults[0] frame_loss", {}).get("lost NODE_STATUS_05", 0)
    # Everything below needs both processes to keep up: the nodes' watchdogs want targets every 50 ms,
    # node 5 answers every SYNC (0.5 s at 150 Hz is 75 lost frames -- if the cyclic host held 150 Hz;
    # 52 were seen on a loaded machine), the status gaps are bounded at 0.1 s, and udp_multicast drops
    # what a receiver that fell behind cannot buffer (269 of 10,207 once). That is the machine, not the
    # bench: skip with the figures.
    rate = got["cycles"] / HOST_S
    pacing = report["pacing"]
    if rate < 0.98 * 150.0 or pacing["max_lag_ms"] > 50.0:
        pytest.skip(f"real time not held: the cyclic host ran {rate:.1f} of 150 Hz, the bench lagged up to "
                    f"{pacing['max_lag_ms']:.1f} ms ({lost} of 75 status frames lost in the window, "
                    f"{got['received']} of {report['bus']['frames_to_bus']} frames received)")
    # Nothing lost without being counted: what the bench put on the bus, the host received, or the
    # kernel dropped at the host's full socket buffer (udp_multicast's own loss, counted by the kernel)
    drops = got["kernel_drops"] or 0
    assert got["received"] + drops == report["bus"]["frames_to_bus"], (got, report["bus"])
    if drops:
        pytest.skip(f"real time not held: the host's socket buffer overflowed, {drops} of "
                    f"{report['bus']['frames_to_bus']} frames dropped by the kernel (counted)")
    # Nodes came up under the host process's NMT START and regulate its 100 kPa.
    assert got["first_all_operational_s"] is not None, f"nodes never all OPERATIONAL: {got['states']}"
    assert set(got["states"].values()) == {2}
    assert all(abs(p - 100.0) < 5.0 for p in got["pressure_kpa"].values()), got["pressure_kpa"]
    # The only rejection: the first NODE_STATUS_05 after the loss window is a counter skip.
    assert {k: v for k, v in got["rejected"].items() if v} == {"counter_skip": 1}
    # The scheduled fault: node 5 silent for 0.5 s on the host side, the others not.
    assert 0.45 < got["max_status_gap_s"]["5"] < 0.8
    assert got["max_status_gap_s"]["6"] < 0.1
    assert lost == pytest.approx(75, abs=3)
