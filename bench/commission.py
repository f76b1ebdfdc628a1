"""``umarm commission --bench``: the commissioning procedure against the emulated arm in virtual time.

The same coroutine (``host.commission.Commissioning``) that runs on the wall clock against the real arm
runs here on a ``VirtualTimeLoop`` with the bench as its world (``bench.cosim``), as ``umarm hil`` runs
the host: the nodes' firmware, the wire model, the plant and the mocap emulation, with the scenario's
faults (``miswired``, ``sensor_dead``, ``sensor_inverted``, or any other). Deterministic: same arm,
scenario and seed, same report.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench.cosim import CoSim
from bench.runner import EmulatedArm
from bench.scenario import Scenario, load_scenario
from bench.system import host_timing
from bench.virtual_time import run_virtual
from dbc.protocol import load_protocol
from host.commission import CommissionConfig, Commissioning, CommissionReport
from host.model.arm import ArmModel, load_arm


def commission_bench(arm: ArmModel | str | Path = "baseline", scenario: Scenario | str | Path | None = None,
                     config: CommissionConfig | None = None,
                     log: Callable[[str], None] | None = None) -> tuple[CommissionReport, dict[str, Any]]:
    """(the commissioning report, the bench's report with the run's pacing)."""
    arm_model = arm if isinstance(arm, ArmModel) else load_arm(str(arm))
    sc = load_scenario(scenario) if isinstance(scenario, str | Path) else scenario
    emulated = EmulatedArm(arm_model, sc)
    world = CoSim(emulated, host_timing(sc), seed=emulated.scenario.seed)
    com = Commissioning(arm_model, world.bus, world.pose, load_protocol(), config, log)
    wall0 = time.perf_counter()
    try:
        report = run_virtual(com.run(), world)
    finally:
        world.close()
    bench = emulated.report()
    bench["pacing"] = {"sim_time_s": emulated.now, "wall_s": time.perf_counter() - wall0}
    return report, bench
