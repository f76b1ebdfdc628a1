"""The nodes' 1 kHz layer, vectorised over all nodes: sensor sampling, regulator, valve spool and the
hardware fault monitors, each node on its own drifting clock.

Why vectorised: 24 Python objects each running a 1 kHz loop cannot run a plant lock-step at several
times real time on two cores. Here one numpy pass serves every node whose tick falls inside the plant
step (a mask), and each node keeps its own state in its own array entry. The chamber pressure is held
over one plant step; the valve flow returned is the exact time average of the piecewise-constant
spool positions over the step, so ticks landing anywhere inside the step are weighted correctly.

Event-rate firmware logic (frames, state machine, watchdog) lives in ``firmware``; it reads and
writes the target and mode arrays of ``RegulatorBank`` here. Pure maths, no I/O.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

from host.model.jit import compiled
from node_emulator.clock import NodeClocks
from node_emulator.config import NodeConfig
from node_emulator.fault_bits import OVERPRESSURE, SENSOR_FAULT, SUPPLY_LOW, VALVE_FAULT
from node_emulator.orifice import Orifices, conductance_si, mass_flow
from node_emulator.regulator import CLOSED, FlowSchedule, RegulatorBank
from node_emulator.sensor import SensorBank
from node_emulator.valve import ValveBank

SCHEDULE_STEP_KPA = 2.0  # pressure grid of the flow-linearisation tables
LEAK_CRITICAL_RATIO = 0.5  # b of a leak path (a crack or a loose fitting: a short, sharp-edged passage)


def _kernel() -> ModuleType | None:
    """The compiled tick loop; None where numba is missing or ``UMARM_NO_JIT=1`` (the numpy passes run)."""
    return compiled("node_emulator.hardware_kernel")


class NodeHardware:
    """Sensor, regulator and valve of N nodes plus the monitors that detect hardware faults."""

    def __init__(self, cfg: NodeConfig) -> None:
        n = cfg.nodes.count
        self.n = n
        self.cfg = cfg
        variants = [cfg.variant_of(nn) for nn in range(1, n + 1)]

        def col(name: str) -> np.ndarray:
            return np.array([getattr(v, name) for v in variants], dtype=float)

        self.clocks = NodeClocks(cfg.clock, n)
        h = self.clocks.tick_s
        self.p_atm_pa = cfg.supply.atmosphere_kpa_abs * 1e3
        self.temperature_k = cfg.supply.temperature_k
        self.supply_gauge_pa = np.full(n, cfg.supply.pressure_kpa * 1e3)  # bench may lower it per node
        # Bench-injected leaks (a cracked tube or fitting): an orifice from the chamber to atmosphere per
        # node, sonic conductance in dm^3/(s bar) (0 = tight), ISO 6358 like the valve's own orifices.
        self.leak_c_l_s_bar = np.zeros(n)
        self._leak: Orifices | None = None
        self.sensor = SensorBank(cfg.sensor, n)
        self.valve = ValveBank(col("fill_conductance_l_s_bar"), col("exhaust_conductance_l_s_bar"),
                               col("critical_ratio"), col("valve_time_constant_s"), h, self.temperature_k)
        self.regulator = RegulatorBank(col("kp_per_kpa"), col("ki_per_kpa_s"), col("kd_s_per_kpa"),
                                       col("derivative_filter_s"), col("integral_limit"), h,
                                       self._flow_schedule(col("max_gain_boost")))
        lim, flt = cfg.limits, cfg.faults
        self._over_kpa = lim.overpressure_kpa
        self._supply_err = flt.supply_low_error_kpa
        self._valve_mismatch = flt.valve_mismatch
        # Monitors: rows overpressure, sensor, supply, valve; how long each condition has held (s).
        self._held = np.zeros((4, n))
        self._any_held = False
        self._hold_needed = np.array([lim.overpressure_after_s, flt.sensor_fault_after_s,
                                      flt.supply_low_after_s, flt.valve_fault_after_s])[:, None]
        self._bits = np.array([OVERPRESSURE, SENSOR_FAULT, SUPPLY_LOW, VALVE_FAULT], dtype=np.uint8)[:, None]
        self._hold_needed_1d = np.ascontiguousarray(self._hold_needed[:, 0])
        self._bits_1d = np.ascontiguousarray(self._bits[:, 0]).astype(np.int64)
        self.detected = np.zeros(n, dtype=np.uint8)  # hardware fault bits currently detected
        self.reported = np.zeros(n, dtype=np.uint8)  # the bits last handed to the node's firmware
        self._snapshot: tuple[list[float], list[float]] | None = None

    def _flow_schedule(self, max_boost: np.ndarray) -> FlowSchedule:
        """The firmware's flow-linearisation tables from the nominal valve data and supply pressure."""
        grid = np.arange(0.0, self.cfg.limits.overpressure_kpa + SCHEDULE_STEP_KPA, SCHEDULE_STEP_KPA)
        p_abs = grid[None, :] * 1e3 + self.p_atm_pa
        supply_abs = self.cfg.supply.pressure_kpa * 1e3 + self.p_atm_pa
        v, T = self.valve, self.temperature_k
        fill = mass_flow(v.fill_c[:, None], v.b[:, None], supply_abs, p_abs, T)
        exhaust = mass_flow(v.exhaust_c[:, None], v.b[:, None], p_abs, self.p_atm_pa, T)
        # Reference: each node's choked fill flow (its flow capacity at low chamber pressure).
        ref = fill[:, :1]
        boost = max_boost[:, None]
        fill_gain = np.minimum(ref / np.maximum(fill, ref / boost), boost)
        exhaust_gain = np.minimum(ref / np.maximum(exhaust, ref / boost), boost)
        return FlowSchedule(grid, fill_gain, exhaust_gain)

    def advance(self, t: float, dt: float, chamber_gauge_pa: np.ndarray) -> np.ndarray:
        """Run every tick in (t, t + dt] and return the valves' mean mass flow into the chambers (kg/s).

        ``chamber_gauge_pa`` is held over the step (the plant integrates with the returned flow).
        """
        p_gauge = np.asarray(chamber_gauge_pa, dtype=float)
        if dt <= 0.0:
            return np.zeros(self.n)
        kernel = _kernel()
        if kernel is not None:
            mdot = self._advance_compiled(kernel, t, dt, p_gauge)
        else:
            self.regulator.refresh_schedule(self.sensor.measured_kpa)
            fill_open, exhaust_open = self._ticks_numpy(t, t + dt, p_gauge * self.sensor.kpa_per_pa)
            # Flow is linear in each side's opening at the held pressure.
            fill, exhaust = self.valve.unit_flows(p_gauge + self.p_atm_pa,
                                                  self.supply_gauge_pa + self.p_atm_pa, self.p_atm_pa)
            self._monitor(dt)
            mdot = (fill * fill_open - exhaust * exhaust_open) / dt
        if self._leak is not None:  # the leak drains the chamber whatever the valve does
            mdot -= self._leak.mass_flow(p_gauge + self.p_atm_pa, np.full(self.n, self.p_atm_pa))
        return mdot

    def set_leak(self, i: int, conductance_l_s_bar: float) -> None:
        """Bench fault injection: node index ``i``'s chamber leaks through this conductance (0 = tight)."""
        self.leak_c_l_s_bar[i] = float(conductance_l_s_bar)
        if not self.leak_c_l_s_bar.any():
            self._leak = None
            return
        self._leak = Orifices(conductance_si(self.leak_c_l_s_bar), np.full(self.n, LEAK_CRITICAL_RATIO),
                              self.temperature_k)

    def _advance_compiled(self, kernel: ModuleType, t: float, dt: float, p_gauge: np.ndarray) -> np.ndarray:
        """``advance`` through the compiled loops (hardware_kernel.py): the same steps, state in place."""
        reg, v, s = self.regulator, self.valve, self.sensor
        sch = reg.schedule
        if sch is not None:
            kernel.schedule_gains(s.measured_kpa, float(sch.grid[0]), sch.inv_step, sch.g, sch.table, sch.row,
                                  reg.gain_fill, reg.gain_exhaust)
        fill_open, exhaust_open = self._ticks_compiled(kernel, t, t + dt, p_gauge * self.sensor.kpa_per_pa)
        o = v.orifices
        mdot = np.empty(self.n)
        kernel.flows_and_monitor(dt, p_gauge, self.supply_gauge_pa, self.p_atm_pa, o.k, o.b, o.inv_1mb,
                                 o.laminar_slope, fill_open, exhaust_open, s.measured_kpa, s.code, s.low_code,
                                 s.high_code, reg.command, reg.target_kpa, v.position, v.expected,
                                 self._over_kpa, self._supply_err, self._valve_mismatch, self._held,
                                 self._hold_needed_1d, self._bits_1d, self.detected, mdot)
        return mdot

    def _ticks_compiled(self, kernel: ModuleType, t: float, t_end: float,
                        true_kpa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ticks of (t, t_end] through the compiled loop (hardware_kernel.py), state updated in place."""
        s, reg, v, clocks = self.sensor, self.regulator, self.valve, self.clocks
        if v.position is v.expected:  # the numpy pass may leave them one array; the loop writes both
            v.position = v.position.copy()
        max_ticks = int((t_end - t) / float(clocks.period_global.min())) + 2
        noise, row0 = s.noise_rows(max_ticks)
        fill_open = np.empty(self.n)
        exhaust_open = np.empty(self.n)
        passes = kernel.run_ticks(
            t, t_end, true_kpa, clocks.next_tick, clocks.period_global,
            s.offset_kpa, s.extra_offset_kpa, noise, row0, s.scale, s.zero, s.forced, s.forced_code,
            s.full_code, s.kpa_per_code, s.code, s.measured_kpa,
            reg.target_kpa, reg.kp, reg.integral, reg.ki_h, reg.use_kd, reg.beta, reg.rate, reg.rate_gain,
            reg.last_meas, reg.kd, reg.gain_fill, reg.gain_exhaust, reg.i_limit, reg.regulating,
            reg.fixed_command, reg.command, v.expected, v.alpha, v.stuck, v.position, fill_open, exhaust_open)
        if passes:
            s.used_rows(passes)
            self._snapshot = None
        return fill_open, exhaust_open

    def _ticks_numpy(self, t: float, t_end: float, true_kpa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ticks of (t, t_end] as numpy passes over the nodes due (the compiled loop's reference)."""
        clocks = self.clocks
        # Time integrals of the fill-side (x > 0) and exhaust-side (x < 0) opening over the step,
        # split at the ticks inside it (the spool position is constant between ticks).
        fill_open = np.zeros(self.n)
        exhaust_open = np.zeros(self.n)
        seg_start = t
        while True:
            nxt = clocks.next_tick
            due = nxt <= t_end
            n_due = np.count_nonzero(due)
            if n_due == 0:
                break
            all_due = n_due == self.n
            mask = None if all_due else due
            x = self.valve.position
            w = nxt - seg_start if all_due else np.where(due, nxt - seg_start, 0.0)
            fill_open += w * np.maximum(x, 0.0)
            exhaust_open -= w * np.minimum(x, 0.0)
            seg_start = nxt if all_due else np.where(due, nxt, seg_start)
            self._tick(mask, true_kpa)
            clocks.next_tick = nxt + clocks.period_global if all_due else np.where(
                due, nxt + clocks.period_global, nxt)
        x = self.valve.position
        w = t_end - seg_start
        fill_open += w * np.maximum(x, 0.0)
        exhaust_open -= w * np.minimum(x, 0.0)
        return fill_open, exhaust_open

    def snapshot(self) -> tuple[list[float], list[float]]:
        """Measured pressures (kPa) and valve commands as Python lists, computed once per tick state.

        Why: on every SYNC all 24 nodes read their own entry; converting the arrays once instead of
        24 times keeps the status path cheap.
        """
        if self._snapshot is None:
            self._snapshot = (self.sensor.measured_kpa.tolist(), self.regulator.command.tolist())
        return self._snapshot

    def _tick(self, mask: np.ndarray | None, true_kpa: np.ndarray) -> None:
        self._snapshot = None
        self.sensor.sample(mask, true_kpa)
        self.regulator.tick(mask, self.sensor.measured_kpa)
        self.valve.tick(mask, self.regulator.command)

    def _monitor(self, dt: float) -> None:
        """Hardware fault monitors, once per plant step on the latest tick's values: a condition must
        hold for its configured time before its fault bit is detected."""
        meas = self.sensor.measured_kpa
        reg = self.regulator
        cond = np.empty((4, self.n), dtype=bool)
        cond[0] = meas > self._over_kpa
        cond[1] = self.sensor.out_of_range
        cond[2] = (reg.command >= 0.999) & (reg.target_kpa - meas > self._supply_err)
        cond[3] = np.abs(self.valve.position - self.valve.expected) > self._valve_mismatch
        if not cond.any():  # the healthy case: nothing held, nothing detected
            if self._any_held:
                self._held[:] = 0.0
                self.detected = np.zeros(self.n, dtype=np.uint8)
                self._any_held = False
            return
        self._held = np.where(cond, self._held + dt, 0.0)
        self._any_held = True
        self.detected = np.bitwise_or.reduce((self._held >= self._hold_needed - 1e-12) * self._bits, axis=0)

    def reset_node(self, i: int) -> None:
        """Firmware reset of one node: regulator and monitor state cleared; hardware (spool, sensor
        offset, injected faults) is physical and stays."""
        reg = self.regulator
        reg.set_mode(i, CLOSED)
        reg.integral[i] = reg.rate[i] = 0.0
        reg.target_kpa[i] = 0.0
        self._held[:, i] = 0.0
        self.detected[i] = 0
        self.reported[i] = 0


_WARM = False


def warm_up() -> bool:
    """Compile (or load from numba's cache) the tick loop once per process; whether it is compiled.

    Why ahead of use: loading numba and the machine code takes 0.5-1 s (a fresh checkout compiles for a
    few seconds), which must not land inside a run -- a bench already announced as running would spend
    its first second there, deaf to Ctrl-C. NodeBank calls this when it is built; the root conftest.py
    at the start of every pytest session, as it warms the host's kernels.
    """
    global _WARM
    if not _WARM:
        _WARM = True
        from node_emulator.config import load_config

        cfg = load_config()
        NodeHardware(cfg).advance(0.0, 0.002, np.zeros(cfg.nodes.count))
    return _kernel() is not None
