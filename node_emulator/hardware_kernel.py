"""The nodes' 1 kHz ticks of one plant step compiled with numba: sensor, regulator and spool of every node.

Why compiled: the numpy pass of ``NodeHardware.advance`` runs ~40 numpy calls per tick pass on arrays of
24 entries, 1.5-3 us each whatever they compute, two or three passes per plant step and several steps per
host cycle (the wire splits steps at frame deliveries): about 1.9 ms of every 6.67 ms host cycle in a
virtual-time run was this layer (py-spy over the demo's figure-8). The arithmetic is a few hundred flops.

The loop is per node: nodes are independent within a step (the chamber pressure is held), so node i's
k-th tick of the step is the numpy pass's k-th pass, and it takes noise row ``row0 + k`` as the numpy pass
does. Same operations in the same order as sensor.py / regulator.py / valve.py, so the two agree to the
last bit except where a spool is freed (numpy moves it at the next pass of any node, this at its own
tick). tests/node/test_hardware_kernel.py holds the two to each other. Imported on first use only
(``import numba`` costs 0.4-0.8 s); ``UMARM_NO_JIT=1`` or no numba keeps the numpy pass.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from node_emulator.orifice import LAMINAR_RATIO, MIN_ABS_PA


@njit(cache=True, error_model="numpy")
def schedule_gains(measured, grid0, inv_step, g, table, row, gain_fill, gain_exhaust):  # pragma: no cover
    """regulator.FlowSchedule.gains in place: the nearest grid point of each node's reading."""
    for i in range(measured.shape[0]):
        j = int((measured[i] - grid0) * inv_step + 0.5)
        idx = row[i] + min(max(j, 0), g - 1)
        gain_fill[i] = table[idx + g]
        gain_exhaust[i] = table[idx]


@njit(cache=True, error_model="numpy")
def _orifice(k, b, inv_1mb, laminar_slope, p1, p2):  # pragma: no cover - compiled
    """orifice.Orifices.mass_flow for one orifice."""
    up = max(max(p1, p2), MIN_ABS_PA)
    r = min(p1, p2) / up
    if r > LAMINAR_RATIO:
        phi = laminar_slope * (1.0 - r)
    else:
        x = max(r - b, 0.0) * inv_1mb
        phi = np.sqrt(max(1.0 - x * x, 0.0))
    return k * up * phi * np.sign(p1 - p2)


@njit(cache=True, error_model="numpy")
def flows_and_monitor(dt, p_gauge, supply_gauge, p_atm, k, b, inv_1mb, laminar_slope,  # pragma: no cover
                      fill_open, exhaust_open, measured, code, low_code, high_code, command, target,
                      position, expected, over_kpa, supply_err, valve_mismatch, held, hold_needed, bits,
                      detected, mdot):
    """The valves' mean mass flow over the step (kg/s, into ``mdot``) and the hardware fault monitors
    (``NodeHardware._monitor``): a condition must hold for its time before its bit is detected."""
    n = p_gauge.shape[0]
    for i in range(n):
        chamber = p_gauge[i] + p_atm
        fill = _orifice(k[i], b[i], inv_1mb[i], laminar_slope[i], supply_gauge[i] + p_atm, chamber)
        exhaust = _orifice(k[n + i], b[n + i], inv_1mb[n + i], laminar_slope[n + i], chamber, p_atm)
        mdot[i] = (fill * fill_open[i] - exhaust * exhaust_open[i]) / dt
        meas = measured[i]
        flags = 0
        for row in range(4):
            if row == 0:
                cond = meas > over_kpa
            elif row == 1:
                cond = code[i] < low_code or code[i] > high_code
            elif row == 2:
                cond = command[i] >= 0.999 and target[i] - meas > supply_err
            else:
                cond = abs(position[i] - expected[i]) > valve_mismatch
            held[row, i] = held[row, i] + dt if cond else 0.0
            if held[row, i] >= hold_needed[row] - 1e-12:
                flags |= bits[row]
        detected[i] = flags


@njit(cache=True, error_model="numpy")
def run_ticks(t, t_end, true_kpa, next_tick, period,  # pragma: no cover - compiled
              offset_kpa, extra_kpa, noise, row0, scale, zero, forced, forced_code, full_code,
              kpa_per_code, code, measured,
              target, kp, integral, ki_h, use_kd, beta, rate, rate_gain, last_meas, kd, gain_fill,
              gain_exhaust, i_limit, regulating, fixed_command, command,
              expected, alpha, stuck, position, fill_open, exhaust_open):
    """Every tick in (t, t_end] of every node, in place; the number of tick passes (noise rows used)."""
    n = true_kpa.shape[0]
    passes = 0
    for i in range(n):
        seg = t
        k = 0
        fo = 0.0
        eo = 0.0
        nxt = next_tick[i]
        while nxt <= t_end:
            x = position[i]
            w = nxt - seg
            fo += w * max(x, 0.0)
            eo -= w * min(x, 0.0)
            seg = nxt
            # sensor: one ADC sample
            c = np.rint((true_kpa[i] + offset_kpa[i] + extra_kpa[i] + noise[row0 + k, i]) * scale + zero)
            if forced[i]:
                c = forced_code[i]
            c = min(max(c, 0.0), full_code)
            code[i] = c
            meas = (c - zero) * kpa_per_code
            measured[i] = meas
            # regulator: flow-linearised PID, conditional integration
            err = target[i] - meas
            raw = kp[i] * err + integral[i]
            r = 0.0
            if use_kd:
                r = beta[i] * rate[i] + rate_gain[i] * (meas - last_meas[i])
                raw = raw - kd[i] * r
            raw = raw * (gain_fill[i] if raw >= 0.0 else gain_exhaust[i])
            u = min(max(raw, -1.0), 1.0)
            if (u != raw) and (raw * err > 0.0):
                integ = integral[i]
            else:
                integ = min(max(integral[i] + ki_h[i] * err, -i_limit[i]), i_limit[i])
            if not regulating[i]:
                integ = 0.0
                u = fixed_command[i]
            integral[i] = integ
            command[i] = u
            if use_kd:
                rate[i] = r
            last_meas[i] = meas
            # spool: exact first-order step towards the command
            e = expected[i] + alpha[i] * (u - expected[i])
            expected[i] = e
            if not stuck[i]:
                position[i] = e
            nxt = nxt + period[i]
            k += 1
        next_tick[i] = nxt
        x = position[i]
        w = t_end - seg
        fill_open[i] = fo + w * max(x, 0.0)
        exhaust_open[i] = eo - w * min(x, 0.0)
        if k > passes:
            passes = k
    return passes
