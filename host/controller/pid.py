"""Vectorised PID over the 12 antagonistic pairs (one array op per term, not a Python loop per pair).

Design choices, each for the pneumatic arm:
- derivative on the measurement, low-pass filtered: mocap angles are noisy and a setpoint step on the
  error derivative would kick a pressure spike into every muscle at each trajectory waypoint;
- integral clamped and frozen while the output saturates (conditional integration): the pressure bounds
  are hit routinely during compliance switches and a wound-up integrator would overshoot afterwards.
The step runs compiled where numba is available (host.controller.kernels.pid_step, same arithmetic;
``_step_numpy`` is the reference and the fallback).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.controller import compiled


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float
    kd: float
    out_limit: float  # |output| bound (same unit as the output)
    i_limit: float  # |integral contribution| bound
    d_cutoff_hz: float = 20.0


class VectorPid:
    """n independent PID channels sharing gains; state is plain arrays so it can be logged and reset."""

    def __init__(self, gains: PidGains, n: int) -> None:
        self.g = gains
        self.n = n
        self.integral = np.zeros(n)  # already multiplied by ki (output units), so i_limit is in output units
        self.d_state = np.zeros(n)
        self.prev_meas: np.ndarray | None = None

    def reset(self, integral: np.ndarray | None = None) -> None:
        self.integral = np.zeros(self.n) if integral is None else np.array(integral, float)
        self.d_state = np.zeros(self.n)
        self.prev_meas = None

    def step(
        self, error: np.ndarray, measurement: np.ndarray, dt: float, integrate: bool = True
    ) -> np.ndarray:
        """One update; ``integrate`` False holds the integral (start-up ramp: the plant is not yet
        following the controller, integrating then would only wind up)."""
        k = compiled.kernels()
        if k is not None and error.shape == measurement.shape == self.integral.shape == self.d_state.shape \
                and error.ndim == 1:
            g = self.g
            prev = self.prev_meas
            out, integral = k.pid_step(
                error, measurement, float(dt), bool(integrate), float(g.kp), float(g.ki), float(g.kd),
                float(g.out_limit), float(g.i_limit), float(g.d_cutoff_hz), self.integral, self.d_state,
                measurement if prev is None else prev, prev is not None,
            )
            if g.kd:
                self.prev_meas = measurement.copy()
            if integrate and g.ki:
                self.integral = integral
            return out
        return self._step_numpy(error, measurement, dt, integrate)

    def _step_numpy(
        self, error: np.ndarray, measurement: np.ndarray, dt: float, integrate: bool = True
    ) -> np.ndarray:
        """:meth:`step` in numpy: the reference for the compiled kernel and its fallback."""
        g = self.g
        lim = g.out_limit
        out = g.kp * error
        if g.kd:
            if self.prev_meas is not None:
                alpha = dt / (dt + 1.0 / (2.0 * np.pi * g.d_cutoff_hz))
                self.d_state += alpha * ((measurement - self.prev_meas) / dt - self.d_state)
            self.prev_meas = measurement.copy()
            out -= g.kd * self.d_state
        if integrate and g.ki:
            trial_i = np.minimum(np.maximum(self.integral + (g.ki * dt) * error, -g.i_limit), g.i_limit)
            unsat = out + trial_i
            # Conditional integration: keep the old integral where the new one pushes further into
            # saturation in the direction of the error.
            pushing = ((unsat > lim) & (error > 0)) | ((unsat < -lim) & (error < 0))
            self.integral = np.where(pushing, self.integral, trial_i)
        out += self.integral
        return np.minimum(np.maximum(out, -lim), lim)
