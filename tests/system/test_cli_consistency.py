"""The umarm commands behave alike (issue 18, item 6): a numeric option outside its domain is one line
and exit 2 naming the option; ``--out`` needs an existing parent and a failed start leaves no empty
run folder; SIGTERM stops ``umarm bench`` as Ctrl-C does (report written, exit 0, as ``umarm host``);
a SocketCAN bus on a kernel without SocketCAN says what to use instead."""

from __future__ import annotations

import errno
import json
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.can_io import BusError, open_bus
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]

# (command, option, a value outside its domain): every numeric option with a domain (umarm monitor's
# --refresh-s and --duration are checked by the command itself)
OUT_OF_DOMAIN = [
    ("perf", "--rate-hz", "0"), ("perf", "--rate-hz", "-1"), ("perf", "--iterations", "0"),
    ("bench", "--seconds", "0"), ("bench", "--seconds", "nan"), ("bench", "--wait-for-host", "-1"),
    ("bus-report", "--bitrate", "0"), ("bus-report", "--rate-hz", "-150"),
    ("bus-report", "--jitter-ms", "-1"),
    ("demo", "--cycles", "0"), ("demo", "--period", "-4"),
    ("figure8", "--cycles", "0"), ("figure8", "--period", "0"), ("figure8", "--settle", "-1"),
    ("figure8", "--lead-in", "-1"), ("figure8", "--de-maxiter", "0"), ("figure8", "--de-popsize", "0"),
    ("hil", "--rate-hz", "0"), ("hil", "--seed", "-1"),
    ("host", "--rate-hz", "0"), ("host", "--duration", "-1"),
    ("pose-bridge", "--max-twist-deg", "0"), ("pose-bridge", "--duration", "0"),
    ("commission", "--max-kpa", "-40"),
    ("ic-benchmark", "--transitions", "0"), ("ic-benchmark", "--seed", "-3"),
    ("ic-benchmark", "--posture-spread", "0"), ("ic-benchmark", "--de-maxiter", "0"),
    ("ic-benchmark", "--de-popsize", "-2"),
    ("reconfig", "--samples", "0"), ("reconfig", "--seed", "-1"),
    ("step-response", "--volume-ml", "0"), ("step-response", "--duration-s", "-1"),
    ("validate-compliance", "--cases", "0"), ("validate-compliance", "--directions", "0"),
    ("validate-compliance", "--seed", "-1"), ("validate-compliance", "--displacement-mm", "inf"),
]


@pytest.mark.parametrize(("command", "option", "value"), OUT_OF_DOMAIN)
def test_numeric_option_outside_its_domain_is_one_line_exit_2(command: str, option: str, value: str,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main([command, f"{option}={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"umarm {command}: error: argument {option}: expected ")
    assert repr(value) in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_perf_rate_zero_is_a_user_error_in_a_real_process() -> None:
    """The reported case: ``umarm perf --rate-hz 0`` divided by zero (traceback, exit 1)."""
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "perf", "--rate-hz", "0"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "umarm perf: error: argument --rate-hz: expected a number > 0, got '0' (see umarm perf --help)"]


def listen_only(bus: str, out: Path) -> list[str]:
    return ["host", "--bus", bus, "--listen-only", "--duration", "0.1", "--out", str(out)]


def test_out_needs_an_existing_parent(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "no" / "such" / "run"
    assert main(listen_only("virtual:cli-out", out)) == 2
    err = capsys.readouterr().err.strip()
    assert f"--out {str(out)!r}: the parent folder {str(out.parent)!r} does not exist" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "no").exists()


def test_a_failed_start_leaves_no_empty_run_folder(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(listen_only("warp:drive", out)) == 2  # the bus fails after the run folder was made
    assert "unknown python-can interface 'warp'" in capsys.readouterr().err
    assert not out.exists()
    # a folder that was there before the run is not this run's to remove, empty or not
    out.mkdir()
    assert main(listen_only("warp:drive", out)) == 2
    assert out.is_dir()


def _wait_for_line(proc: subprocess.Popen[str], needle: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = proc.stdout.readline()
        if not line:
            break
        if needle in line:
            return line
    proc.kill()
    _out, err = proc.communicate()
    raise AssertionError(f"no {needle!r} from umarm bench within {timeout_s} s: {err[-2000:]}")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_bench_stops_on_sigterm_as_on_ctrl_c_with_its_report(signum: int, tmp_path: Path) -> None:
    out = tmp_path / "bench"
    # python-can's in-process virtual bus: no peer, no traffic outside the process
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "bench", "--bus", "virtual:cli-sigterm",
                             "--arm", "baseline", "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_line(proc, "umarm bench: running on", 120)
        time.sleep(0.5)
        proc.send_signal(signum)
        _stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr[-2000:]
    report = json.loads((out / "bench_report.json").read_text(encoding="utf-8"))
    assert report["interrupted"] is True and report["sim_time_s"] > 0
    assert (out / "bench_trace.asc").is_file()


def _socketcan_available() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return False
        raise
    return True


def test_socketcan_on_a_kernel_without_it_says_what_to_use_instead(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if _socketcan_available():
        pytest.skip("this kernel has SocketCAN: opening socketcan:can0 does not fail for want of it")
    with pytest.raises(BusError) as info:
        open_bus("socketcan:can0", 1_000_000)
    msg = str(info.value)
    assert msg.startswith("--bus socketcan:can0: cannot open the bus: "
                          "this kernel has no SocketCAN (CONFIG_CAN")
    for hint in ("unix:DIR", "virtual", "udp_multicast only inside a private network namespace"):
        assert hint in msg
    assert main(listen_only("socketcan:can0", tmp_path / "run")) == 2  # and through the CLI, one line
    err = capsys.readouterr().err.strip()
    assert "no SocketCAN (CONFIG_CAN" in err and len(err.splitlines()) == 1


def test_demo_help_describes_both_clocks_with_values(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    assert "virtual (default): host and emulated arm in this one process" in text
    assert "realtime: the bench in a child process" in text and "after 15 silent cycles" in text
    assert "(default 3, as the paper)" in text
    assert "_CYCLES" not in text and "WHOLE_SYSTEM" not in text  # values, not constants' names
