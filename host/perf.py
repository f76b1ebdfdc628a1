"""Timing of the per-cycle work, for ``umarm perf``: the controller step, the model, the CAN codec.

The controller runs the paper's figure-8 task closed on a cheap stand-in plant (pressures follow the
targets with a first-order lag, joints follow the reference with a lag) so every branch of the step
(IK, IC with barrier and null space, both PID loops, the bounds) executes as in a run; the plant
itself is not timed. Figures are wall-clock percentiles on this machine, printed, never asserted.

The host cycle (``host_cycle_*``) is the deployed read-to-send path end to end, as ``HostApp`` runs it:
24 NODE_STATUS frames through ``TxRx.on_message`` (echo filter, trace, E2E check, decode, supervisor),
``NodeSupervisor.end_cycle``, the measurement, ``Controller.step``, the 5 targets + SYNC encoded, sent
and traced. The bus is an in-memory stand-in and the trace an ASC file in a temporary folder; the
measured-state diagnostics after the send are timed on their own (``diagnose_us_median``).

Goals (issue 16): model evaluation <= 60 us median, controller step p99 <= 300 us, host cycle p99
<= 1 ms on a quiet machine.
"""

from __future__ import annotations

import platform
import time

import numpy as np

from dbc.names import CONTROL_RATE_HZ
from host.controller import compiled
from host.controller.config import ControllerConfig
from host.controller.core import Controller, Measurement
from host.controller.ic import ic_step
from host.controller.ik import ik_step
from host.controller.reference_model import evaluate_reference
from host.model.arm import ArmModel
from host.tasks.compliance import vec
from host.tasks.spec import load_task

MODEL_GOAL_US = 60.0
STEP_GOAL_P99_US = 300.0
CYCLE_GOAL_P99_US = 1000.0


def _pct(a: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(a), q))


def measure(
    arm: ArmModel, iterations: int = 3000, rate_hz: float = CONTROL_RATE_HZ, warmup: int = 100
) -> dict[str, object]:
    task = load_task("figure8")
    cfg = ControllerConfig()
    ctl = Controller(arm, task, cfg, rate_hz)
    q, p = arm.default_state()
    dt = 1.0 / rate_hz
    a_p = dt / 0.05
    a_q = dt / 0.1
    step_us: list[float] = []
    clock = time.perf_counter_ns
    for k in range(warmup + iterations):
        t0 = clock()
        out = ctl.step(Measurement(q, p), k * dt)
        t1 = clock()
        if k >= warmup:
            step_us.append((t1 - t0) / 1e3)
        p = p + a_p * (out.p_cmd - p)
        q = q + a_q * (out.q_d - q)

    # Components at a representative state.
    ref = ctl.ref
    C_d, w, _ = task.c_d(10.0)
    x_d = ref.tip + 0.001

    def timed(f, n: int = 500) -> float:
        samples = []
        for _ in range(n):
            t0 = clock()
            f()
            samples.append((clock() - t0) / 1e3)
        return float(np.median(samples))

    q_r, u_r = ref.q, ref.u
    p_full = np.clip(ref.p, arm.p_min, arm.p_max)
    comp = {
        "model_eval_us_median": timed(lambda: arm.evaluate(q_r, p_full)),
        "reference_eval_us_median": timed(lambda: evaluate_reference(arm, q_r, u_r)),
        "ik_step_us_median": timed(
            lambda: ik_step(ref, x_d, arm.q_min, arm.q_max, cfg.ik, ctl.q_neutral, np.ones(12))
        ),
        "ic_step_us_median": timed(lambda: ic_step(ref, vec(C_d), w, ctl.p_lo, ctl.p_hi, cfg.ic)),
        "measured_compliance_us_median": timed(lambda: arm.task_compliance(q_r, p_full)),
        "diagnose_us_median": timed(lambda: ctl.diagnose(out, Measurement(q, p))),
    }
    comp.update(_codec_timing(timed))
    comp["model_eval_goal_us"] = MODEL_GOAL_US
    comp["model_eval_meets_goal"] = comp["model_eval_us_median"] <= MODEL_GOAL_US
    cycle_us = _host_cycle_timing(arm, task, cfg, rate_hz, iterations, warmup)
    return {
        "controller_step_us_p50": _pct(step_us, 50),
        "controller_step_us_p99": _pct(step_us, 99),
        "controller_step_us_max": float(np.max(step_us)),
        "controller_step_goal_p99_us": STEP_GOAL_P99_US,
        "controller_step_meets_goal": _pct(step_us, 99) <= STEP_GOAL_P99_US,
        "host_cycle_us_p50": _pct(cycle_us, 50),
        "host_cycle_us_p99": _pct(cycle_us, 99),
        "host_cycle_us_max": float(np.max(cycle_us)),
        "host_cycle_goal_p99_us": CYCLE_GOAL_P99_US,
        "host_cycle_meets_goal": _pct(cycle_us, 99) <= CYCLE_GOAL_P99_US,
        "compiled_kernels": compiled.kernels() is not None,
        **comp,
        "iterations": iterations,
        "rate_hz": rate_hz,
        "arm": arm.morph.name,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "note": (
            "controller step = IK + IC + dual-loop PID for 12 axes incl. one fused model evaluation; host "
            "cycle = read-to-send (24 status frames decoded, supervision, step, 5 targets + SYNC encoded, "
            "sent, traced); the measured-state diagnostics (tip, C_x for logs) run after the send and are "
            "timed separately"
        ),
    }


