"""The deploy path of the pose: ``umarm pose-bridge --mocap mock:hanging`` feeds a running ``umarm host``
that controls the emulated arm of ``umarm bench``: three processes, as a lab starts them, the bus on
``unix:`` and the pose on a loopback UDP port.

libmotioncapture's mock backend holds the hanging arm's seven bodies still, so the host holds the
hanging pose; what is under test is that the bridge's datagrams are the ones the host reads, every one
accepted, and that the run finishes. Real time on a shared machine may not hold 150 Hz (the bench falls
behind and a healthy node looks lost); the run is then judged by ``realtime_problem`` and skipped with
its figures, as the other real-time system tests do -- after the pose assertions, which hold either way.
"""

from __future__ import annotations

import json
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from bench.system import realtime_problem
from hil_tests.harness import prioritise
from tools.cmd_demo import REALTIME_LOST_AFTER_CYCLES

pytest.importorskip("motioncapture")

ROOT = Path(__file__).resolve().parents[2]
TASK = '[task]\nname = "hold"\n[trajectory]\nkind = "hold"\nduration_s = 2.0\n'
CONFIG = f"[supervision]\nlost_after_cycles = {REALTIME_LOST_AFTER_CYCLES}\n[logging]\nrrd = false\n"


def _umarm(*args: str) -> subprocess.Popen:
    """One ``umarm`` process, raised in priority as the HIL harness raises its host and bench (SCHED_RR
    where permitted): the three share two cores with whatever else the machine runs."""
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    prioritise(proc.pid)
    return proc


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen, timeout_s: float = 20.0) -> tuple[int, str, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


def test_the_bridge_on_the_mock_backend_feeds_a_host_run_on_the_bench_to_its_end(tmp_path: Path) -> None:
    (tmp_path / "task.toml").write_text(TASK, encoding="utf-8")
    (tmp_path / "host.toml").write_text(CONFIG, encoding="utf-8")
    bus_dir = Path(tempfile.mkdtemp(prefix="umpb-", dir="/tmp"))  # short: socket paths live here
    pose = f"udp://127.0.0.1:{_free_udp_port()}"
    bridge = bench = None
    try:
        bridge = _umarm("pose-bridge", "--mocap", "mock:hanging", "--arm", "baseline", "--pose", pose,
                        "--json")
        bench = _umarm("bench", "--bus", f"unix:{bus_dir}", "--arm", "baseline", "--seconds", "60",
                       "--wait-for-host", "60", "--out", str(tmp_path / "bench"))
        host = _umarm("host", "--bus", f"unix:{bus_dir}", "--pose", pose, "--arm", "baseline", "--task",
                      str(tmp_path / "task.toml"), "--config", str(tmp_path / "host.toml"), "--out",
                      str(tmp_path / "run"))
        h_out, h_err = host.communicate(timeout=120)
    finally:
        b_code, b_out, b_err = _stop(bridge) if bridge else (None, "", "")
        e_code, _e_out, e_err = _stop(bench) if bench else (None, "", "")
        shutil.rmtree(bus_dir, ignore_errors=True)
    assert b_code == 0, b_err[-2000:]
    assert e_code == 0, e_err[-2000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    sent = json.loads(b_out)
    # the host ran on the bridge's datagrams: every one well-formed and in order, none refused
    assert sent["refused"] == {} and sent["sent"] == sent["frames"] > 0
    assert s["pose"]["bad_datagrams"] == 0 and s["pose"]["stale_datagrams"] == 0
    assert 0 < s["pose"]["datagrams"] <= sent["sent"]
    assert s["metrics"]["control_cycles"] > 0, h_err[-2000:]  # start-up got its first pose
    bench_report = json.loads((tmp_path / "bench" / "bench_report.json").read_text())
    why = realtime_problem(s["timing"], bench_report["pacing"], s["rate_hz"],
                           s["supervision"]["lost_after_cycles"])
    print(f"bridge {sent['frames']} frames at {sent['rate_hz']} Hz; host read {s['pose']['datagrams']}, "
          f"exit {host.returncode}, {s['stop_cause']}; {why or 'real time held'}")
    if why and host.returncode != 0:
        pytest.skip(why)
    assert host.returncode == 0, h_err[-2000:]
    assert "task finished" in h_out
    if why:  # the bridge's rate is the wall clock's: seen 29 Hz of 100 while the bench fell 166 ms behind
        pytest.skip(f"the run finished, its datagram rate not judged: {why}")
    # about 100 datagrams per second over the whole run (start-up and 2 s of hold)
    assert s["pose"]["datagrams"] > 150
