"""The nodes' local pressure regulator: flow-linearised PID on the measured pressure, conditional
anti-windup.

Why this form: the chamber is close to an integrator (valve flow -> dp/dt), so a proportional term
already settles without offset in a sealed volume; the integral term removes the offset a moving
muscle (dV/dt) or a leak would leave, and is frozen while the valve is saturated in the direction of
the error (conditional integration) so a large step does not wind it up and overshoot. The derivative
acts on the measurement (no kick on a target step) through a first-order filter, because the raw ADC
signal is noisy and quantised. Gains are per node (the high-flow variant has a 3x stronger valve and
so smaller gains). The command is flow-linearised (``FlowSchedule``).

Modes per node: CLOSED (valve shut: BOOT, PRE_OPERATIONAL), REGULATE (OPERATIONAL, SAFE with the safe
target), VENT (exhaust fully open: FAULT). Vectorised over the nodes; pure maths, no I/O.
"""

from __future__ import annotations

import numpy as np

CLOSED, REGULATE, VENT = 0, 1, 2
_FIXED_COMMAND = {CLOSED: 0.0, VENT: -1.0}


class FlowSchedule:
    """Flow linearisation: the valve command is scaled by reference flow / expected flow at the measured
    pressure, one lookup table per direction and node.

    Why: the fill flow from a 700 kPa supply is choked and strong while the exhaust of a lightly
    pressurised chamber is weak, so a fixed-gain loop is slow and overshoots venting, fast filling,
    and sensor noise rectifies into a pressure bias (the valve jitter fills more than it vents). With
    the firmware's tables (built from the node's nominal valve data at start-up, as a real node would
    store them) the loop gain is the same in both directions and at every pressure. ``max_boost``
    bounds the gain where the nominal flow tends to zero (near atmosphere or supply).
    """

    def __init__(self, grid_kpa: np.ndarray, fill_gain: np.ndarray, exhaust_gain: np.ndarray) -> None:
        self.grid = np.asarray(grid_kpa, dtype=float)  # shared uniform pressure grid, gauge kPa
        n, g = np.shape(fill_gain)
        # Flat table: node i, direction d (0 exhaust, 1 fill), grid point j at i*2g + d*g + j.
        self.table = np.stack((np.asarray(exhaust_gain, float), np.asarray(fill_gain, float)), axis=1).ravel()
        self.g = g
        self.inv_step = 1.0 / float(self.grid[1] - self.grid[0])
        self.row = np.arange(n) * 2 * g

    def gains(self, measured_kpa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(fill gain, exhaust gain) per node at the nearest grid point of the measured pressure."""
        j = ((measured_kpa - self.grid[0]) * self.inv_step + 0.5).astype(np.intp)
        idx = self.row + np.minimum(np.maximum(j, 0), self.g - 1)
        return self.table[idx + self.g], self.table[idx]


class RegulatorBank:
    def __init__(self, kp: np.ndarray, ki: np.ndarray, kd: np.ndarray, derivative_filter_s: np.ndarray,
                 integral_limit: np.ndarray, tick_s: float, schedule: FlowSchedule | None = None) -> None:
        self.kp = np.asarray(kp, dtype=float)
        self.ki_h = np.asarray(ki, dtype=float) * tick_s
        self.kd = np.asarray(kd, dtype=float)
        self.use_kd = bool(np.any(self.kd))
        n = self.kp.shape[0]
        self.beta = np.exp(-tick_s / np.asarray(derivative_filter_s, dtype=float))
        self.rate_gain = (1.0 - self.beta) / tick_s
        self.i_limit = np.asarray(integral_limit, dtype=float)
        self.schedule = schedule
        self.gain_fill = np.ones(n)
        self.gain_exhaust = np.ones(n)
        self.mode = np.full(n, CLOSED, dtype=np.int8)
        self.regulating = np.zeros(n, dtype=bool)  # mode == REGULATE, kept in step with ``mode``
        self.all_regulating = False
        self.fixed_command = np.zeros(n)  # the command of CLOSED (0) and VENT (-1) nodes
        self.target_kpa = np.zeros(n)
        self.integral = np.zeros(n)
        self.rate = np.zeros(n)  # filtered d(measurement)/dt, kPa/s
        self.last_meas = np.zeros(n)
        self.command = np.zeros(n)

    def set_mode(self, i: int, mode: int) -> None:
        """Change one node's mode; entering REGULATE starts from a clean integral (the valve was shut
        or fully venting before, so there is no command to be bumpless with)."""
        if mode != self.mode[i]:
            self.integral[i] = 0.0
            self.mode[i] = mode
            self.regulating[i] = mode == REGULATE
            self.fixed_command[i] = _FIXED_COMMAND.get(mode, 0.0)
            self.all_regulating = bool(self.regulating.all())

    def refresh_schedule(self, measured_kpa: np.ndarray) -> None:
        """Look up the flow-linearisation gains at the latest reading.

        Called once per plant step (<= 2 ms), not per tick: the gain varies over tens of kPa while a
        step moves the pressure by a few, and the lookup is the regulator's costliest part.
        """
        if self.schedule is not None:
            self.gain_fill, self.gain_exhaust = self.schedule.gains(measured_kpa)

    def tick(self, mask: np.ndarray | None, measured_kpa: np.ndarray) -> None:
        """One regulator tick on the nodes in ``mask`` (None = all nodes)."""
        err = self.target_kpa - measured_kpa
        raw = self.kp * err + self.integral
        if self.use_kd:
            rate = self.beta * self.rate + self.rate_gain * (measured_kpa - self.last_meas)
            raw = raw - self.kd * rate
        raw = raw * np.where(raw >= 0.0, self.gain_fill, self.gain_exhaust)
        u = np.minimum(np.maximum(raw, -1.0), 1.0)
        # Conditional integration: freeze the integral while the valve saturates in the error's direction.
        pushing = (u != raw) & (raw * err > 0.0)
        integrated = np.minimum(np.maximum(self.integral + self.ki_h * err, -self.i_limit), self.i_limit)
        integral = np.where(pushing, self.integral, integrated)
        if not self.all_regulating:
            integral = np.where(self.regulating, integral, 0.0)
            u = np.where(self.regulating, u, self.fixed_command)
        if mask is None:
            self.integral, self.command = integral, u
            if self.use_kd:
                self.rate = rate
            self.last_meas = measured_kpa
        else:
            self.integral = np.where(mask, integral, self.integral)
            self.command = np.where(mask, u, self.command)
            if self.use_kd:
                self.rate = np.where(mask, rate, self.rate)
            self.last_meas = np.where(mask, measured_kpa, self.last_meas)
