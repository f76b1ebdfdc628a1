"""The deployable host program: start-up, the real-time loop, supervision verdicts and every exit path.

Phases:
 1. start-up: SYNC every cycle (nodes answer with status, so pressures are known), NMT START until every
    configured node reports OPERATIONAL, hold targets = measured pressures meanwhile (the node watchdog
    wants targets; holding what the chamber has moves nothing), wait for the first pose sample;
 2. run: per cycle poll CAN and pose, supervision verdict, controller step, 5 targets + SYNC, logs;
 3. stop (task done, SIGINT/SIGTERM, lost node under go-safe, lost pose, NaN/inf, internal error):
    safe targets, HOST_ESTOP when it is a fault, NMT ENTER_SAFE to all, flush every log, summary.json.

One asyncio program, one clock: the control cycle is a task on absolute deadlines (``host.scheduler``,
timers on ``loop.time()``); CAN frames (python-can ``Notifier`` on the loop) and pose datagrams (a
datagram endpoint) are handled by callbacks as they arrive; signals come through
``loop.add_signal_handler``; start-up, supervision timeouts, stop ramps and logging run on the same
loop. Every time the host reads is the loop's, so the same program runs in real time (``run``: a fresh
``asyncio`` loop) and, unchanged, in virtual time (``run_async`` on the bench's lock-step loop, whose
clock is the simulation's). CPU time is measured only when the caller hands in ``cpu_clock`` (it never
decides anything).

Exit codes: 0 task finished or stopped by a signal; 3 safe stop on a fault; 2 bad input or start-up
failure (raised as UmarmError before the loop, printed by the CLI).

This module is the loop and what wires it; the pieces it calls each have their own: phase 1
``host.startup``, the pairs out of the loop ``host.pair_isolation``, phase 3 ``host.safe_stop``, the
report ``host.run_summary``.
"""

from __future__ import annotations

import asyncio
import gc
import signal
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from dbc.names import EstopReason, NmtCommand, NodeState
from dbc.protocol import Protocol
from host.can_io import TxRx
from host.config import HostConfig
from host.controller.core import Controller, ControllerFaultError, Measurement, StepOutput
from host.metrics import RunMetrics
from host.model.arm import ArmModel
from host.pair_isolation import PairIsolation
from host.pose_source import PoseSource
from host.realtime import CycleProbe, ProcessMeasures, SlackCollector
from host.residuals import ResidualFault, ResidualMonitor
from host.run_summary import host_summary
from host.runlog.can_trace import CanTrace
from host.runlog.run_folder import RunFolder
from host.runlog.state_log import StateLog
from host.runlog.summary import write_summary
from host.safe_stop import safe_stop
from host.scheduler import TIMING_HI_NS, TIMING_LO_NS, Scheduler, Tick
from host.startup import start_up
from host.streaming import Quantiles
from host.supervision import NodeSupervisor, state_name
from host.tasks.spec import Task
from umarm_errors import UmarmError

EXIT_OK = 0
EXIT_SAFE_STOP = 3
RESIDUAL_SETTLE_S = 1.0  # the residual monitor pauses this long after a pair was out of the loop


@dataclass
class Stop:
    cause: str
    reason: EstopReason | None  # None: orderly stop (no e-stop broadcast)
    exit_code: int


@dataclass
class _Flags:
    signal_name: str | None = None
    events: list[str] = field(default_factory=list)