def _codec_timing(timed) -> dict[str, float]:
    """Per-cycle CAN work: encoding 5 targets + SYNC, checking and decoding 24 status frames."""
    from dbc.names import SYNC, status_name
    from dbc.protocol import load_protocol

    proto = load_protocol()
    tx = proto.targets_sender()
    sync = proto.sender(SYNC)
    kpa = np.linspace(50.0, 350.0, 24)
    senders = [proto.sender(status_name(nn)) for nn in range(1, 25)]

    def encode() -> None:
        tx.encode(kpa)
        sync.encode({"cycle": 1, "host_time_us": 1})

    rx = proto.receiver()
    # Each round's 24 frames encoded ahead (their alive counters advance, as a node's do), so the timed
    # part is the check and decode alone: subtracting a separately timed encode gave 0 on a noisy machine.
    rounds = 200
    frames = iter([[s.encode({"pressure": 100.0, "valve_cmd": 0.0, "state": 2, "fault": 0}) for s in senders]
                   for _ in range(rounds)])

    def decode() -> None:
        for m in next(frames):
            rx.receive(m)

    return {
        "can_encode_cycle_us_median": timed(encode, 500),
        "can_decode_24_status_us_median": timed(decode, rounds),
    }


class _MemoryBus:
    """Stands in for the CAN bus of the timed host cycle: sending appends to a list, nothing arrives."""

    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg: object, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def fileno(self) -> int:
        raise NotImplementedError

    def recv(self, timeout: float | None = None) -> None:
        return None


def _host_cycle_timing(arm: ArmModel, task, cfg: ControllerConfig, rate_hz: float, iterations: int,
                       warmup: int) -> list[float]:
    """Read-to-send of whole host cycles (microseconds each), the nodes answering every SYNC."""
    import tempfile
    from pathlib import Path

    from dbc.names import status_name
    from dbc.protocol import load_protocol
    from host.can_io import TxRx
    from host.runlog.can_trace import CanTrace
    from host.supervision import NodeSupervisor, SupervisionConfig

    proto = load_protocol()
    senders = [proto.sender(status_name(nn)) for nn in range(1, 25)]
    ctl = Controller(arm, task, cfg, rate_hz)
    sup = NodeSupervisor(SupervisionConfig(), period_s=1.0 / rate_hz)
    bus = _MemoryBus()
    now = [0.0]
    q, p = arm.default_state()
    dt = 1.0 / rate_hz
    clock = time.perf_counter_ns
    out_us: list[float] = []
    with tempfile.TemporaryDirectory(prefix="umarm-perf-") as tmp:
        trace = CanTrace(Path(tmp) / "can_trace.asc")
        io = TxRx(bus, proto, sup, trace=trace, clock=lambda: now[0])
        try:
            for k in range(warmup + iterations):
                now[0] = k * dt
                kpa = (p / 1e3).tolist()
                frames = [s.encode({"pressure": kpa[i], "valve_cmd": 0.0, "state": 2, "fault": 0})
                          for i, s in enumerate(senders)]
                t0 = clock()
                for msg in frames:
                    io.on_message(msg)
                sup.end_cycle(now[0])
                meas = Measurement(q.copy(), sup.pressure_pa.copy())
                out = ctl.step(meas, now[0])
                io.send_cycle(out.p_cmd / 1e3, k, int(now[0] * 1e6))
                t1 = clock()
                ctl.diagnose(out, meas)
                bus.sent.clear()
                if k >= warmup:
                    out_us.append((t1 - t0) / 1e3)
                p = np.clip(p + (dt / 0.05) * (out.p_cmd - p), 0.0, 511e3)
                q = q + (dt / 0.1) * (out.q_d - q)
        finally:
            trace.close()
    return out_us
