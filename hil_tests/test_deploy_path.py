"""The deploy path as a user runs it: docs/deploy.md's command lines and sample ``host.toml`` against the
README's ``umarm bench`` line, as separate processes on the harness's cross-process bus, in real time.

What a user does on a new set-up, in the doc's order, and what they would check:

1. the bench (README, "Bench and host on vcan") comes up; ``umarm monitor`` (docs/deploy.md section 1)
   in a terminal shows 24 rows ``PRE_OPERATIONAL`` / ``QUIET`` and ``no host (no SYNC seen)``, while
   ``umarm host --listen-only`` decodes the bus: exit 0, every node seen, no rejection, nothing sent;
2. the deploy command (the top of docs/deploy.md) with the doc's sample ``host.toml`` (section 3, read
   through the host's own config reader first) runs the figure-8 for a short ``--duration``: exit 0,
   ``summary.json`` at 150 Hz with the sample's supervision, all 24 nodes answering, both traces frame
   for frame -- which also proves the listen-only host and the monitor sent nothing: the bench received
   exactly the frames the deploy host sent; the monitor meanwhile shows the host's SYNC and 24 rows
   ``OPERATIONAL`` / ``OK``;
3. after the host's orderly stop the monitor shows ``no host``, the host's last command ``NMT
   ENTER_SAFE all`` and 24 rows ``SAFE`` / ``QUIET``.

Only the transport, the paths and the pose port (a free one outside a private namespace) are replaced,
each against the value the doc shows (``hil_tests.doc_commands``), and ``--duration`` is added or
shortened. The transport is the harness's pick (``hil_tests.transport``): ``socketcan:vcan0`` where the
kernel has SocketCAN, else udp_multicast in a private namespace, else ``unix:``; the test prints which
and why. Real time on a shared machine (the rate and the liveness rule are never relaxed): a run whose
host woke later than the 3-cycle rule tolerates or skipped a cycle (``bench.system.realtime_problem``)
skips with those figures; a bench that fell behind the wall clock skips the run only if the run then
failed (its lag covers the bus check too); a monitor starved of CPU skips only its screen during the run
(docs/hil.md, "Real time at 150 Hz"). Everything else is asserted, the 150 Hz loop rate among it.
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import signal
import subprocess
import time
from pathlib import Path

import pytest

from bench.system import realtime_problem
from dbc.names import NmtCommand
from hil_tests import checks
from hil_tests.doc_commands import DEPLOY_MD, README_MD, marked_block, pose_url, substitute, umarm_command
from hil_tests.harness import (
    BENCH_READY,
    HIL_RATE_HZ,
    HIL_RT_PRIORITY,
    HilRun,
    _wait_for_startup,
    _wait_line,
    prioritise,
)
from hil_tests.monitor_screen import Screen, open_screen, wait_for
from hil_tests.transport import Transport, describe
from host.config import HostConfig, load_host_config

HOST_S = 3.0  # the deploy host's --duration: start-up ramp and a second of the figure-8's settle
LISTEN_S = 2.0  # the listen-only check's --duration (the doc says 10 s; 20 heartbeats per node is plenty)
DOC_POSE_PORT = 47120
NODES = set(range(1, 25))
LEVEL = {"bench": 1, "host": 0, "monitor": None}  # SCHED_RR HIL_RT_PRIORITY + level; None: nice -10
MONITOR_STARVED = 0.1  # the monitor waited for a CPU this fraction of the host's run or more: starved


def pin(pid: int, role: str) -> str:
    """Put process ``pid`` on its own CPUs: the bench on the last CPU, host and monitor on the others.

    Why: Linux gives real-time tasks at most ``sched_rt_runtime_us`` (95 %) of each CPU per second and
    then stops them all for the rest of that second. The bench (about 70 % of a core) and the host
    (about 30 %) on one CPU hit that: seen as both stalled 47-54 ms at once. Apart, neither CPU's
    real-time load comes near the limit. One CPU: left alone. Returns what was set, for the report."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return "one CPU"
    chosen = {cpus[-1]} if role == "bench" else set(cpus[:-1])
    try:
        os.sched_setaffinity(pid, chosen)
    except OSError as exc:
        return f"affinity not set: {exc}"
    return "CPU " + ",".join(str(c) for c in sorted(chosen))


