"""The host's worst cycles in real time, with each real-time measure of ``[realtime]`` (host.realtime).

Run: ``python -m benchmarks.host_jitter [--seconds 600] [--sets baseline,gc,mlock,fifo,affinity]
[--cpu 1] [--fifo-priority 50] [--out DIR]``; a set may name its own duration, ``--sets
baseline:600,gc:120``.

For each set, two processes as a lab starts them (docs/deploy.md): ``umarm bench --bus unix:DIR --pose
udp://127.0.0.1:PORT`` (the emulated arm, raised to SCHED_RR 1 as the HIL harness raises it, the same
in every set so only the host changes) and ``umarm host --bus unix:DIR --task <long figure-8> --config
<set> --duration SECONDS`` with the deployed 150 Hz, logging and recording; only ``[realtime]`` differs
between the sets. The reactions that would end a run are relaxed in every set (``SUPERVISION``: a
shared machine stalls a SCHED_OTHER host for 100 ms and more, and a 10-minute run must not end on the
first "lost" node); what runs each cycle is the deployed host. The sets are cumulative:

* ``baseline``: none of the measures (gc_freeze and gc_collect_in_slack off);
* ``gc``: ``gc_freeze`` + ``gc_collect_in_slack`` (the defaults);
* ``mlock``: + ``mlockall``;
* ``fifo``: + ``sched_fifo_priority`` (``--fifo-priority``);
* ``affinity``: + ``cpu_affinity = [--cpu]``;

and ``fifo_only``: SCHED_FIFO alone, the collector left as CPython runs it (what the gc measures do
once scheduling is out of the way); ``recommended``: the gc defaults and SCHED_FIFO (docs/deploy.md).

One JSON line per set: compute time (wake-up to send) max / p99.9 / p99 / p50 in us, lateness, deadline
misses, the attribution counts of host.realtime (cycles with a collection, page faults, involuntary
switches inside the compute window), its worst-cycle table, what was applied and the load average
before and after. Then a table of the figures, the probe's own cost per cycle, and the collector's
pause with the host's start-up in memory, full and young, before and after ``gc.freeze()``.
Figures only: they depend on the machine and what else runs on it; nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hil_tests.harness import prioritise

ROOT = Path(__file__).resolve().parents[1]
SETS = ("baseline", "gc", "mlock", "fifo", "affinity")  # cumulative
# fifo_only: SCHED_FIFO without the gc measures (the collector's effect under SCHED_FIFO); recommended:
# the settings docs/deploy.md recommends (the gc defaults and SCHED_FIFO)
EXTRA_SETS = ("fifo_only", "recommended")
PERIOD_S = 12.0  # the shipped figure-8's loop
# What the benchmark changes besides [realtime]: the run must go on through the stalls it measures (a
# shared machine stalls a SCHED_OTHER host for 100 ms and more), so a "lost" node is held and restarted
# instead of stopping the run, a residual finding is reported, not acted on, and a pose gap does not
# end it (0.25 s ended the first runs here; an overloaded SCHED_OTHER host even saw 10 s without a
# datagram: the controller then steps on the last pose, which costs the same per cycle). The compute per cycle
# is the deployed one (the same supervision, residual monitor, controller and logging run every cycle).
SUPERVISION = """[supervision]
lost_after_cycles = 1000
policy = "hold-others"
[residuals]
policy = "report"
[pose]
timeout_s = 3600.0

"""


def realtime_table(name: str, cpu: int, fifo_priority: int) -> str:
    """The ``[realtime]`` section of set ``name`` (cumulative, see the module doc; ``EXTRA_SETS``)."""
    if name == "fifo_only":
        gc_on, mlock, fifo, aff = False, False, True, False
    elif name == "recommended":
        gc_on, mlock, fifo, aff = True, False, True, False
    else:
        k = SETS.index(name)
        gc_on, mlock, fifo, aff = k >= 1, k >= 2, k >= 3, k >= 4
    on = str(gc_on).lower()
    lines = ["[realtime]", f"gc_freeze = {on}", f"gc_collect_in_slack = {on}",
             f"mlockall = {str(mlock).lower()}", f"sched_fifo_priority = {fifo_priority if fifo else 0}",
             f"cpu_affinity = {[cpu] if aff else []}", "worst_cycles = 10"]
    return "\n".join(lines) + "\n"


def task_toml(seconds: float) -> str:
    """The shipped figure-8 (settle, lead-in, profile switching), with enough loops for ``seconds``."""
    cycles = max(1, math.ceil(seconds / PERIOD_S) + 1)
    return f"""[task]
