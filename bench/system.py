"""The whole system: the real host program against the emulated arm, in virtual or in real time.

``run_system`` is what ``umarm demo``, ``umarm hil`` and the other whole-system commands call. It wires,
and adds nothing to, the two programs that already exist:

* the host: ``host.app.HostApp`` -- the object ``umarm host`` runs -- with a bus handle and a
  ``PoseSource``. The host does not know the bench is there (CONVENTIONS.md, "Parts never do"): it gets
  no callback into the bench, only ``on_cycle`` for the progress report;
* the bench: an ``EmulatedArm`` (MuJoCo plant, 24 node firmwares, wire timing model, scenario faults,
  mocap emulation).

Two clocks (docs/bench.md):

* ``clock="virtual"`` (lock-step, ``bench.cosim``): host and bench in this process on one
  ``VirtualTimeLoop`` whose clock is the simulation's. The deployed host runs at exactly its rate with
  its deployed supervision, every frame arrives at the instant the wire model computes, and the run is a
  pure function of (arm, task, scenario, seed): the same CAN trace and state log bytes every time.
* ``clock="realtime"``: the host in this process on a real event loop, the bench in a child interpreter
  (``python -m bench.system_child``, ``_BenchProcess``) paced to the wall clock, the two on a ``unix:``
  bus (AF_UNIX datagrams, ``host.unix_bus``) in a private temporary directory and the pose on a loopback
  UDP port: transport, process boundaries and wake-up latency are real, and so is the machine's load.

Run folder (``host.runlog.run_folder.RunFolder``): the host's files (``can_trace.asc``, ``state.csv``,
``run.rrd``, ``events.log``, ``summary.json``) plus ``bench_report.json`` and ``bench_trace.asc`` (the
bench's view of the bus: the wire's in virtual time, the child process's on ``unix:`` in real time, each
on one clock); ``summary.json`` gains a
``system`` section (clock, achieved loop rate, measured bus load, bench pacing or simulation speed).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import pickle
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.node_coupling import node_config_for_arm
from bench.runner import BenchRunner, EmulatedArm
from bench.scenario import HOST, Scenario, load_scenario
from dbc.names import CONTROL_RATE_HZ
from dbc.protocol import load_protocol
from host.app import HostApp
from host.build import build_host
from host.can_io import open_bus
from host.config import HostConfig
from host.model.arm import ArmModel, load_arm
from host.pose_source import PoseSource
from host.rates import check_duration_s, check_rate_hz
from host.runlog.run_folder import RunFolder
from host.runlog.summary import write_summary
from host.tasks.spec import Task, load_task
from host.unix_bus import UnixDatagramBus
from plant.mocap_udp import MocapSender
from umarm_errors import UmarmError

Progress = Callable[[float, float], None]  # (task seconds done, task seconds in all)

CLOCKS = ("virtual", "realtime")
WAIT_FOR_HOST_S = 60.0  # the bench waits this long for the host's first frame


@dataclass
class SystemRun:
    """What one whole-system run produced: the host's exit code, the run folder and the figures."""

    exit_code: int
    run_dir: Path
    summary: dict[str, Any]
    trace: Path
    rrd: Path | None
    state_log: Path
    bench_report: Path
    clock: str = "virtual"
    wall_time_s: float = 0.0
    transmissions: list[Any] | None = None  # virtual time, keep_transmissions: every frame on the wire