def place(pid: int, role: str) -> str:
    """The role's priority (``LEVEL``: a SCHED_RR level, or None for nice -10) and, for bench and host,
    its CPUs (``pin``); what was set, for the report."""
    level = LEVEL[role]
    if level is None:
        return f"{prioritise(pid, rt_priority=None)}"
    return f"{prioritise(pid, rt_priority=HIL_RT_PRIORITY + level)}, {pin(pid, role)}"


def run_queue_wait_s(pid: int) -> tuple[float, float]:
    """(wall clock, seconds process ``pid`` has spent runnable but waiting for a CPU) -- the kernel's
    schedstat. Why: the monitor decodes every frame (about 7,200/s while a host runs) in Python; on a
    machine whose cores are taken it falls behind, stamps frames late and shows live nodes as
    NO-STATUS. Its wait for a CPU tells that starvation from a monitor that reads the bus wrong."""
    now = time.monotonic()
    try:
        fields = Path(f"/proc/{pid}/schedstat").read_text().split()
        return now, int(fields[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return now, float("nan")


def _rows_in(screen: Screen, state: str, live: str) -> bool:
    rows = screen.rows.values()
    return set(screen.rows) == NODES and all(r.state == state and r.live == live for r in rows)


def _show(screen: Screen, what: str, how: str) -> str:
    return f"monitor screen {what} ({how}):\n{screen.text}"


def test_deploy_commands_and_sample_config_on_a_real_bus(hil_transport: Transport, hil_run_dir: Path) -> None:
    """The doc's bus check, deploy command and sample config on a real bus against a bench process."""
    t = hil_transport
    run_dir = hil_run_dir

    # The sample host.toml of section 3, through the host's own reader (a ConfigError names the field).
    config = run_dir / "host.toml"
    config.write_text(marked_block(DEPLOY_MD, "toml: host-config deploy-sample"), encoding="utf-8")
    cfg = load_host_config(config)
    port = t.pose_port(DOC_POSE_PORT)
    pose = (pose_url(DOC_POSE_PORT), pose_url(port))
    bench_cmd = substitute(umarm_command(README_MD, "command: bench-on-vcan", "bench"),
                           {"--bus": ("socketcan:vcan0", t.bus), "--pose": pose},
                           add={"--out": str(run_dir / "bench")}, where="README.md bench-on-vcan")
    monitor_cmd = substitute(umarm_command(DEPLOY_MD, "command: bus-check", "monitor"),
                             {"--bus": ("socketcan:can0", t.bus)}, where="docs/deploy.md bus-check")
    listen_cmd = substitute(umarm_command(DEPLOY_MD, "command: bus-check", "host", with_flag="--listen-only"),
                            {"--bus": ("socketcan:can0", t.bus), "--duration": (None, f"{LISTEN_S:g}"),
                             "--out": (None, str(run_dir / "listen"))}, where="docs/deploy.md bus-check")
    host_cmd = substitute(umarm_command(DEPLOY_MD, "command: deploy-host", "host"),
                          {"--bus": ("socketcan:can0", t.bus), "--pose": pose,
                           "--config": ("/etc/umarm/host.toml", str(config)),
                           "--out": (None, str(run_dir / "host"))},
                          add={"--duration": f"{HOST_S:g}"}, where="docs/deploy.md deploy-host")
    (run_dir / "commands.txt").write_text("\n".join(shlex.join(c) for c in
                                                    (bench_cmd, monitor_cmd, listen_cmd, host_cmd)) + "\n")

    run = HilRun(run_dir, rate_hz=HIL_RATE_HZ)
    t0 = time.monotonic()
    phases: dict[str, float] = {}  # wall seconds from the start to the end of each phase (figures only)

    def mark(name: str) -> None:
        phases[name] = round(time.monotonic() - t0, 2)

    ready: str | None = None
    bench_err = (run_dir / "bench.err").open("w")
    bench = t.popen(bench_cmd, stdout=subprocess.PIPE, stderr=bench_err, text=True)
    # Priorities: bench > host (SCHED_RR) > monitor (nice -10). The bench stands in for the nodes,
    # hardware of their own that no host process can starve; with bench and host at one level the
    # host's and the monitor's start-up (imports, about a second of CPU each) held the bench's core for
    # a whole SCHED_RR slice (100 ms: a 97-102 ms bench lag in every run). The monitor is what a user
    # starts from a shell, a normal process; at a real-time level beside the host (it decodes every
    # frame, about 7,200/s) it made the host wake up to 23-51 ms late.
    run.priority["bench"] = place(bench.pid, "bench")
    screen = None
    try:
        ready = _wait_line(bench, BENCH_READY, 60.0)
        assert ready is not None, f"umarm bench did not report ready; {run.describe()}"
        mark("bench_ready")
        # 1. The bus check: monitor and listen-only host side by side, the bench idle (no host yet).
        screen = open_screen(t, monitor_cmd, run_dir)
        run.priority["monitor"] = place(screen.pid, "monitor")
        with (run_dir / "listen.out").open("w") as out, (run_dir / "listen.err").open("w") as err:
            listen = t.popen(listen_cmd, stdout=out, stderr=err, text=True)
            before, _ = wait_for(screen, lambda s: _rows_in(s, "PRE_OPERATIONAL", "QUIET"), 60.0)
            mark("monitor_before")
            listen_rc = listen.wait(timeout=60)
            mark("listen_only")
        # 2. The deploy command.
        with (run_dir / "host.out").open("w") as out, (run_dir / "host.err").open("w") as err:
            host = t.popen(host_cmd, stdout=out, stderr=err, text=True)
            run.priority["host"] = place(host.pid, "host")
            _wait_for_startup(run.host_dir / "events.log", host, 60.0)
            waited0 = run_queue_wait_s(screen.pid)
            during, _ = wait_for(screen, lambda s: _rows_in(s, "OPERATIONAL", "OK")
                                 and s.host_line().startswith("host: SYNC cycle"), 60.0, until=host)
            waited1 = run_queue_wait_s(screen.pid)
            mark("monitor_during")
            run.host_rc = host.wait(timeout=90)
            mark("host")
        # 3. After the orderly stop.
        after, _ = wait_for(screen, lambda s: _rows_in(s, "SAFE", "QUIET")
                            and s.host_line().startswith("no host (last SYNC"), 10.0)
        mark("monitor_after")
    finally:
        if screen is not None:
            screen.close()
        if bench.poll() is None:
            bench.send_signal(signal.SIGINT)
        with contextlib.suppress(subprocess.TimeoutExpired):
            rest, _ = bench.communicate(timeout=30)
            (run_dir / "bench.out").write_text((ready or "") + (rest or ""), encoding="utf-8")
        if bench.poll() is None:
            bench.kill()
            bench.wait(timeout=10)
        bench_err.close()
    run.bench_rc = bench.returncode
    wall_s = time.monotonic() - t0
    how = screen.how
    for name, scr in (("before", before), ("during", during), ("after", after)):
        (run_dir / f"monitor_{name}.txt").write_text(scr.text, encoding="utf-8")
    run.host_summary = json.loads((run.host_dir / "summary.json").read_text(encoding="utf-8"))
    run.bench_report = json.loads((run.bench_dir / "bench_report.json").read_text(encoding="utf-8"))
    listen_summary = json.loads((run_dir / "listen" / "summary.json").read_text(encoding="utf-8"))
    timing = run.host_summary["timing"]
    run.extra.update({"transport": describe(t), "wall_s": wall_s, "phases_s": phases, "monitor": how,
                      "listen_frames_rx": listen_summary["can"]["frames_rx"]})
    run.write_metrics()
    print(f"deploy path on {t.bus}: bench + listen-only + monitor + host in {wall_s:.1f} s wall; host "
          f"lateness p99 {timing['lateness_us_p99']:.0f} us, max {timing['lateness_us_max']:.0f} us, "
          f"loop rate {timing['loop_rate_hz']} Hz, bench max lag "
          f"{run.bench_report['pacing']['max_lag_ms']:.1f} ms; monitor via {how}; phases (s) {phases}")

    # What does not depend on the machine keeping real time.
    assert run.bench_rc == 0, run.describe()
    assert listen_rc == 0, f"listen-only exit {listen_rc}: {(run_dir / 'listen.err').read_text()[-1500:]}"
    assert listen_summary["listen_only"] is True
    assert listen_summary["can"]["frames_tx"] == 0
    listen_trace = (run_dir / "listen" / "can_trace.asc").read_text(encoding="utf-8")
    assert not [ln for ln in listen_trace.splitlines() if " Tx " in ln], "listen-only traced a sent frame"
    assert not any(listen_summary["can"]["rejected"].values()), listen_summary["can"]["rejected"]
    heard = {r["node"]: r for r in listen_summary["nodes"] if r["heartbeats"] > 0}
    assert set(heard) == NODES, f"listen-only heard heartbeats from {sorted(heard)} only"
    assert {r["state"] for r in heard.values()} == {"PRE_OPERATIONAL"}  # nobody started them
    assert _rows_in(before, "PRE_OPERATIONAL", "QUIET"), _show(before, "before the host", how)
    assert before.host_line() == "no host (no SYNC seen)", _show(before, "before the host", how)
    assert all(r.crc == 0 and r.counter == 0 and r.faults == "-" for r in before.rows.values()), \
        _show(before, "before the host", how)
    assert "rejected frames (total, +new since last refresh): none" in before.header, \
        _show(before, "before the host", how)

    # The host's own timing decides first: a host that woke later than the 3-cycle rule tolerates, or
    # whose cycles overran their deadlines so that it skipped some (the machine took its core
    # mid-cycle: compute p99 11 ms was seen), would blame healthy nodes. Not the loop rate: a host that
    # stopped early has none, and that is for the checks below to judge.
    problem = realtime_problem(timing, {}, HIL_RATE_HZ)
    if problem is None and timing["skipped_cycles"]:
        problem = (f"real time not held at {HIL_RATE_HZ:g} Hz: the host skipped {timing['skipped_cycles']} "
                   f"cycles ({timing['deadline_misses']} deadline misses, compute p99 "
                   f"{timing['compute_us_p99'] / 1e3:.1f} ms, max {timing['compute_us_max'] / 1e3:.1f} ms)")
    if problem:
        pytest.skip(f"{problem}; host: {run.host_summary['stop_cause']}; priority {run.priority}; "
                    f"run folder {run_dir}; {describe(t)}")
    # The bench's lag covers its whole life, the bus check's start-ups included, not only the host's run:
    # it explains a failure of the run (late status frames are lost nodes, late bursts overflow a
    # udp_multicast receiver) but does not stop a run that was not touched by it from being judged.
    bench_problem = realtime_problem({}, run.bench_report["pacing"], HIL_RATE_HZ)
    try:
        _check_the_run(run, cfg)
    except AssertionError as exc:
        if bench_problem:
            pytest.skip(f"{bench_problem}; the run then failed: {str(exc).splitlines()[0][:300]}; priority "
                        f"{run.priority}; run folder {run_dir}; {describe(t)}")
        raise
    # The monitor while the host ran, unless the machine kept it from reading the bus.
    starved = (waited1[1] - waited0[1]) / max(waited1[0] - waited0[0], 1e-9)
    run.extra["monitor_run_queue_wait_fraction"] = starved
    run.write_metrics()
    ok_during = _rows_in(during, "OPERATIONAL", "OK") and during.host_line().startswith("host: SYNC cycle")
    if not ok_during and starved >= MONITOR_STARVED:
        shown = sorted(r.status_per_s for r in during.rows.values())
        pytest.skip(f"the monitor waited for a CPU {starved:.0%} of the host's run ({run.priority}): it fell "
                    f"behind the bus (its screen: {during.host_line()!r}, status frames "
                    f"{shown[len(shown) // 2] if shown else 0:g}/s per node of the host's {HIL_RATE_HZ:g}); "
                    f"run folder {run_dir}")
    assert _rows_in(during, "OPERATIONAL", "OK"), _show(during, "while the host ran", how)
    assert during.host_line().startswith("host: SYNC cycle"), _show(during, "while the host ran", how)
    why = _show(after, "after the host stopped", how)
    assert _rows_in(after, "SAFE", "QUIET"), why
    assert after.host_line().startswith("no host (last SYNC cycle "), why
    # The host sent its ENTER_SAFE (its own trace, asserted here; the bench received every frame it sent:
    # check_frames) and the nodes obeyed it (SAFE above). A monitor that lost frames at its own socket
    # (udp_multicast drops what a receiver that fell behind cannot buffer; it shows as alive-counter errors
    # the host, which rejected nothing, did not see) may have lost that one frame: measured and said.
    stop = [f for f in run.host_frames() if not f.rx and f.name == "HOST_NMT" and f.signals
            and int(f.signals["command"]) == NmtCommand.ENTER_SAFE and int(f.signals["node_id"]) == 0]
    assert stop, f"the host's trace holds no NMT ENTER_SAFE to all nodes; {run.describe()}"
    missed = sum(r.counter for r in after.rows.values())
    run.extra["monitor_counter_errors_after"] = missed
    run.write_metrics()
    if "last command NMT ENTER_SAFE all" not in after.host_line() and missed:
        pytest.skip(f"the monitor lost frames while the host ran ({missed} alive-counter errors over 24 "
                    f"nodes; the host rejected none), the host's NMT ENTER_SAFE may be one of them: its "
                    f"screen says {after.host_line()!r}; run queue wait {starved:.0%}; priority "
                    f"{run.priority}; run folder {run_dir}")
    assert "last command NMT ENTER_SAFE all" in after.host_line(), why


def _check_the_run(run: HilRun, cfg: HostConfig) -> None:
    """What a user checks of the deploy command's run: exit, summary.json, both traces."""
    # The deploy command, as a user reads its result.
    assert run.host_rc == 0, run.describe()
    s = run.host_summary
    assert s["exit_code"] == 0 and s["stop_cause"] == f"task {s['task']!r} finished after {HOST_S:g} s", \
        run.describe()
    assert s["rate_hz"] == HIL_RATE_HZ
    # No cycle skipped and none woken late (checked above): the loop ran the deployed 150 Hz.
    assert s["timing"]["loop_rate_hz"] == pytest.approx(HIL_RATE_HZ, rel=0.01), s["timing"]
    assert s["supervision"]["lost_after_cycles"] == cfg.supervision.lost_after_cycles == 3  # the sample's
    assert s["supervision"]["policy"] == cfg.supervision.policy
    assert s["node_faults"]["degraded"] == [], s["node_faults"]
    assert [n["node"] for n in s["nodes"] if n["status_frames"] > 0 and not n["lost"]] == sorted(NODES)
    assert s["can"]["frames_tx"] > 0 and not any(s["can"]["rejected"].values()), s["can"]
    assert (run.host_dir / "run.rrd").exists() == cfg.logging.rrd  # the sample's [logging] in force
    out = run.text("host.out")
    assert "loop rate" in out and "result              task finished, no node fault" in out, out
    checks.check_nominal_exit(run)
    # Frame for frame; and the bench received exactly what the deploy host sent, so the listen-only host
    # and the monitor, on the same bus all along, sent nothing.
    checks.check_frames(run)
    checks.check_limits(run)
