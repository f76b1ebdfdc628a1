"""Regulator step response into a fixed volume: the figures the acceptance criteria ask for.

Runs the vectorised node hardware (sensor, PID, valve, orifices, each node on its own clock) against
``FixedVolumeChamber`` with every node regulating, applies a target step and measures the true chamber
pressure: 10-90 % rise time, overshoot (fraction of the step) and steady-state error (mean of the
last ``settle_window_s``, so sensor noise averages out; the sensor's calibration offset remains in it,
as it would on the bench). Pure computation; the CLI (``umarm step-response``) prints the result.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from node_emulator.chamber import FixedVolumeChamber
from node_emulator.config import NodeConfig, load_config
from node_emulator.hardware import NodeHardware
from node_emulator.regulator import REGULATE
from node_emulator.volumes import standalone_volumes_ml

OVERSHOOT_GOAL = 0.05
SS_ERROR_GOAL_KPA = 1.0


@dataclass(frozen=True)
class StepMetrics:
    node: int
    variant: str
    from_kpa: float
    to_kpa: float
    volume_ml: float
    rise_time_s: float  # 10 % -> 90 % of the step, NaN if never reached
    overshoot: float  # max excursion beyond the final target, fraction of the step
    steady_state_error_kpa: float  # |mean(p over the settle window) - target|
    settle_time_2pct_s: float  # last time the response was outside +-2 % of the step

    @property
    def meets_goals(self) -> bool:
        return bool(self.overshoot <= OVERSHOOT_GOAL and self.steady_state_error_kpa <= SS_ERROR_GOAL_KPA
                    and np.isfinite(self.rise_time_s))

    def as_dict(self) -> dict[str, float | int | str | bool]:
        return {**asdict(self), "meets_goals": self.meets_goals}


def simulate_step(cfg: NodeConfig, from_kpa: float, to_kpa: float, volume_ml: np.ndarray | float,
                  duration_s: float = 1.5, dt: float = 5e-4, pre_s: float = 0.5,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Time (s, 0 at the step) and true gauge pressure (kPa, one column per node) of all nodes.

    The nodes first regulate to ``from_kpa`` for ``pre_s`` so the step starts from a settled state.
    """
    hw = NodeHardware(cfg)
    ch = FixedVolumeChamber(volume_ml, hw.n, cfg.supply.temperature_k, cfg.supply.atmosphere_kpa_abs,
                            from_kpa)
    for i in range(hw.n):
        hw.regulator.set_mode(i, REGULATE)
    hw.regulator.target_kpa[:] = from_kpa
    t = -pre_s
    steps_pre = round(pre_s / dt)
    for _ in range(steps_pre):
        ch.step(dt, hw.advance(t, dt, ch.gauge_pa))
        t += dt
    hw.regulator.target_kpa[:] = to_kpa
    n_steps = round(duration_s / dt)
    times = np.empty(n_steps + 1)
    trace = np.empty((n_steps + 1, hw.n))
    times[0], trace[0] = 0.0, ch.gauge_kpa
    for k in range(1, n_steps + 1):
        ch.step(dt, hw.advance(t, dt, ch.gauge_pa))
        t += dt
        times[k], trace[k] = k * dt, ch.gauge_kpa
    return times, trace


def step_metrics(times: np.ndarray, p: np.ndarray, from_kpa: float, to_kpa: float,
                 settle_window_s: float = 0.3) -> tuple[float, float, float, float]:
    """(rise 10-90 %, overshoot fraction, steady-state error kPa, 2 % settling time) of one trace."""
    span = to_kpa - from_kpa
    frac = (p - from_kpa) / span
    i10 = np.flatnonzero(frac >= 0.1)
    i90 = np.flatnonzero(frac >= 0.9)
    rise = float(times[i90[0]] - times[i10[0]]) if i10.size and i90.size else float("nan")
    overshoot = max(0.0, float(frac.max() - 1.0))
    window = times >= times[-1] - settle_window_s
    sse = abs(float(p[window].mean()) - to_kpa)
    outside = np.flatnonzero(np.abs(frac - 1.0) > 0.02)
    settle = float(times[outside[-1]]) if outside.size else 0.0
    return rise, overshoot, sse, settle


def step_response(cfg: NodeConfig | None = None, from_kpa: float = 50.0, to_kpa: float = 250.0,
                  nodes: tuple[int, ...] = (1, 9), volume_ml: float | None = None,
                  duration_s: float = 1.5, dt: float = 5e-4) -> list[StepMetrics]:
    """Step-response figures of the given nodes (default: node 01 high-flow, node 09 standard).

    ``volume_ml`` None: each node's muscle volume from the configured arm (``volumes``). ``dt`` is the
    chamber (plant) step; the nodes tick at their own 1 kHz clocks inside it.
    """
    cfg = cfg or load_config()
    vol = standalone_volumes_ml(cfg) if volume_ml is None else np.full(cfg.nodes.count, float(volume_ml))
    times, trace = simulate_step(cfg, from_kpa, to_kpa, vol, duration_s, dt)
    out = []
    for nn in nodes:
        rise, over, sse, settle = step_metrics(times, trace[:, nn - 1], from_kpa, to_kpa)
        out.append(StepMetrics(nn, "high_flow" if cfg.is_high_flow(nn) else "standard", from_kpa, to_kpa,
                               float(vol[nn - 1]), rise, over, sse, settle))
    return out