class _BenchProcess:
    """The bench in a child interpreter (``python -m bench.system_child``) on a ``unix:`` bus.

    Same contract as ``_BenchThread`` (``start``, ``stop``, ``join``, ``is_alive``, ``error``) plus
    ``report()`` (its pacing carries the child's CPU time). A plain subprocess rather than
    multiprocessing's spawn: spawn re-runs the caller's ``__main__`` in the child, which breaks any
    script calling ``run_system`` without a ``__main__`` guard. The child's stdin is its lifeline:
    closed (by ``stop``, or by the parent dying) means stop; it prints ``ready`` once its bus is open
    and writes its report to a file when it ends, whatever the reason.
    """

    def __init__(self, arm: ArmModel, scenario: Scenario | None, bus_dir: Path, pose_port: int,
                 chunk_s: float = 0.25, trace_path: Path | None = None) -> None:
        # beside the sockets (the bus ignores other names), so removing the directory removes them too
        self._spec_path = bus_dir / "bench-spec.pkl"
        self._report_path = bus_dir / "bench-report.json"
        with open(self._spec_path, "wb") as fh:
            pickle.dump({"arm": arm, "scenario": scenario, "bus_dir": str(bus_dir), "pose_port": pose_port,
                         "report_path": str(self._report_path), "chunk_s": chunk_s,
                         "trace_path": None if trace_path is None else str(trace_path)}, fh)
        self._proc: subprocess.Popen[bytes] | None = None
        self.error: BaseException | None = None
        self._report: dict[str, Any] | None = None

    def start(self, timeout_s: float = WAIT_FOR_HOST_S) -> None:
        """Start the child and wait until its bus is open (its model set-up happens before that)."""
        self._proc = proc = subprocess.Popen(
            [sys.executable, "-m", "bench.system_child", str(self._spec_path)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
        line = proc.stdout.readline() if ready else b""
        if line.strip() != b"ready":
            self.stop()
            self.join(timeout=5.0)
            reason = self.error or (f"no 'ready' after {timeout_s:g} s" if not ready else "it exited")
            raise UmarmError(f"bench process did not start: {reason}")

    def is_alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def stop(self) -> None:
        if self._proc is not None and self._proc.stdin is not None and not self._proc.stdin.closed:
            with contextlib.suppress(OSError):
                self._proc.stdin.close()

    def join(self, timeout: float | None = None) -> None:
        """Wait for the child; once stopped and still alive after ``timeout``, terminate (then kill) it:
        it never outlives ``run_system``."""
        proc = self._proc
        if proc is None:
            return
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout)
        if proc.poll() is None and proc.stdin is not None and proc.stdin.closed:
            proc.terminate()
            try:
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.poll() is not None:
            if proc.stdout is not None:
                proc.stdout.close()
            self._collect(proc.returncode)

    def _collect(self, returncode: int) -> None:
        if self._report is not None or self.error is not None:
            return
        with contextlib.suppress(OSError):
            self._spec_path.unlink()
        try:
            out = json.loads(self._report_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            self.error = RuntimeError(f"exited with code {returncode} without a report")
            return
        finally:
            with contextlib.suppress(OSError):
                self._report_path.unlink()
        if out.get("error"):
            self.error = RuntimeError(out["error"])
        self._report = out.get("report")

    def report(self) -> dict[str, Any]:
        if self._report is None:
            raise UmarmError(f"bench process failed: {self.error}")
        return self._report


def bench_child_main(spec_path: str) -> int:
    """The child's body (``python -m bench.system_child SPEC``): build the bench, print ``ready``, wait
    for the host, run until stdin closes; always write the report file.

    SIGINT is ignored: Ctrl-C reaches the whole process group, and the host (parent) must stop first
    (its safe stop needs the nodes); stdin reaching EOF -- the parent closing it or dying -- stops us.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with open(spec_path, "rb") as fh:
        spec = pickle.load(fh)  # written by our own parent a moment ago
    halt = threading.Event()

    def lifeline() -> None:
        with contextlib.suppress(OSError, ValueError):
            sys.stdin.buffer.read()
        halt.set()

    threading.Thread(target=lifeline, name="umarm-bench-lifeline", daemon=True).start()
    t0 = time.thread_time()
    out: dict[str, Any] = {"host_seen": False, "error": None, "report": None}
    runner = bus = sender = trace = None
    try:
        emulated = EmulatedArm(spec["arm"], spec["scenario"])
        sender = MocapSender(spec["pose_port"])
        bus = open_bus(f"unix:{spec['bus_dir']}", emulated.bus.protocol.bitrate)
        if spec.get("trace_path"):
            from host.runlog.can_trace import CanTrace

            trace = CanTrace(Path(spec["trace_path"]))
        runner = BenchRunner(emulated, bus, sender, trace)
        runner.freeze_heap()  # before "ready": the parent starts the host after it
        print("ready", flush=True)
        # nothing else goes down the pipe: nobody reads it any more, and a full pipe would block us
        sys.stdout.flush()
        os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
        if isinstance(bus, UnixDatagramBus):
            bus.wait_for_peers(1, WAIT_FOR_HOST_S)
        out["host_seen"] = runner.wait_for_host(WAIT_FOR_HOST_S, stop=halt.is_set)
        if out["host_seen"]:
            runner.run_chunks(math.inf, spec["chunk_s"], stop=halt.is_set)
    except BaseException as exc:  # reported to the parent, which raises it as UmarmError
        out["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        out["cpu_s"] = time.thread_time() - t0
        if runner is not None:
            report = runner.report()
            report["pacing"] = dict(runner.pacing)
            report["pacing"]["thread_cpu_s"] = out["cpu_s"]
            out["report"] = report
        if bus is not None:
            with contextlib.suppress(Exception):
                bus.shutdown()
        if sender is not None:
            with contextlib.suppress(Exception):
                sender.close()
        if trace is not None:
            with contextlib.suppress(Exception):
                trace.close()
        tmp = spec["report_path"] + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(out, fh)
        os.replace(tmp, spec["report_path"])
    return 0 if out["error"] is None else 1


def run_system(
    arm: ArmModel | str | Path,
    task: Task | str | Path,
    out_dir: str | Path | None = None,
    rate_hz: float = CONTROL_RATE_HZ,
    scenario: Scenario | str | Path | None = None,
    progress: Progress | None = None,
    host_config: HostConfig | None = None,
    duration_s: float | None = None,
    install_signals: bool | None = None,
    linger_s: float = 0.0,
    clock: str = "virtual",
    seed: int | None = None,
    keep_transmissions: bool = False,
) -> SystemRun:
    """Run ``task`` with the real host against the emulated ``arm``; return when the host stops.

    ``out_dir`` None makes ``runs/system-<time>``. ``duration_s`` overrides the task length (as
    ``umarm host --duration``). ``progress(t_done, t_total)`` is called once per control cycle: keep it
    cheap. ``linger_s`` keeps the bench running that long after the host returned (what the nodes do on
    their own after a safe stop: watchdogs, venting). ``seed`` replaces the scenario's seed.
    ``keep_transmissions`` (virtual time): keep every frame the wire carried (``SystemRun.transmissions``)
    and write them as ``bench_trace.asc`` (real time: the bench process always writes its own). A bad
    arm, task, scenario or option raises ``UmarmError``
    before anything runs. In real time the child process is stopped and joined, and its bus directory
    removed, on every exit path.
    """
    check_rate_hz(rate_hz, "control rate {} Hz")  # before anything runs (build_host checks them again)
    check_duration_s(duration_s, "duration {} s")
    if clock not in CLOCKS:
        raise UmarmError(f"clock {clock!r}: expected one of {', '.join(CLOCKS)}")
    arm_model = arm if isinstance(arm, ArmModel) else load_arm(str(arm))
    node_config_for_arm(arm_model)  # the arm's pressure limits must suit the node firmware: fail early
    task_obj = task if isinstance(task, Task) else load_task(task)
    sc = load_scenario(scenario) if isinstance(scenario, str | Path) else scenario
    if seed is not None:
        sc = dataclasses.replace(sc or Scenario(name="no faults"), seed=int(seed))
    cfg = host_config or HostConfig()
    folder = RunFolder.create(out_dir, command="system")
    if install_signals is None:
        install_signals = threading.current_thread() is threading.main_thread()
    total = task_obj.duration_s if duration_s is None else duration_s

    def on_cycle(app: HostApp) -> None:
        if progress is not None:
            progress(app.run_cycles / app.rate_hz, total)

    def make_host(bus: Any, pose: PoseSource) -> HostApp:
        return build_host(arm_model, task_obj, cfg, bus, load_protocol(), pose, folder, rate_hz=rate_hz,
                          duration_s=duration_s, on_cycle=on_cycle, install_signals=install_signals,
                          cpu_clock=time.perf_counter_ns)

    run = (_run_virtual if clock == "virtual" else _run_realtime)(
        arm_model, sc, folder, make_host, linger_s, keep_transmissions)
    summary = json.loads(folder.summary.read_text(encoding="utf-8"))
    summary["system"] = {"clock": clock, **system_figures(summary, run.report), **run.system}
    write_summary(folder.summary, summary)
    rrd = folder.recording if folder.recording.exists() else None
    return SystemRun(run.exit_code, folder.root, summary, folder.can_trace(cfg.logging.trace_format), rrd,
                     folder.state_log, folder.root / "bench_report.json", clock,
                     run.system["wall_time_s"], run.transmissions)


@dataclass
class _Ran:
    exit_code: int
    report: dict[str, Any]  # the bench's
    system: dict[str, Any]  # figures for summary.json's system section
    transmissions: list[Any] | None = None


def _write_bench_report(folder: RunFolder, report: dict[str, Any]) -> None:
    path = folder.root / "bench_report.json"
    try:
        write_summary(path, report)
    except OSError as exc:
        print(f"umarm system: cannot write {path}: {exc}", file=sys.stderr)


def _run_virtual(arm: ArmModel, sc: Scenario | None, folder: RunFolder,
                 make_host: Callable[[Any, PoseSource], HostApp], linger_s: float,
                 keep_transmissions: bool) -> _Ran:
    """Host and bench on one virtual-time loop (``bench.cosim``)."""
    from bench.cosim import CoSim
    from bench.virtual_time import run_virtual

    emulated = EmulatedArm(arm, sc)
    emulated.bus.keep_transmissions = keep_transmissions
    world = CoSim(emulated, host_timing(sc), seed=emulated.scenario.seed)
    app = make_host(world.bus, world.pose)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        code = run_virtual(app.run_async(), world)
        world.stop_delivering()
        if linger_s > 0:
            world.run_for(linger_s)
    finally:  # every exit path (start-up failure, Ctrl-C) still leaves the bench's report
        wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
        report = emulated.report()
        report["cosim"] = world.report()
        report["pacing"] = {"sim_time_s": emulated.now, "wall_s": wall_s, "cpu_s": cpu_s,
                            "real_time_factor": emulated.now / wall_s if wall_s > 0 else None}
        _write_bench_report(folder, report)
        world.close()
    transmissions = emulated.bus.transmissions if keep_transmissions else None
    if transmissions is not None:
        _write_bus_trace(folder.root / "bench_trace.asc", transmissions)
    return _Ran(code, report, {"wall_time_s": wall_s, "sim_time_s": emulated.now,
                               "real_time_factor": report["pacing"]["real_time_factor"]}, transmissions)


def _write_bus_trace(path: Path, transmissions: list[Any]) -> None:
    """Every frame the wire carried, at its delivery instant (the bus's own view, as an analyser's)."""
    import can

    from host.runlog.can_trace import CanTrace

    trace = CanTrace(path)
    try:
        for tx in transmissions:
            m = tx.msg
            trace(can.Message(timestamp=tx.end, arbitration_id=m.arbitration_id, data=m.data, dlc=m.dlc,
                              is_extended_id=m.is_extended_id, is_error_frame=m.is_error_frame,
                              is_rx=tx.source != "host"))
    finally:
        trace.close()


def host_timing(sc: Scenario | None) -> Any:
    """The simulated host platform of a scenario: its [host] transmit delay and its host_stall faults."""
    from bench.cosim import HostRefusal, HostStall, HostTiming

    if sc is None:
        return HostTiming()
    stalls = tuple(HostStall(f.start_s, float(f.duration_s or 0.0))
                   for f in sc.faults if f.type == "host_stall")
    refusals = tuple(HostRefusal(f.start_s, float(f.duration_s or 0.0), bus_off=f.type == "host_bus_off",
                                 probability=float(f.params.get("probability", 1.0)),
                                 mode=str(f.params.get("mode", "raise")), index=f.index)
                     for f in sc.faults if f.type in ("host_tx_failure", "host_bus_off"))
    return HostTiming(sc.host_tx_delay_s, sc.host_tx_jitter_s, stalls, refusals)


def _run_realtime(arm: ArmModel, sc: Scenario | None, folder: RunFolder,
                  make_host: Callable[[Any, PoseSource], HostApp], linger_s: float,
                  keep_transmissions: bool) -> _Ran:
    """The host here on a real event loop, the bench in a child process on a ``unix:`` bus."""
    if keep_transmissions:
        raise UmarmError("keep_transmissions: only a virtual-time run sees the wire itself")
    host_faults = sorted({f.type for f in sc.faults if f.layer == HOST}) if sc is not None else []
    if host_faults:
        raise UmarmError(f"{sc.name}: {', '.join(host_faults)} act(s) on the simulated host: a virtual-time "
                         "fault (use --clock virtual; a real host stalls and meets its bus on its own)")
    proto = load_protocol()
    pose = PoseSource("udp://127.0.0.1:0")
    host_bus = None
    bus_dir = _bus_dir()
    bench: _BenchProcess | None = None
    report: dict[str, Any] = {}
    host_cpu_s = wall_s = 0.0
    try:
        host_bus = open_bus(f"unix:{bus_dir}", proto.bitrate)
        app = make_host(host_bus, pose)
        try:
            bench = _BenchProcess(arm, sc, bus_dir, pose.port, trace_path=folder.root / "bench_trace.asc")
            bench.start()
            assert isinstance(host_bus, UnixDatagramBus)
            if not host_bus.wait_for_peers(1, WAIT_FOR_HOST_S):
                raise UmarmError(f"bench process: no peer on unix:{bus_dir} after {WAIT_FOR_HOST_S:g} s")
            host_cpu0, wall0 = time.thread_time(), time.monotonic()
            code = app.run()
            host_cpu_s, wall_s = time.thread_time() - host_cpu0, time.monotonic() - wall0
            if linger_s > 0 and bench.is_alive():
                bench.join(timeout=linger_s)  # the bench runs on meanwhile
        finally:  # every exit path (start-up failure, Ctrl-C) still leaves the bench's report
            if bench is not None:
                bench.stop()
                bench.join(timeout=10.0)
                with contextlib.suppress(UmarmError):  # no report: raised below, after the cleanup
                    report = bench.report()
            if report:
                _write_bench_report(folder, report)
    finally:
        if host_bus is not None:
            host_bus.shutdown()
        pose.close()
        shutil.rmtree(bus_dir, ignore_errors=True)
    if bench is not None and bench.error is not None:
        err = bench.error
        raise UmarmError(f"bench process failed: {type(err).__name__}: {err}") from err
    return _Ran(code, report, {"wall_time_s": wall_s, "host_thread_cpu_s": host_cpu_s, "processes": 2})


def realtime_problem(timing: dict[str, Any], pacing: dict[str, Any], rate_hz: float,
                     lost_after_cycles: int = 3) -> str | None:
    """Why a real-time run did not hold real time at ``rate_hz`` (None: it did). The budget is what the
    supervision in force tolerates: ``lost_after_cycles`` - 2 cycles (one for the reply that was due, one
    of margin), 6.7 ms for the deployed 3 cycles at 150 Hz. A host that woke later than that, or a bench
    that fell further behind the wall clock, lets the liveness rule blame a healthy node; a test of a
    real-time run then skips with this reason instead of judging what the machine decided. ``timing``:
    the host summary's, ``pacing``: the bench report's."""
    budget_ms = max(lost_after_cycles - 2, 1) * 1e3 / rate_hz
    problems = []
    if timing.get("lateness_us_max", 0.0) / 1e3 > budget_ms:
        problems.append(f"host woke up to {timing['lateness_us_max'] / 1e3:.1f} ms late (p99 "
                        f"{timing.get('lateness_us_p99', 0.0) / 1e3:.2f} ms, "
                        f"{timing.get('skipped_cycles', 0)} cycles skipped)")
    if pacing.get("max_lag_ms", 0.0) > budget_ms:
        problems.append(f"bench fell {pacing['max_lag_ms']:.1f} ms behind the wall clock")
    sim, busy = pacing.get("sim_time_s", 0.0), pacing.get("busy_s", 0.0)
    if sim > 0 and busy > sim:  # slower than real time for the whole run: the lag only grows
        problems.append(f"bench needed {busy / sim:.2f} s of stepping per simulated second")
    if not problems:
        return None
    return (f"real time not held at {rate_hz:g} Hz on this machine ({'; '.join(problems)}; budget "
            f"{budget_ms:.1f} ms for a node lost after {lost_after_cycles} silent cycles)")


def _bus_dir() -> Path:
    """A private directory for the run's ``unix:`` bus; under /tmp when $TMPDIR is too long for the
    socket paths (AF_UNIX allows 107 bytes)."""
    base = tempfile.gettempdir()
    if len(os.fsencode(base)) > 60 and os.path.isdir("/tmp"):
        base = "/tmp"
    return Path(tempfile.mkdtemp(prefix="umarm-bus-", dir=base))


def system_figures(summary: dict[str, Any], bench_report: dict[str, Any]) -> dict[str, Any]:
    """The host's achieved loop rate (its own figure), the measured bus load and the bench's pacing."""
    wire = bench_report["wire"]
    return {
        "loop_rate_hz": summary["timing"]["loop_rate_hz"],
        "control_cycles": summary["metrics"]["control_cycles"],
        "bus_load": wire["load"],
        "bus_stuffing": wire["stuffing"],
        "bench_pacing": bench_report.get("pacing", {}),
        "bench_sim_time_s": bench_report["sim_time_s"],
    }


@contextlib.contextmanager
def raised_priority(nice: int = -10) -> Iterator[int | None]:
    """Run the block at nice value ``nice`` (as docs/deploy.md's service runs the host), then restore.

    Yields the nice value in force, or None where the OS does not permit raising it (an unprivileged
    user: the run goes on unchanged). Why: in one process the host's deadlines and the bench's real
    time both depend on getting a core at once when they wake; other work on a 2-core machine
    otherwise delays them by tens of ms.
    """
    old = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
        now: int | None = os.getpriority(os.PRIO_PROCESS, 0)
    except OSError:
        now = None
    try:
        yield now
    finally:
        if now is not None:
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, 0, old)