class HostApp:
    """Wires the parts together and runs the loop; ``run()`` returns the exit code."""

    def __init__(
        self,
        arm: ArmModel,
        task: Task,
        cfg: HostConfig,
        bus: can.BusABC,
        proto: Protocol,
        pose: PoseSource | None,
        rate_hz: float,
        run_folder: RunFolder | None,
        listen_only: bool = False,
        duration_s: float | None = None,
        on_cycle: Callable[[HostApp], None] | None = None,
        install_signals: bool = True,
        cpu_clock: Callable[[], int] | None = None,
        realtime: bool = False,
    ) -> None:
        self.arm, self.task, self.cfg = arm, task, cfg
        self.rate_hz = rate_hz
        self.cpu_clock = cpu_clock  # ns; measures the controller step (summary.json only), never decides
        self._loop: asyncio.AbstractEventLoop | None = None
        self.t_start = 0.0  # loop time at start: host time 0
        self.listen_only = listen_only
        self.duration_s = duration_s
        self.on_cycle = on_cycle
        self.install_signals = install_signals
        self.folder = run_folder
        self.sup = NodeSupervisor(cfg.supervision, period_s=1.0 / rate_hz,
                                  max_crc_errors=proto.e2e_max_crc_errors_per_node)
        self.trace = CanTrace(run_folder.can_trace(cfg.logging.trace_format)) if run_folder else None
        self.io = TxRx(bus, proto, self.sup, trace=self.trace, listen_only=listen_only, clock=self.now)
        self.pose = pose
        if pose is not None:
            pose.clock = self.now
        self.controller = None if listen_only else Controller(arm, task, cfg.controller, rate_hz)
        # model-based fault detection (host.residuals): the pose and the model check the measured pressures.
        # Always with gravity: the arm hangs in it whatever stiffness model the controller steps with (the
        # paper's mode leaves gravity out of its K_q).
        self.residuals = (ResidualMonitor(arm, cfg.residuals, 1.0 / rate_hz, gravity=True)
                          if cfg.residuals.enabled and not listen_only else None)
        self.isolation = PairIsolation(cfg.supervision, cfg.controller.ramp_s, self.log_event)
        self._residual_quiet_until = -np.inf  # host time until which the monitor judges no pair
        # host.realtime, real time only (``umarm host``): the [realtime] measures, applied by run(); the
        # per-cycle attribution of slow cycles; the collector run in each cycle's slack
        self.rt_measures = ProcessMeasures(cfg.realtime) if realtime else None
        self.probe = CycleProbe(cfg.realtime.worst_cycles) if realtime else None
        self.slack_gc = SlackCollector() if realtime and cfg.realtime.gc_collect_in_slack else None
        self.sched = Scheduler(rate_hz, spin_s=cfg.spin_s, probe=self.probe)
        self.metrics = RunMetrics(scored_from_s=task.scored_from_s)
        self._first_cycle_s = self._last_cycle_s = 0.0  # host time of the first and last control cycle
        self.state_log = StateLog(run_folder.state_log) if run_folder and not listen_only else None
        self.recording = None
        if run_folder and cfg.logging.rrd and not listen_only:
            from host.runlog.recording import Recording

            self.recording = Recording(run_folder.recording, cfg.logging.rrd_every)
        self._events_fh = run_folder.events_log.open("w") if run_folder else None
        self.flags = _Flags()
        self.phase = "startup"
        self.stop: Stop | None = None
        self.stop_at_s: float | None = None  # host time the stop was decided (the verdict's cycle)
        self.startup_s = 0.0
        self.p_cmd_pa = np.full(24, np.nan)
        self.run_cycles = 0
        self.step_ns = Quantiles(TIMING_LO_NS, TIMING_HI_NS)  # controller step alone (IK + IC + PID)
        self.tick_cycle = 0  # cycle number of the current tick (a stop's first frames use it)
        self._tx_fail_cycles = 0  # consecutive cycles in which the bus refused frames
        self.stop_frames_refused: list[str] = []  # stop frames (HOST_ESTOP, NMT ENTER_SAFE) the bus refused
        self.stop_unconfirmed: list[int] = []  # nodes not reporting SAFE/FAULT after the stop frames
        self.stop_sequence: dict[str, Any] | None = None  # the balanced stop, for the summary

    # -- clock -------------------------------------------------------------------------------------
    def now(self) -> float:
        """Host time in seconds since the run started, on the event loop's clock (the one clock)."""
        assert self._loop is not None, "the host's clock runs only inside run_async"
        return self._loop.time() - self.t_start

    async def tick(self) -> Tick:
        """The next deadline of the cycle grid, with every frame received by then handled."""
        tick = await self.sched.wait()
        self.io.catch_up()
        return tick

    # -- events ------------------------------------------------------------------------------------
    def log_event(self, text: str, echo: bool = True) -> None:
        line = f"{self.now():10.3f} s  {text}"
        self.flags.events.append(line)
        if self._events_fh is not None:
            self._events_fh.write(line + "\n")
            self._events_fh.flush()
        if echo:
            print(f"umarm host: {text}", file=sys.stderr)

    def drain_supervisor_events(self) -> None:
        for ev in self.sup.take_events():
            node = f"VALVE_{ev.node:02d}" if ev.node else "-"
            self.log_event(f"{ev.kind:9s} {node}: {ev.detail}", echo=ev.kind in ("lost", "emcy", "recovered"))

    def _signal(self, signum: int) -> None:
        self.flags.signal_name = signal.Signals(signum).name

    # -- main --------------------------------------------------------------------------------------
    def run(self) -> int:
        """Run on a fresh real-time event loop; returns the exit code. With ``realtime``, the [realtime]
        measures are applied first (before the first frame: the start-up collection may take 100 ms)
        and undone after, so an in-process caller gets its process back."""
        if self.rt_measures is not None:
            self.rt_measures.apply()
        try:
            return asyncio.run(self.run_async())
        finally:
            if self.rt_measures is not None:
                self.rt_measures.restore()
            if self.probe is not None:
                self.probe.close()

    async def run_async(self) -> int:
        """The host program on the running loop (real or virtual time); returns the exit code."""
        loop = self._loop = asyncio.get_running_loop()
        self.t_start = loop.time()
        old: dict[int, Any] = {}
        notifier = None
        try:
            if self.install_signals:
                for s in (signal.SIGINT, signal.SIGTERM):
                    old[s] = signal.getsignal(s)
                    loop.add_signal_handler(s, self._signal, s)
            notifier = self.io.attach(loop)
            if self.pose is not None:
                await self.pose.attach(loop)
            try:
                if self.listen_only:
                    self.stop = await self._listen()
                elif await start_up(self):
                    self.phase = "run"
                    self.stop = await self._run_loop()
                else:
                    self.stop = Stop(f"{self.flags.signal_name} received during start-up", None, EXIT_OK)
            except UmarmError as exc:
                if self.phase != "startup":
                    raise
                # bad task for this pose, nodes or pose missing: safe the bus, then report (exit 2)
                self.stop = Stop(f"start-up failed: {exc}", None, 2)
                self.stop_at_s = self.now()
                await safe_stop(self)
                raise
            except Exception as exc:  # internal error (or a bus failure mid-run): stop safely, log the cause
                self.stop = Stop(
                    f"internal error: {type(exc).__name__}: {exc}", EstopReason.HOST_FAULT, EXIT_SAFE_STOP
                )
                self.log_event("traceback:\n" + traceback.format_exc(), echo=False)
            if self.stop is not None:
                self.stop_at_s = self.now()
            if self.stop is not None and self.stop.exit_code != 2:
                await safe_stop(self)
            return self.stop.exit_code if self.stop else EXIT_OK
        finally:
            if notifier is not None:
                notifier.stop()
            if self.pose is not None:
                self.pose.detach()
            self._close()
            for s, h in old.items():
                loop.remove_signal_handler(s)
                signal.signal(s, h)

    # -- run ---------------------------------------------------------------------------------------
    def _measurement(self) -> Measurement:
        p = self.sup.pressure_pa.copy()
        stale = ~self.sup.usable()
        if stale.any():  # lost node under hold-others: use what was commanded as the best estimate
            fallback = np.where(np.isnan(self.p_cmd_pa), self.cfg.controller.safe_kpa * 1e3, self.p_cmd_pa)
            p[stale] = fallback[stale]
        q = self.pose.q if self.pose is not None else np.zeros(12)
        return Measurement(np.asarray(q, float), p)

    async def _run_loop(self) -> Stop:
        """The control cycles, with the collector moved into each cycle's slack when configured (the
        objects start-up made are frozen first: cheap, a list splice, no collection on the bus)."""
        if self.probe is not None:
            self.probe.reset()  # the worst-cycle table covers the control cycles, as ``timing`` does
        if self.rt_measures is not None and self.cfg.realtime.gc_freeze:
            gc.freeze()
        if self.slack_gc is not None:
            self.slack_gc.start()
        try:
            return await self._control_cycles()
        finally:
            if self.slack_gc is not None:
                self.slack_gc.stop()

    async def _control_cycles(self) -> Stop:
        assert self.controller is not None
        ctl, sup, io = self.controller, self.sup, self.io
        self.sched = Scheduler(self.rate_hz, spin_s=self.cfg.spin_s, probe=self.probe)
        self.sched.start()
        duration = self.task.duration_s if self.duration_s is None else self.duration_s
        cpu = self.cpu_clock
        while True:
            tick = await self.tick()
            self.tick_cycle = tick.cycle
            verdict = sup.end_cycle(self.now())
            self.drain_supervisor_events()
            if self.flags.signal_name:
                return Stop(f"{self.flags.signal_name} received", None, EXIT_OK)
            if verdict.safe_stop:
                return Stop(verdict.cause, verdict.reason, EXIT_SAFE_STOP)
            if self.cfg.supervision.policy == "hold-others":
                self._restart_returned_node()
            if self.pose is not None and self.pose.age_s() > self.cfg.pose_timeout_s:
                return Stop(
                    f"pose stream lost: no sample for {self.pose.age_s():.3f} s "
                    f"(timeout {self.cfg.pose_timeout_s:g} s)",
                    EstopReason.COMM_LOSS,
                    EXIT_SAFE_STOP,
                )
            if tick.t_s >= duration:
                return Stop(f"task {self.task.name!r} finished after {duration:g} s", None, EXIT_OK)
            meas = self._measurement()
            if self.residuals is not None:
                stop = self._check_residuals(meas)
                if stop is not None:
                    return stop
            t_step = cpu() if cpu is not None else 0
            try:
                out = ctl.step(meas, tick.t_s)
            except ControllerFaultError as exc:
                return Stop(f"controller fault: {exc}", EstopReason.HOST_FAULT, EXIT_SAFE_STOP)
            if cpu is not None:
                self.step_ns.add(cpu() - t_step)
            if self.cfg.supervision.policy == "hold-others" or self.isolation.suspect:
                out.p_cmd = self.isolation.apply(out.p_cmd, tick.t_s, self.p_cmd_pa, sup, ctl)
            io.send_cycle(out.p_cmd / 1e3, tick.cycle, self.host_us())
            compute_ns = self.sched.done()  # read-to-send: the time-critical part of the cycle
            refused = self._transmit_verdict(io.take_send_errors())
            if refused is not None:
                return refused
            ctl.diagnose(out, meas)
            self.p_cmd_pa = out.p_cmd
            self.run_cycles += 1
            self._last_cycle_s = self.now()
            if self.run_cycles == 1:
                self._first_cycle_s = self._last_cycle_s
            self._log_cycle(out, meas, tick.cycle, compute_ns / 1e3, tick.lateness_ns / 1e3)
            if self.on_cycle is not None:
                self.on_cycle(self)
            if self.slack_gc is not None:  # the cycle's work is done: collect if the slack allows
                self.slack_gc.after_cycle(self.sched.slack_s())

    def _transmit_verdict(self, refused: int) -> Stop | None:
        """Count the cycles in a row whose frames the bus refused; stop after ``tx_fail_after_cycles``.

        Why not at the first refusal: a full transmit queue drops a frame, which the nodes' E2E checks
        absorb like any lost frame; a bus that refuses several cycles in a row (bus-off, a cable) leaves
        the nodes without targets, so the run stops while their watchdogs still hold.
        """
        limit = self.cfg.supervision.tx_fail_after_cycles
        if not refused:
            if self._tx_fail_cycles:
                self.log_event(f"transmit  recovered after {self._tx_fail_cycles} cycle(s) of refused frames")
            self._tx_fail_cycles = 0
            return None
        self._tx_fail_cycles += 1
        if self._tx_fail_cycles == 1:
            self.log_event(f"transmit  the bus refused {refused} frame(s) ({self.io.last_send_error}); "
                           f"stopping if it lasts {limit} cycles")
        if self._tx_fail_cycles < limit:
            return None
        return Stop(f"transmit failed: the bus refused the host's frames in {self._tx_fail_cycles} cycles "
                    f"in a row (last {self.io.last_send_error})", EstopReason.HOST_FAULT, EXIT_SAFE_STOP)

    def _check_residuals(self, meas: Measurement) -> Stop | None:
        """The residual monitor's cycle, on the measured pose and the pressures as the nodes reported them
        (never the hold-others fallback: a stale node is not judged). A pair it finds faulty is logged
        and, by ``[residuals] policy``, stops the arm, leaves the loop (vented over ``stop_ramp_s``,
        like a lost node's pair under hold-others, and never rejoins: a sensor does not heal) or, under
        ``report``, stays in the loop with only the log line."""
        assert self.residuals is not None
        sup = self.sup
        usable = sup.usable() & sup.required & (sup.state == NodeState.OPERATIONAL)
        # The balance is a static one: while a pair is out of the loop (a lost node's under hold-others,
        # or one this monitor isolated) or rejoining, the arm swings and every pair's residual carries
        # inertial torques (a vented pair 3 gave 30 kPa on pair 1). The monitor pauses then, and for
        # RESIDUAL_SETTLE_S after, rather than blame a sound node.
        now = self.now()
        if (sup.lost & sup.required).any() or self.isolation.active:
            self._residual_quiet_until = now + RESIDUAL_SETTLE_S
        if now < self._residual_quiet_until:
            usable = np.zeros_like(usable)
        found = self.residuals.update(now, meas.q, sup.pressure_pa, self.p_cmd_pa, usable)
        for f in found:
            self._log_residual(f)
        if self.cfg.residuals.policy == "report":
            return None
        if found and self.cfg.residuals.policy == "stop":
            causes = "; ".join(f.cause for f in found)
            return Stop(f"residual fault: {causes}", EstopReason.SUPERVISION, EXIT_SAFE_STOP)
        for f in found:
            self.isolation.isolate_suspect(f.pair)
            lead, trail = f.nodes
            self.log_event(f"isolate   pair {f.pair}: VALVE_{lead:02d}/VALVE_{trail:02d} out of the loop, "
                           f"vented over {self.cfg.supervision.stop_ramp_s:g} s (residual policy isolate)")
        return None

    def _log_residual(self, f: ResidualFault) -> None:
        self.log_event(f"residual  pair {f.pair}: {f.cause}; decided {f.onset_cycles} cycles after the "
                       f"residual exceeded the allowance")

    def _restart_returned_node(self) -> None:
        """hold-others: a node heard again after a loss (SAFE by its own watchdog) or a reboot
        (PRE_OPERATIONAL) is STARTed back into the loop -- the recovery the policy allows once the fault
        clears. One node per NMT frame, within the DBC's NMT spacing (io.nmt skips when too soon)."""
        sup = self.sup
        back = sup.required & ~sup.lost & (
            (sup.state == NodeState.PRE_OPERATIONAL) | (sup.state == NodeState.SAFE)
        )
        for k in np.flatnonzero(back)[:1]:
            if self.io.nmt(NmtCommand.START, int(k) + 1):
                self.log_event(f"restart   VALVE_{k + 1:02d}: NMT START (policy hold-others)")

    def _log_cycle(
        self, out: StepOutput, meas: Measurement, cycle: int, compute_us: float, lateness_us: float
    ) -> None:
        err, ce = self.metrics.add(out, out.t)
        if self.state_log is not None:
            self.state_log.write(out, meas.q, meas.p, cycle, compute_us, lateness_us, err, ce)
        if self.recording is not None and cycle % self.recording.every == 0:
            ref_frames = self.controller.ref.link_frames if self.controller else None
            meas_frames, _ = self.arm.fk(np.clip(meas.q, self.arm.q_min, self.arm.q_max))
            self.recording.log(cycle, out, ref_frames, meas_frames, compute_us, lateness_us, meas.p)

    # -- listen-only -------------------------------------------------------------------------------
    async def _listen(self) -> Stop:
        self.sched.start()
        duration = self.duration_s
        report_every = max(1, int(self.rate_hz))
        while True:
            tick = await self.tick()
            self.sup.end_cycle(self.now(), running=False)
            self.drain_supervisor_events()
            self.sched.done()
            if tick.cycle % report_every == 0:
                states = [state_name(s) for s in self.sup.state]
                counts = {s: states.count(s) for s in sorted(set(states))}
                rej = {k: v for k, v in self.io.rejected_by_reason().items() if v}
                self.log_event(
                    f"listen: frames {self.io.frames_rx}, states {counts}, rejected {rej}", echo=True
                )
            if self.flags.signal_name:
                return Stop(f"{self.flags.signal_name} received", None, EXIT_OK)
            if duration is not None and tick.t_s >= duration:
                return Stop(f"listen-only for {duration:g} s", None, EXIT_OK)

    def _close(self) -> None:
        for closer in (self.state_log, self.recording, self.trace):
            if closer is not None:
                try:
                    closer.close()
                except Exception as exc:
                    self.log_event(f"closing {type(closer).__name__} failed: {exc}")
        if self.folder is not None:
            try:
                write_summary(self.folder.summary, self.summary())
            except OSError as exc:
                print(f"umarm host: cannot write summary.json: {exc}", file=sys.stderr)
        if self._events_fh is not None:
            self._events_fh.close()
            self._events_fh = None

    def host_us(self) -> int:
        return int(self.now() * 1e6)

    def loop_rate_hz(self) -> float | None:
        """Control cycles per second actually run, between the first and the last (None below two)."""
        span = self._last_cycle_s - self._first_cycle_s
        return round((self.run_cycles - 1) / span, 3) if self.run_cycles > 1 and span > 0 else None

    def summary(self) -> dict[str, Any]:
        """summary.json of this run (``host.run_summary``)."""
        return host_summary(self)
