"""One source of truth for the muscle pressure limits: a bank built for an arm clamps to the arm's limits.

The morphology TOML holds each U-joint's ``p_min_kPa`` / ``p_max_kPa`` (its four muscles); the node
firmware's [limits] are only its standalone defaults. These tests give one U-joint a lower maximum
(300 kPa) than the firmware default (400 kPa) and check that exactly its four nodes clamp there, on
every path that builds nodes for an arm (bench, plant, config), and that limits the firmware cannot
regulate are refused naming both files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.node_coupling import CyclicTargets, RegulatedPlant, node_config_for_arm
from bench.runner import EmulatedArm
from bench.system import run_system
from dbc.names import FaultFlag, NodeState
from dbc.protocol import load_protocol
from experiments.figure8 import figure8_task
from host.model import load_arm
from host.model.morphology_file import ARMS_DIR
from node_emulator.config import load_config
from plant.arm_plant import ArmPlant
from umarm_errors import ConfigError

JOINT = 2  # the U-joint whose muscles 8..11 (nodes VALVE_09..12) get the lower maximum
LOW_NODES = [4 * JOINT + k + 1 for k in range(4)]


def _arm_file(tmp_path: Path, p_max_kpa: float, joint: int = JOINT) -> Path:
    """The baseline morphology with U-joint ``joint``'s p_max_kPa replaced."""
    text = (ARMS_DIR / "baseline.toml").read_text()
    parts = text.split("p_max_kPa = 400.0")
    assert len(parts) == 7  # one per U-joint
    lines = ["p_max_kPa = 400.0"] * 6
    lines[joint] = f"p_max_kPa = {p_max_kpa}"
    path = tmp_path / "low_joint.toml"
    path.write_text(parts[0] + "".join(line + rest for line, rest in zip(lines, parts[1:], strict=True)))
    return path


def test_bench_nodes_clamp_to_the_arms_per_muscle_maximum(tmp_path: Path) -> None:
    arm_model = load_arm(_arm_file(tmp_path, 300.0))
    np.testing.assert_array_equal(arm_model.morph.p_max_pa[8:12], 300e3)  # the file says what we think
    arm = EmulatedArm(arm_model, with_mocap=False)
    host = CyclicTargets(load_protocol())
    host.set_pressures(np.full(24, 450e3))  # above every limit, within the bus range
    for _ in range(round(1.5 / arm.dt)):
        for msg in host.due(arm.time, arm.bank.states):
            arm.from_host(msg)
        arm.step()
        arm.take_to_host()
    bank = arm.bank
    assert set(bank.states) == {NodeState.OPERATIONAL}
    expected = np.full(24, 400.0)
    expected[[nn - 1 for nn in LOW_NODES]] = 300.0
    np.testing.assert_array_equal(bank.targets_kpa, expected)
    assert all(bank.node(nn).flags & FaultFlag.TARGET_CLAMPED for nn in range(1, 25))
    # The chambers follow: the low joint's stay at 300 kPa while the others fill on towards 400.
    chamber_kpa = arm.plant.chamber_gauge_pa * 1e-3
    low = [nn - 1 for nn in LOW_NODES]
    others = [i for i in range(24) if i not in low]
    assert np.all(np.abs(chamber_kpa[low] - 300.0) < 3.0)
    assert np.all(arm.max_chamber_pa[low] * 1e-3 < 303.0)
    assert np.all(chamber_kpa[others] > 330.0)  # already past the low joint's limit


def test_plant_and_config_paths_use_the_arm_limits(tmp_path: Path) -> None:
    arm_model = load_arm(_arm_file(tmp_path, 300.0))
    bank = RegulatedPlant(ArmPlant(arm_model)).coupled.bank
    assert [bank.cfg.limits_of(nn) for nn in (8, 9, 12, 13)] == [(0.0, 400.0), (0.0, 300.0),
                                                                 (0.0, 300.0), (0.0, 400.0)]
    # The firmware's own [limits] stay its standalone defaults, and overrides keep the arm's limits.
    cfg = node_config_for_arm(arm_model).with_overrides(watchdog={"hold_after_s": 0.1})
    assert cfg.limits.max_kpa == load_config().limits.max_kpa == 400.0
    assert cfg.limits_of(10) == (0.0, 300.0) and cfg.watchdog.hold_after_s == 0.1


def test_arm_maximum_at_the_overpressure_trip_names_both_files(tmp_path: Path) -> None:
    path = _arm_file(tmp_path, 450.0)  # node_params.toml trips overpressure at 450 kPa
    arm_model = load_arm(path)
    with pytest.raises(ConfigError) as info:
        EmulatedArm(arm_model, with_mocap=False)
    msg = str(info.value)
    assert str(path) in msg and f"ujoints[{JOINT}].p_max_kPa = 450.0" in msg
    assert "node_params.toml" in msg and "overpressure_kpa = 450.0" in msg and "VALVE_09" in msg
    # The whole-system run refuses it before it creates a run folder.
    out = tmp_path / "run"
    with pytest.raises(ConfigError):
        run_system(arm_model, figure8_task(cycles=1), out)
    assert not out.exists()
    # A firmware config valid on its own (trip 380 > its default max 350) whose trip sits below the
    # arm's maximum (400 kPa) is refused when the arm's limits are applied, also through an override.
    with pytest.raises(ConfigError, match=r"overpressure_kpa = 380\.0 kPa: expected above .*baseline\.toml"):
        node_config_for_arm(load_arm("baseline")).with_overrides(
            limits={"max_kpa": 350.0, "overpressure_kpa": 380.0})


def test_with_limits_rejects_a_wrong_count_and_an_unreachable_maximum() -> None:
    cfg = load_config()
    with pytest.raises(ConfigError, match="expected 24 minima and 24 maxima"):
        cfg.with_limits([0.0] * 23, [400.0] * 23, "arm.toml")
    with pytest.raises(ConfigError, match=r"arm.toml: muscle 5 p_max_kpa = 600.0 kPa .*511.5 kPa"):
        cfg.with_limits([0.0] * 24, [400.0] * 5 + [600.0] + [400.0] * 18, "arm.toml")
    with pytest.raises(ConfigError, match="safe_pressure_kpa"):
        cfg.with_limits([10.0] * 24, [400.0] * 24, "arm.toml")  # SAFE vents to 0 kPa, below the min
