"""The controller closed on the arm model in lock-step, no bus, no clock: a quasi-static model plant.

The plant's pressures follow the targets with a first-order lag (the valves) and its posture is the
model's static equilibrium at those pressures (``ArmModel.equilibrium_q``): no inertia, so it checks the
control law (convergence, tracking, bounds, null-space energy), not dynamics or model fidelity. Used by
the tests, by ``umarm perf --lockstep`` and by any benchmark that wants the deployable controller without
MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbc.names import CONTROL_RATE_HZ
from host.controller.config import ControllerConfig
from host.controller.core import Controller, Measurement, StepOutput
from host.metrics import RunMetrics
from host.model.arm import ArmModel
from host.tasks.spec import Task


@dataclass
class QuasiStaticPlant:
    arm: ArmModel
    tau_s: float = 0.05
    q: np.ndarray = field(default=None)  # type: ignore[assignment]
    p: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.q is None or self.p is None:
            self.q, self.p = self.arm.default_state()

    def step(self, p_cmd: np.ndarray, dt: float) -> None:
        self.p = self.p + (dt / self.tau_s) * (p_cmd - self.p)
        self.q = self.arm.equilibrium_q(self.p, self.q, tol=1e-7)


@dataclass
class LockstepResult:
    log: list[StepOutput]
    controller: Controller
    plant: QuasiStaticPlant

    def figures(self, after_s: float = 0.0) -> dict[str, Any]:
        """The host's run figures (``host.metrics.RunMetrics``, one definition) over t >= ``after_s``."""
        metrics = RunMetrics(scored_from_s=after_s)
        for o in self.log:
            metrics.add(o, o.t)
        m = metrics.summary()
        keys = ("tip_rmse_mm", "tip_error_max_mm", "compliance_error_mean", "system_energy_mean_j")
        return {**{k: m[k] for k in keys}, "cycles": m["scored_cycles"]}


def run_quasi_static(
    arm: ArmModel,
    task: Task,
    seconds: float | None = None,
    cfg: ControllerConfig | None = None,
    rate_hz: float = CONTROL_RATE_HZ,
    tau_s: float = 0.05,
) -> LockstepResult:
    ctl = Controller(arm, task, cfg or ControllerConfig(), rate_hz)
    plant = QuasiStaticPlant(arm, tau_s)
    dt = 1.0 / rate_hz
    log: list[StepOutput] = []
    for k in range(int((task.duration_s if seconds is None else seconds) * rate_hz)):
        meas = Measurement(plant.q, plant.p)
        out = ctl.step_and_diagnose(meas, k * dt)
        log.append(out)
        plant.step(out.p_cmd, dt)
    return LockstepResult(log, ctl, plant)
