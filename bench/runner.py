"""The emulated arm as one process: plant + 24 node emulators + mocap + wire model + faults, one bus.

``EmulatedArm`` is the lock-step core (no I/O): per physics step the node bank and the wire model
advance together (``BenchBus``; ``advance_to`` stops them at any instant inside a step), the MuJoCo
plant integrates with the valves' mass flow, and the mocap
emulator samples the true state, its frames passing the scenario's mocap faults. Frames for the host
and mocap frames are collected for whoever moves them -- a test in the same process, or ``BenchRunner``.

``BenchRunner`` adds the I/O: ONE python-can handle (frames from the host go into the wire model, frames
the wire delivers go out on the bus; DESIGN.md on why not 24 handles), the mocap UDP emitter on
loopback, an optional ASC trace of both directions, and real-time pacing (``plant.pacing``).

Host frames are taken off the bus at the start of each physics step (2 ms), but enter the wire model
at their arrival time: the bus's receive timestamp (wall clock) mapped onto simulation time. So a host
cycle that arrives while the bench is busy or lagging still reaches the nodes with its real spacing,
instead of as a burst of several cycles at once that would queue on the modelled bus. Timestamps
that cannot be mapped (before now, or more than a second ahead) count as arriving now.

python-can's ``udp_multicast`` delivers every process its own frames too (``receive_own_messages`` is
not supported there), so frames with a node's ID coming back from the bus are the bench's own echoes:
they are counted (``echoes_ignored``) and never fed into the wire model a second time.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from bench.bus_side import BenchBus
from bench.frames import NODES_TO_HOST
from bench.node_coupling import bank_for_arm, build_nodes_to_tolerance
from bench.scenario import Scenario
from host.model import ArmModel
from host.pose_format import MocapFrame
from node_emulator.config import load_config
from plant.arm_plant import ArmPlant
from plant.mocap_emulation import MocapConfig, MocapEmulator
from plant.mocap_udp import MocapSender
from plant.pacing import PacingReport, run_lockstep, run_realtime
from umarm_errors import UmarmError


class EmulatedArm:
    """Plant, nodes, wire and faults stepped together; frames in with ``from_host``, out with ``take_*``."""

    def __init__(self, arm: ArmModel | str | Path = "baseline", scenario: Scenario | None = None,
                 mocap: MocapConfig | None = None, with_mocap: bool = True) -> None:
        # With the scenario's [plant] the arm is built to tolerance: the plant's physics and the nodes'
        # valves and sensors differ from the model the host (and the node limits) are built from.
        self.plant = ArmPlant(arm, mismatch=None if scenario is None else scenario.plant)
        seed = scenario.seed if scenario is not None else 0
        # The nodes clamp to this arm's per-muscle limits (the default firmware config for the rest);
        # their clock drift and sensor noise, and the mocap noise, are drawn from the scenario's seed.
        self.bank = bank_for_arm(self.plant.arm, load_config().with_run_seed(seed))
        if self.plant.built is not None:
            build_nodes_to_tolerance(self.bank, self.plant.built)
        # Bitrate and stuffing mode come from the scenario.
        self.bus = BenchBus(self.bank, scenario)
        # The nodes' valves drive the chambers; the nodes move behind the wire, stepped here through
        # BenchBus.begin_step / advance_to / end_step so a run can stop inside a plant step.
        self.plant.use_valves()
        self.scenario = self.bus.faults.scenario
        self.mocap = MocapEmulator(mocap or MocapConfig(seed=seed)) if with_mocap else None
        self._mocap_out: list[MocapFrame] = []
        self.dt = self.plant.dt
        self._in_step = False
        # Highest true chamber pressure seen (gauge Pa), per muscle: the "never beyond limits" evidence;
        # and how many (plant step, muscle) samples were above the arm's per-muscle maximum.
        self.max_chamber_pa = self.plant.chamber_gauge_pa.copy()
        self.min_chamber_pa = self.plant.chamber_gauge_pa.copy()
        m = self.plant.arm.morph
        self.limits_pa: tuple[np.ndarray, np.ndarray] | None = (np.asarray(m.p_min_pa, float),
                                                                 np.asarray(m.p_max_pa, float))
        self.limit_violations = 0

    @property
    def time(self) -> float:
        """Simulation time of the last whole plant step."""
        return self.bank.time

    @property
    def now(self) -> float:
        """Simulation time the bus has reached (inside a plant step after ``advance_to``)."""
        return self.bus.wire.now

    def from_host(self, msg: can.Message, t: float | None = None) -> None:
        self.bus.from_host(msg, t)

    def step(self) -> None:
        """One whole plant step (nodes, wire, plant, mocap)."""
        if not self._in_step:
            self._begin_step()
        self._end_step()

    def advance_to(self, t: float) -> None:
        """Move the bus to ``t`` exactly and the plant by every whole step that ends by then: the
        lock-step runner stops here at every frame for the host and at every host timer."""
        while True:
            if not self._in_step:
                self._begin_step()
            if t < self.bus.step_end:
                self.bus.advance_to(t)
                return
            self._end_step()
            if t <= self.bank.time:
                return

    def next_event(self) -> float:
        """The next instant at which something can reach the host: a wire event or a plant step's end
        (mocap frames leave at step ends). The next step is begun here if none is under way: beginning it
        puts the frames it causes (a boot-up heartbeat, a fault's error frames) on the wire."""
        if not self._in_step:
            self._begin_step()
        end = self.bus.step_end
        nxt = self.bus.wire.next_event()
        return end if nxt is None else min(nxt, end)

    def _begin_step(self) -> None:
        self.bus.begin_step(self.dt, self.plant.chamber_gauge_pa)
        self._in_step = True

    def _end_step(self) -> None:
        p = self.plant
        p.step(self.bus.end_step())
        self._in_step = False
        np.maximum(self.max_chamber_pa, p.chamber_gauge_pa, out=self.max_chamber_pa)
        np.minimum(self.min_chamber_pa, p.chamber_gauge_pa, out=self.min_chamber_pa)
        if self.limits_pa is not None:  # above the maximum: a vented chamber the arm stretches while its
            # valve is closed drops a few kPa below atmosphere, which harms nothing (seen down to -5.7 kPa)
            self.limit_violations += int(np.count_nonzero(p.chamber_gauge_pa > self.limits_pa[1]))
        if self.mocap is not None:
            t = self.bank.time
            if self.mocap.sample_due(t):
                self.mocap.offer(t, p.data.qpos, p.tip_pose(), p.link_poses())
            due = self.mocap.due(t)
            if due or self.bus.faults.mocap.held:
                self._mocap_out += self.bus.faults.mocap.filter(t, due)

    def take_to_host(self) -> list[can.Message]:
        return self.bus.take_to_host()

    def take_mocap(self) -> list[MocapFrame]:
        out, self._mocap_out = self._mocap_out, []
        return out

    def report(self) -> dict[str, object]:
        """Wire load/latency, fault log, frame counts, node states and mocap counts (JSON-ready)."""
        out = self.bus.report()
        out["scenario"] = self.scenario.name
        out["sim_time_s"] = self.time
        out["node_states"] = {f"{n.nn:02d}": n.state.name for n in self.bank.nodes}
        out["max_chamber_kpa"] = [round(float(v) * 1e-3, 3) for v in self.max_chamber_pa]
        out["min_chamber_kpa"] = [round(float(v) * 1e-3, 3) for v in self.min_chamber_pa]
        out["true_limit_violations"] = self.limit_violations
        # what the emulated arm differs from the host's model by (None: exactly the model)
        out["plant_mismatch"] = None if self.plant.built is None else self.plant.built.summary()
        if self.mocap is not None:
            out["mocap"] = {"sampled": self.mocap.sampled, "dropped_by_emulator": self.mocap.dropped}
        return out


class BenchRunner:
    """``EmulatedArm`` on a python-can bus with the mocap emitter, paced to the wall clock."""

    def __init__(self, arm: EmulatedArm, bus: can.BusABC, mocap_sender: MocapSender | None = None,
                 trace: can.Listener | None = None) -> None:
        self.arm = arm
        self.bus = bus
        self.mocap_sender = mocap_sender
        self.trace = trace
        self.frames_from_bus = 0
        self.frames_to_bus = 0
        self.mocap_sent = 0
        self.echoes_ignored = 0
        # Error frames carry no sender ID: those the bench sent come back as echoes (udp_multicast) and
        # are recognised by count -- the host never sends one.
        self._error_echoes_due = 0
        self._epoch: float | None = None  # wall clock (time.time()) at simulation time 0, real-time only
        self._last_arrival = -math.inf  # simulation time of the previous frame from the host
        self.pacing: dict[str, float] = {}  # figures of the last run_chunks
        self._frames = arm.bus.frames
        # The trace's one clock: this process's monotonic clock in seconds since the runner was made,
        # stamped on arrival and on send (a received frame's own timestamp is the sender's clock).
        self._trace_t0 = time.monotonic()

    @staticmethod
    def freeze_heap() -> None:
        """For a process that is the bench and nothing else, once start-up is over and before the host
        is started: what start-up built (the MuJoCo model, numba dispatchers, the DBC and its codecs)
        lives for the whole run, and left to the collector each gen-2 pass walks all of it -- 28..107 ms
        a pass, measured with gc.callbacks in hil_tests/test_hil_realtime.py's bench, one of them inside
        the paced loop (the bench 80..94 ms behind, every node lost) once protocol umarm-2 had grown the
        DBC. Collected once, then frozen, as the host does after its start-up (host.realtime). Not for a
        bench inside another program: freezing is process-wide."""
        gc.collect()
        gc.freeze()

    def step(self) -> None:
        arm, bus, trace = self.arm, self.bus, self.trace
        while (msg := bus.recv(timeout=0.0)) is not None:
            self._take(msg)
        arm.step()
        for msg in arm.take_to_host():
            msg.is_rx = False
            try:
                bus.send(msg)
            except can.CanError as exc:
                raise UmarmError(f"bench bus: cannot send 0x{msg.arbitration_id:03X}: {exc}") from None
            self.frames_to_bus += 1
            self._error_echoes_due += msg.is_error_frame
            if trace is not None:
                trace(self._stamped(msg, is_rx=False))
        frames = arm.take_mocap()
        if frames and self.mocap_sender is not None:
            for frame in frames:
                self.mocap_sender.send(frame)
            self.mocap_sent += len(frames)

    def _take(self, msg: can.Message) -> bool:
        """Hand one frame from the bus to the arm; False for an echo of the bench's own frames."""
        if msg.is_error_frame and self._error_echoes_due > 0:
            self._error_echoes_due -= 1
            self.echoes_ignored += 1
            return False
        if not msg.is_error_frame and self._frames.info(msg.arbitration_id).direction == NODES_TO_HOST:
            self.echoes_ignored += 1
            return False
        self.frames_from_bus += 1
        if self.trace is not None:
            self.trace(self._stamped(msg, is_rx=True))
        # Never before the previous frame: the bus delivered them in this order, and each run re-anchors
        # the epoch, so after a lag a later frame could otherwise map to an earlier time and overtake one
        # of its own ID on the wire (a counter error the host never made).
        t = self._arrival(msg)
        t = max(self.arm.time if t is None else t, self._last_arrival)
        self._last_arrival = t
        self.arm.from_host(msg, t)
        return True

    def _stamped(self, msg: can.Message, is_rx: bool) -> can.Message:
        """A copy of ``msg`` for the trace, stamped now on the trace's clock."""
        return can.Message(timestamp=time.monotonic() - self._trace_t0, arbitration_id=msg.arbitration_id,
                           is_extended_id=msg.is_extended_id, is_error_frame=msg.is_error_frame,
                           data=msg.data, dlc=msg.dlc, is_rx=is_rx)

    def wait_for_host(self, timeout_s: float, stop: Callable[[], bool] | None = None) -> bool:
        """Block (no CPU, simulation time stopped) until the host's first frame arrives; True if it did.

        Why: a host process starting up (imports, model set-up) and a bench already pacing in real
        time compete for the same cores; nodes powered when the host appears see no such start-up lag.
        ``stop()`` returning True gives up early (a host in the same process that failed to start).
        """
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            if stop is not None and stop():
                return False
            msg = self.bus.recv(timeout=min(left, 0.1 if stop is not None else 0.5))
            if msg is not None and self._take(msg):
                return True
        return False

    def _arrival(self, msg: can.Message) -> float | None:
        """Simulation time at which ``msg`` reached the bus (None = now)."""
        if self._epoch is None or not msg.timestamp:
            return None
        t = msg.timestamp - self._epoch
        now = self.arm.time
        return t if now <= t <= now + 1.0 else None

    def run(self, seconds: float, realtime: bool = True) -> PacingReport:
        dt = self.arm.dt
        if realtime:
            # The pacer anchors simulation time to the wall clock at the start of each run; so do we.
            self._epoch = time.time() - self.arm.time
            t0 = time.perf_counter()

            def live(done_s: float) -> None:
                # the worst lag so far, kept current: a run interrupted mid-chunk (SIGINT) still reports it
                lag_ms = (time.perf_counter() - t0 - done_s) * 1e3
                if lag_ms > self.pacing.get("max_lag_ms", 0.0):
                    self.pacing["max_lag_ms"] = lag_ms

            return run_realtime(self.step, dt, seconds, chunk_s=dt, on_chunk=live)
        self._epoch = None
        return run_lockstep(self.step, dt, round(seconds / dt))

    def run_chunks(self, seconds: float = math.inf, chunk_s: float = 1.0,
                   stop: Callable[[], bool] | None = None) -> dict[str, float]:
        """Real-time run in chunks until ``seconds`` or ``stop()``; the pacing figures summed over chunks.

        Why chunks: a run can end cleanly between two chunks (Ctrl-C, or the host in the same process
        stopping) and still report; each chunk re-anchors to the wall clock, so ``max_lag_ms`` is the
        worst lag within a chunk.
        """
        # Kept on self and updated per chunk, so a run ended by an exception (Ctrl-C) still has its figures.
        self.pacing = pacing = {"sim_time_s": 0.0, "busy_s": 0.0, "max_lag_ms": 0.0, "late_steps": 0}
        remaining = seconds
        while remaining > 0 and not (stop is not None and stop()):
            chunk = min(remaining, chunk_s)
            rep = self.run(chunk, realtime=True)
            pacing["sim_time_s"] += rep.sim_time_s
            pacing["busy_s"] += rep.busy_time_s
            pacing["max_lag_ms"] = max(pacing["max_lag_ms"], rep.max_lag_s * 1e3)
            pacing["late_steps"] += rep.late_chunks
            remaining -= chunk
        return pacing

    def report(self) -> dict[str, object]:
        out = self.arm.report()
        out["bus"] = {"frames_from_bus": self.frames_from_bus, "frames_to_bus": self.frames_to_bus,
                      "mocap_sent": self.mocap_sent, "echoes_ignored": self.echoes_ignored}
        return out
