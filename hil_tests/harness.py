"""One HIL run: ``umarm bench`` and the real ``umarm host`` as two processes on udp_multicast, in a
private network namespace, plus the checks every scenario shares.

Order: the bench starts first and prints its ready line once its bus is open, then waits for the
host's first frame before its simulation clock starts (``--wait-for-host``: the host's start-up does not
compete with a bench already pacing in real time); the host starts (it waits for the nodes itself);
when the host exits, the bench gets SIGINT and writes its report.
Both write into one run folder::

    RUN/host/...              umarm host's run folder (can_trace.asc, events.log, run.rrd, summary.json)
    RUN/bench/                bench_report.json, bench_trace.asc
    RUN/{host,bench}.{out,err} the processes' output
    RUN/metrics.json          what a later run is compared with

``frames_consistent`` checks "nothing lost without being counted": the node frames the host received
are exactly a contiguous run of the frames the bench put on the bus (same order, same bytes), and every
frame the host sent was received by the bench.
"""

from __future__ import annotations

import json
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from hil_tests.netns import GROUP, PrivateNetwork

BENCH_READY = "umarm bench: running on"


def _host_ids() -> set[int]:
    """IDs the host sends (DBC senders): on udp_multicast the host's trace also holds their echoes."""
    from dbc.protocol import load_protocol

    return {m.frame_id for m in load_protocol().messages if m.senders == ["HOST"]}


@dataclass
class HilRun:
    run_dir: Path
    host_rc: int | None = None
    bench_rc: int | None = None
    host_summary: dict[str, Any] = field(default_factory=dict)
    bench_report: dict[str, Any] = field(default_factory=dict)

    @property
    def host_dir(self) -> Path:
        return self.run_dir / "host"

    @property
    def bench_dir(self) -> Path:
        return self.run_dir / "bench"

    def text(self, name: str) -> str:
        p = self.run_dir / name
        return p.read_text(encoding="utf-8", errors="replace") if p.exists() else ""

    def describe(self) -> str:
        """What a failing assertion should show: the run folder and the tails of the outputs."""
        return (f"run folder {self.run_dir} (host rc {self.host_rc}, bench rc {self.bench_rc})\n"
                f"host stderr: {self.text('host.err')[-1500:]}\n"
                f"bench stderr: {self.text('bench.err')[-1500:]}")

    # -- the shared checks -----------------------------------------------------------------------------
    def frames_consistent(self) -> tuple[bool, str]:
        """(ok, why): host-received node frames == a contiguous run of bench-sent ones; host-sent frames
        all reached the bench."""
        bench = list(can.ASCReader(str(self.bench_dir / "bench_trace.asc")))
        host = list(can.ASCReader(str(self.host_dir / "can_trace.asc")))

        def key(m: can.Message) -> tuple[int, bytes, bool]:
            return (m.arbitration_id, bytes(m.data), m.is_error_frame)

        bench_tx = [key(m) for m in bench if not m.is_rx]
        bench_rx = [key(m) for m in bench if m.is_rx]
        host_tx = [key(m) for m in host if not m.is_rx]
        own = _host_ids()
        host_rx = [key(m) for m in host if m.is_rx and (m.is_error_frame or m.arbitration_id not in own)]
        if not host_rx:
            return False, "the host received no node frame"
        starts = [i for i, k in enumerate(bench_tx) if k == host_rx[0]]
        if not any(bench_tx[i:i + len(host_rx)] == host_rx for i in starts):
            return False, (f"host received {len(host_rx)} node frames that are not a contiguous run of the "
                           f"{len(bench_tx)} the bench sent")
        if bench_rx != host_tx:
            return False, f"host sent {len(host_tx)} frames, bench received {len(bench_rx)} (or reordered)"
        return True, f"{len(host_rx)} node frames and {len(host_tx)} host frames matched"

    def host_trace(self) -> list[can.Message]:
        """The host's CAN trace (both directions; timestamps relative to its first frame)."""
        return list(can.ASCReader(str(self.host_dir / "can_trace.asc")))

    def metrics(self) -> dict[str, Any]:
        wire = self.bench_report.get("wire", {})
        return {"host_rc": self.host_rc, "bench_rc": self.bench_rc,
                "host_metrics": self.host_summary.get("metrics", {}),
                "host_timing": self.host_summary.get("timing", {}),
                "host_can": self.host_summary.get("can", {}),
                "bus_load": wire.get("load"), "latency": wire.get("latency", {}),
                "bench_pacing": self.bench_report.get("pacing", {}),
                "faults": self.bench_report.get("faults", {})}

    def write_metrics(self) -> Path:
        path = self.run_dir / "metrics.json"
        path.write_text(json.dumps(self.metrics(), indent=2), encoding="utf-8")
        return path


