"""One HIL run: ``umarm bench`` and the real ``umarm host`` as two processes on the harness's
cross-process bus (``hil_tests.transport``: socketcan:vcan0 where the kernel has SocketCAN, else
udp_multicast in a private network namespace, else ``unix:``), plus the checks every scenario shares.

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

Timing (docs/hil.md): the host runs at the deployed ``HIL_RATE_HZ`` (150 Hz) with its deployed
supervision, and both processes get real-time scheduling (SCHED_RR, else nice -10) where the OS
allows it. On 2 cores shared with other work either process can still stall for tens of ms, which at
150 Hz (a node lost after 20 ms of silence) blames a healthy node: ``HilRun.timing_problem`` says when
a run did not hold real time (host lateness, skipped cycles, bench lag), and the real-time tests skip
with those figures instead of failing or lowering the rate. The deployed-timing behaviour itself is
tested in virtual time (``test_hil_virtual.py``).
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from dbc.names import CONTROL_RATE_HZ
from hil_tests.netns import GROUP, PrivateNetwork
from hil_tests.transport import Transport
from host.runlog.summary import write_summary

BENCH_READY = "umarm bench: running on"
HIL_RATE_HZ = CONTROL_RATE_HZ  # the deployed control rate (the DBC's UmarmControlRateHz)
HIL_NICE = -10  # fallback priority of host and bench where real-time scheduling is not permitted
HIL_RT_PRIORITY = 1  # SCHED_RR priority (the lowest real-time one) of host and bench, when permitted


def prioritise(pid: int, nice: int = HIL_NICE, rt_priority: int | None = HIL_RT_PRIORITY) -> str | None:
    """Raise process ``pid``'s scheduling priority; what was set ("SCHED_RR 1", "nice -10") or None.

    Why from the parent: inside ``unshare -r`` the child has no CAP_SYS_NICE towards the machine, but
    the test process (outside the namespace) may have it. Why SCHED_RR first: with nice -10 both
    processes still stalled 40-80 ms now and then under other engineers' load (a node "lost" at
    50 Hz); a real-time policy pre-empts every normal process, and the kernel's RT throttling
    (sched_rt_runtime_us) keeps the machine usable even if one of them spun. Both sleep most of each
    cycle (bench ~40 %, host ~30 % of one core), so the other work keeps more than a core."""
    if rt_priority is not None:
        try:
            os.sched_setscheduler(pid, os.SCHED_RR, os.sched_param(rt_priority))
            return f"SCHED_RR {rt_priority}"
        except (PermissionError, ProcessLookupError, OSError, AttributeError):
            pass
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
        return f"nice {os.getpriority(os.PRIO_PROCESS, pid)}"
    except (PermissionError, ProcessLookupError, OSError):
        return None


@dataclass
class HilRun:
    run_dir: Path
    host_rc: int | None = None
    bench_rc: int | None = None
    host_summary: dict[str, Any] = field(default_factory=dict)
    bench_report: dict[str, Any] = field(default_factory=dict)
    rate_hz: float = HIL_RATE_HZ
    arm: str = "baseline"
    priority: dict[str, str | None] = field(default_factory=dict)
    scenario: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # a test's own figures, merged into metrics.json
    _traces: dict[str, list[Any]] = field(default_factory=dict, repr=False)

    @property
    def cycle_s(self) -> float:
        return 1.0 / self.rate_hz

    def host_frames(self) -> list[Any]:
        """The host's trace decoded through the DBC (``hil_tests.traces.TraceFrame``), cached."""
        from bench.traces import read_trace

        if "host" not in self._traces:
            self._traces["host"] = read_trace(self.host_dir / "can_trace.asc")
        return self._traces["host"]

    def bench_frames(self) -> list[Any]:
        from bench.traces import read_trace

        if "bench" not in self._traces:
            self._traces["bench"] = read_trace(self.bench_dir / "bench_trace.asc", error_frames_rx=False)
        return self._traces["bench"]

    def fault_counts(self) -> dict[str, dict[str, int]]:
        return self.bench_report.get("faults", {}).get("counts", {})

    def host_rejected(self) -> dict[str, int]:
        return self.host_summary.get("can", {}).get("rejected", {})

    def state(self) -> dict[str, Any]:
        """The host's per-cycle state log (state.csv) as columns: numpy arrays, ``profile`` as str."""
        import csv

        import numpy as np

        with (self.host_dir / "state.csv").open(newline="") as fh:
            rows = list(csv.reader(fh))
        head, body = rows[0], rows[1:]
        cols: dict[str, Any] = {}
        for i, name in enumerate(head):
            vals = [r[i] for r in body]
            cols[name] = vals if name == "profile" else np.asarray(vals, float)
        return cols

    def node_row(self, nn: int) -> dict[str, Any]:
        return self.host_summary["nodes"][nn - 1]

    @property
    def host_dir(self) -> Path:
        return self.run_dir / "host"

    @property
    def bench_dir(self) -> Path:
        return self.run_dir / "bench"

    def text(self, name: str) -> str:
        p = self.run_dir / name
        return p.read_text(encoding="utf-8", errors="replace") if p.exists() else ""

    def timing_problem(self) -> str | None:
        """Why this run did not hold real time at its rate (None: it did): ``realtime_problem``."""
        from bench.system import realtime_problem

        why = realtime_problem(self.host_summary.get("timing", {}), self.bench_report.get("pacing", {}),
                               self.rate_hz)
        return None if why is None else f"{why}; priority {self.priority}; run folder {self.run_dir}"

    def describe(self) -> str:
        """What a failing assertion should show: the run folder and the tails of the outputs."""
        return (f"run folder {self.run_dir} (host rc {self.host_rc}, bench rc {self.bench_rc}, "
                f"{self.rate_hz:g} Hz, priority {self.priority})\n"
                f"host stderr: {self.text('host.err')[-1500:]}\n"
                f"bench stderr: {self.text('bench.err')[-1500:]}")

    # -- the shared checks -----------------------------------------------------------------------------
    def frames_consistent(self, except_ids: frozenset[int] = frozenset()) -> tuple[bool, str]:
        """(ok, why): host-received node frames == a contiguous run of bench-sent ones; host-sent frames
        all reached the bench. ``except_ids``: left out of the node-frame comparison (a babbling node's
        flood, which the transport may not carry whole; the test accounts for it separately)."""
        from bench.traces import host_ids
        from dbc.protocol import load_protocol

        bench = list(can.ASCReader(str(self.bench_dir / "bench_trace.asc")))
        host = list(can.ASCReader(str(self.host_dir / "can_trace.asc")))

        def key(m: can.Message) -> tuple[int, bytes, bool]:
            return (m.arbitration_id, bytes(m.data), m.is_error_frame)

        # ASC keeps no direction for error frames (they read back as Rx); the bench traces only the
        # error frames it sent (their udp_multicast echoes are recognised and not traced).
        bench_tx = [key(m) for m in bench if (not m.is_rx or m.is_error_frame)
                    and m.arbitration_id not in except_ids]
        bench_rx = [key(m) for m in bench if m.is_rx and not m.is_error_frame]
        host_tx = [key(m) for m in host if not m.is_rx]
        own = host_ids(load_protocol())
        host_rx = [key(m) for m in host if m.is_rx and (m.is_error_frame or m.arbitration_id not in own)
                   and m.arbitration_id not in except_ids]
        if not host_rx:
            return False, "the host received no node frame"
        starts = [i for i, k in enumerate(bench_tx) if k == host_rx[0]]
        if not any(bench_tx[i:i + len(host_rx)] == host_rx for i in starts):
            return False, (f"host received {len(host_rx)} node frames that are not a contiguous run of the "
                           f"{len(bench_tx)} the bench sent")
        if bench_rx != host_tx:
            return False, f"host sent {len(host_tx)} frames, bench received {len(bench_rx)} (or reordered)"
        return True, f"{len(host_rx)} node frames and {len(host_tx)} host frames matched"

    def metrics(self) -> dict[str, Any]:
        wire = self.bench_report.get("wire", {})
        return {"scenario": self.scenario, "rate_hz": self.rate_hz, "priority": self.priority,
                "host_rc": self.host_rc, "bench_rc": self.bench_rc,
                "stop_cause": self.host_summary.get("stop_cause"),
                "host_metrics": self.host_summary.get("metrics", {}),
                "host_timing": self.host_summary.get("timing", {}),
                "host_can": self.host_summary.get("can", {}),
                "host_node_faults": self.host_summary.get("node_faults", {}),
                "bus_load": wire.get("load"), "latency": wire.get("latency", {}),
                "bench_pacing": self.bench_report.get("pacing", {}),
                "faults": self.bench_report.get("faults", {}),
                "max_chamber_kpa": max(self.bench_report.get("max_chamber_kpa") or [float("nan")]),
                "node_states": self.bench_report.get("node_states", {}), **self.extra}

    def write_metrics(self) -> Path:
        path = self.run_dir / "metrics.json"
        write_summary(path, self.metrics())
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