name = "figure8-jitter"
[trajectory]
kind = "figure8"
amplitude_m = [0.10, 0.06]
period_s = {PERIOD_S}
cycles = {cycles}
plane = "xy"
center_offset_m = [0.0, 0.0, 0.03]
settle_s = 2.0
lead_in_s = 3.0
[compliance]
sequence = ["x-soft/y-stiff", "x-stiff/y-soft"]
start_s = 5.0
switch_every_s = 6.0
blend_s = 0.3
"""


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _umarm(args: list[str], log: Path) -> subprocess.Popen:
    fh = log.open("w")
    return subprocess.Popen([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, stdout=fh, stderr=fh)


def run_set(name: str, seconds: float, cpu: int, fifo_priority: int, out: Path) -> dict[str, Any]:
    """One host run against one bench process; the figures of its summary.json."""
    folder = out / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    (folder / "task.toml").write_text(task_toml(seconds), encoding="utf-8")
    config = SUPERVISION + realtime_table(name, cpu, fifo_priority)
    (folder / "host.toml").write_text(config, encoding="utf-8")
    bus_dir = Path(tempfile.mkdtemp(prefix="umhj-", dir="/tmp"))  # short: socket paths live here
    pose = f"udp://127.0.0.1:{_free_udp_port()}"
    load0 = os.getloadavg()
    bench = _umarm(["bench", "--bus", f"unix:{bus_dir}", "--arm", "baseline", "--pose", pose, "--seconds",
                    f"{seconds + 300:g}", "--wait-for-host", "120", "--out", str(folder / "bench")],
                   folder / "bench.log")
    bench_priority = prioritise(bench.pid)
    t0 = time.monotonic()
    try:
        host = _umarm(["host", "--bus", f"unix:{bus_dir}", "--pose", pose, "--arm", "baseline", "--task",
                       str(folder / "task.toml"), "--config", str(folder / "host.toml"), "--duration",
                       f"{seconds:g}", "--out", str(folder / "run")], folder / "host.log")
        host_code = host.wait()
    finally:
        if bench.poll() is None:
            bench.send_signal(signal.SIGTERM)
        try:
            bench.wait(timeout=30)
        except subprocess.TimeoutExpired:
            bench.kill()
            bench.wait()
        shutil.rmtree(bus_dir, ignore_errors=True)
    wall = time.monotonic() - t0
    s = json.loads((folder / "run" / "summary.json").read_text())
    t, rt = s["timing"], s["realtime"] or {}
    return {
        "set": name,
        "host_exit": host_code,
        "stop_cause": s["stop_cause"],
        "wall_s": round(wall, 1),
        "load_before": [round(x, 2) for x in load0],
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "bench_priority": bench_priority,
        "cycles": t["cycles"],
        "loop_rate_hz": t["loop_rate_hz"],
        "compute_us": {k: round(t[f"compute_us_{k}"], 1) for k in ("max", "p999", "p99", "p50")},
        "lateness_us": {k: round(t[f"lateness_us_{k}"], 1) for k in ("max", "p999", "p99", "p50")},
        "deadline_misses": t["deadline_misses"],
        "skipped_cycles": t["skipped_cycles"],
        "applied": rt.get("applied"),
        "warnings": rt.get("warnings"),
        "slack_gc": rt.get("slack_gc"),
        "cycles_with": rt.get("cycles_with"),
        "totals": rt.get("totals"),
        "worst_cycles": rt.get("worst_cycles"),
    }


def probe_cost_us(batches: int = 20, n: int = 2000) -> float:
    """What host.realtime.CycleProbe adds to one cycle (woke + done), microseconds: the best of
    ``batches`` batches, so a batch this loaded machine pre-empted does not count."""
    from host.realtime import CycleProbe

    probe = CycleProbe(10)
    best = math.inf
    for _ in range(batches):
        t0 = time.perf_counter_ns()
        for k in range(n):
            probe.woke(k, 0)
            probe.done(1_000_000)  # a typical cycle: not among the worst (those add a row)
        best = min(best, (time.perf_counter_ns() - t0) / n / 1e3)
    probe.close()
    return best


def gc_pauses(repeat: int = 5) -> dict[str, float]:
    """The collector's pause in a process holding what the host holds after start-up (numpy, scipy,
    numba, cantools, the arm model, a controller on the figure-8), ms, best of ``repeat``: a full
    collection (generation 2) and a young one (0), before and after ``gc.freeze()``. Why: a pause of
    the unfrozen full collection is what lands in a cycle without ``gc_freeze``, whenever the
    allocation count happens to cross generation 2's threshold there."""
    import gc

    from dbc.protocol import load_protocol
    from host.config import HostConfig
    from host.controller.core import Controller
    from host.model.arm import load_arm
    from host.tasks.spec import load_task

    load_protocol()
    ctl = Controller(load_arm("baseline"), load_task("figure8"), HostConfig().controller, 150.0)

    def best(gen: int) -> float:
        out = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter_ns()
            gc.collect(gen)
            out = min(out, (time.perf_counter_ns() - t0) / 1e6)
        return round(out, 3)

    figures = {"objects": len(gc.get_objects()), "full_ms": best(2), "young_ms": best(0)}
    gc.freeze()
    figures.update(frozen=gc.get_freeze_count(), full_frozen_ms=best(2), young_frozen_ms=best(0))
    gc.unfreeze()
    del ctl
    return figures


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="host run per set (default 600)")
    ap.add_argument("--sets", default=",".join(SETS), help=f"comma-separated, of {', '.join(SETS)}")
    ap.add_argument("--cpu", type=int, default=1, help="the CPU of the affinity set (default 1)")
    ap.add_argument("--fifo-priority", type=int, default=50, help="SCHED_FIFO priority (default 50)")
    ap.add_argument("--out", default="runs/host-jitter", help="folder of the runs and host_jitter.json")
    args = ap.parse_args(argv)
    sets: list[tuple[str, float]] = []
    for item in (s.strip() for s in args.sets.split(",") if s.strip()):
        name, _, secs = item.partition(":")
        sets.append((name, float(secs) if secs else args.seconds))
    bad = [n for n, secs in sets if n not in SETS + EXTRA_SETS or secs <= 0]
    if bad or args.seconds <= 0:
        print(f"host_jitter: unknown set(s) {bad} (of {', '.join(SETS)}) or --seconds <= 0", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, seconds in sets:
        row = run_set(name, seconds, args.cpu, args.fifo_priority, out)
        rows.append(row)
        print(json.dumps(row), flush=True)
    probe_us = probe_cost_us()
    pauses = gc_pauses()
    (out / "host_jitter.json").write_text(json.dumps({"rows": rows, "probe_us_per_cycle": probe_us,
                                                      "gc_pauses": pauses}, indent=1), encoding="utf-8")
    print(f"\n{'set':9s} {'cycles':>7s} {'max':>8s} {'p99.9':>7s} {'p99':>6s} {'p50':>5s}  (compute us)  "
          f"{'late max':>8s} {'miss':>4s}  cycles with gc/minflt/majflt/nivcsw/off-cpu   load before/after")
    for r in rows:
        c, lat, w = r["compute_us"], r["lateness_us"], r["cycles_with"] or {}
        print(f"{r['set']:9s} {r['cycles']:7d} {c['max']:8.0f} {c['p999']:7.0f} {c['p99']:6.0f} "
              f"{c['p50']:5.0f}                {lat['max']:8.0f} {r['deadline_misses']:4d}  "
              f"{w.get('gc', '-')}/{w.get('minflt', '-')}/{w.get('majflt', '-')}/{w.get('nivcsw', '-')}"
              f"/{w.get('off_cpu', '-')}"
              f"   {r['load_before'][0]:.2f}/{r['load_after'][0]:.2f}")
    print(f"probe cost {probe_us:.2f} us per cycle (woke + done)")
    print(f"collector pause with the host's start-up in memory ({pauses['objects']} objects): full "
          f"{pauses['full_ms']:.2f} ms, young {pauses['young_ms']:.3f} ms; after gc.freeze() "
          f"({pauses['frozen']} frozen) full {pauses['full_frozen_ms']:.3f} ms, young "
          f"{pauses['young_frozen_ms']:.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