def _wait_line(proc: subprocess.Popen, prefix: str, timeout_s: float) -> str | None:
    """Read proc's stdout lines until one starts with ``prefix`` (None on timeout or exit)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            return None
        line = proc.stdout.readline()  # type: ignore[union-attr]
        if not line:
            return None
        if line.startswith(prefix):
            return line
    return None


def run_hil(net: PrivateNetwork, run_dir: Path, task: str | Path, *, arm: str = "baseline",
            scenario: Path | None = None, host_duration_s: float | None = None, pose_port: int = 47120,
            host_args: tuple[str, ...] = (), timeout_s: float = 120.0, linger_s: float = 0.0) -> HilRun:
    """Run bench + host once; ``task`` is a shipped task name, a TOML path or TOML text.

    ``linger_s``: keep the bench running this long after the host exits (e.g. so a node's own watchdog
    can be seen to act once the host is gone)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(task, str) and "\n" in task:
        (run_dir / "task.toml").write_text(task, encoding="utf-8")
        task = run_dir / "task.toml"
    bus = f"udp_multicast:{GROUP}"
    pose = f"udp://127.0.0.1:{pose_port}"
    run = HilRun(run_dir)
    bench_cmd = [sys.executable, "-m", "tools.cli", "bench", "--bus", bus, "--arm", arm, "--pose", pose,
                 "--out", str(run.bench_dir), "--wait-for-host", "60"]
    if scenario is not None:
        bench_cmd += ["--scenario", str(scenario)]
    host_cmd = [sys.executable, "-m", "tools.cli", "host", "--bus", bus, "--pose", pose, "--arm", arm,
                "--task", str(task), "--out", str(run.host_dir), *host_args]
    if host_duration_s is not None:
        host_cmd += ["--duration", f"{host_duration_s:g}"]
    bench_err = (run_dir / "bench.err").open("w")
    bench = net.popen(bench_cmd, stdout=subprocess.PIPE, stderr=bench_err, text=True)
    try:
        ready = _wait_line(bench, BENCH_READY, 30.0)
        if ready is None:
            raise RuntimeError(f"umarm bench did not report ready: {run.describe()}")
        with (run_dir / "host.out").open("w") as out, (run_dir / "host.err").open("w") as err:
            host = net.popen(host_cmd, stdout=out, stderr=err, text=True)
            try:
                run.host_rc = host.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                host.send_signal(signal.SIGINT)
                run.host_rc = host.wait(timeout=10)
        if linger_s > 0:
            time.sleep(linger_s)  # the bench runs on in real time; nothing to poll for
        bench.send_signal(signal.SIGINT)
        rest, _ = bench.communicate(timeout=30)
        (run_dir / "bench.out").write_text((ready or "") + (rest or ""), encoding="utf-8")
        run.bench_rc = bench.returncode
    finally:
        if bench.poll() is None:
            bench.kill()
            bench.wait(timeout=10)
        bench_err.close()
    for attr, path in (("host_summary", run.host_dir / "summary.json"),
                       ("bench_report", run.bench_dir / "bench_report.json")):
        if path.exists():
            setattr(run, attr, json.loads(path.read_text(encoding="utf-8")))
    run.write_metrics()
    return run