def _wait_for_startup(events_log: Path, proc: subprocess.Popen, timeout_s: float) -> None:
    """Until the host's events.log says its start-up completed (or it exited, or ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        with contextlib.suppress(OSError):
            if "start-up complete" in events_log.read_text(encoding="utf-8", errors="replace"):
                return
        time.sleep(0.05)


def run_hil(net: PrivateNetwork | Transport, run_dir: Path, task: str | Path, *, arm: str = "baseline",
            scenario: Path | str | None = None, host_duration_s: float | None = None, pose_port: int = 47120,
            host_args: tuple[str, ...] = (), timeout_s: float = 120.0, linger_s: float = 0.0,
            rate_hz: float = HIL_RATE_HZ, host_config: str | None = None, nice: int | None = HIL_NICE,
            rt_priority: int | None = HIL_RT_PRIORITY, signal_host_after_s: float | None = None) -> HilRun:
    """Run bench + host once; ``task`` is a shipped task name, a TOML path or TOML text.

    ``net``: where the processes run and which bus joins them: a ``Transport`` (the harness's pick), or
    a bare ``PrivateNetwork`` (udp_multicast in it). ``scenario``: a scenario TOML path or TOML text;
    ``host_config``: host configuration TOML text (e.g. a supervision policy); ``rt_priority`` /
    ``nice``: priority of both processes (``prioritise``; both None: leave it).

    ``linger_s``: keep the bench running this long after the host exits (e.g. so a node's own watchdog
    can be seen to act once the host is gone). ``signal_host_after_s``: SIGTERM the host process this
    long after its start-up completed (an operator's ``systemctl stop``; counted from the start-up, not
    the process start, because a loaded machine takes seconds to import the host)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(task, str) and "\n" in task:
        (run_dir / "task.toml").write_text(task, encoding="utf-8")
        task = run_dir / "task.toml"
    if isinstance(scenario, str):
        (run_dir / "scenario.toml").write_text(scenario, encoding="utf-8")
        scenario = run_dir / "scenario.toml"
    bus = net.bus if isinstance(net, Transport) else f"udp_multicast:{GROUP}"
    if isinstance(net, Transport):
        pose_port = net.pose_port(pose_port)  # a free one outside a private namespace
    pose = f"udp://127.0.0.1:{pose_port}"
    run = HilRun(run_dir, rate_hz=rate_hz, arm=arm, scenario=None if scenario is None else str(scenario))
    run.extra["transport"] = bus
    bench_cmd = [sys.executable, "-m", "tools.cli", "bench", "--bus", bus, "--arm", arm, "--pose", pose,
                 "--out", str(run.bench_dir), "--wait-for-host", "60"]
    if scenario is not None:
        bench_cmd += ["--scenario", str(scenario)]
    host_cmd = [sys.executable, "-m", "tools.cli", "host", "--bus", bus, "--pose", pose, "--arm", arm,
                "--task", str(task), "--out", str(run.host_dir), "--rate-hz", f"{rate_hz:g}", *host_args]
    if host_config is not None:
        (run_dir / "host_config.toml").write_text(host_config, encoding="utf-8")
        host_cmd += ["--config", str(run_dir / "host_config.toml")]
    if host_duration_s is not None:
        host_cmd += ["--duration", f"{host_duration_s:g}"]
    bench_err = (run_dir / "bench.err").open("w")
    bench = net.popen(bench_cmd, stdout=subprocess.PIPE, stderr=bench_err, text=True)
    if nice is not None or rt_priority is not None:
        run.priority["bench"] = prioritise(bench.pid, nice if nice is not None else 0, rt_priority)
    try:
        ready = _wait_line(bench, BENCH_READY, 30.0)
        if ready is None:
            raise RuntimeError(f"umarm bench did not report ready: {run.describe()}")
        with (run_dir / "host.out").open("w") as out, (run_dir / "host.err").open("w") as err:
            host = net.popen(host_cmd, stdout=out, stderr=err, text=True)
            if nice is not None or rt_priority is not None:
                run.priority["host"] = prioritise(host.pid, nice if nice is not None else 0, rt_priority)
            try:
                if signal_host_after_s is not None:
                    _wait_for_startup(run.host_dir / "events.log", host, timeout_s)
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        host.wait(timeout=signal_host_after_s)
                    if host.poll() is None:
                        host.send_signal(signal.SIGTERM)
                run.host_rc = host.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                host.send_signal(signal.SIGINT)
                run.host_rc = host.wait(timeout=10)
        if linger_s > 0:
            time.sleep(linger_s)  # the bench runs on in real time; nothing to poll for
        bench.send_signal(signal.SIGINT)
        try:
            rest, _ = bench.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"umarm bench did not end within 30 s of SIGINT; {run.describe()}") from None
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
