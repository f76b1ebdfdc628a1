"""The arm built to tolerance (plant.mismatch): seeded, within its tolerances, applied where it says, and
never told to the host's model."""

from __future__ import annotations

import numpy as np
import pytest

from bench.node_coupling import bank_for_arm, build_nodes_to_tolerance
from bench.scenario import parse_scenario
from host.model import load_arm
from plant.arm_plant import ArmPlant
from plant.mismatch import (
    LIMITS,
    PRESETS,
    PlantMismatch,
    Tolerances,
    draw,
    parse_mismatch,
    parse_mismatch_option,
)
from plant.muscle_drive import BraidFriction, MuscleDrive
from umarm_errors import ConfigError

REALISTIC = PlantMismatch(PRESETS["realistic"], 3, "realistic")


def test_a_draw_is_a_function_of_the_tolerances_and_the_seed() -> None:
    a, b, c = draw(REALISTIC), draw(REALISTIC), draw(PlantMismatch(PRESETS["realistic"], 4, "realistic"))
    assert np.array_equal(a.fiber_length_scale, b.fiber_length_scale)
    assert np.array_equal(a.sensor_gain, b.sensor_gain)
    assert not np.array_equal(a.fiber_length_scale, c.fiber_length_scale)


def test_every_factor_stays_within_its_tolerance() -> None:
    t = PRESETS["realistic"]
    d = draw(REALISTIC)
    assert np.all(np.abs(d.fiber_length_scale - 1) <= t.fiber_length)
    assert np.all(np.abs(d.fiber_turns_scale - 1) <= t.fiber_turns)
    assert np.all(np.abs(d.rest_length_scale - 1) <= t.rest_length)
    assert np.all((d.dead_volume_fraction >= 0) & (d.dead_volume_fraction <= t.dead_volume))
    assert np.all(np.abs(d.link_mass_scale - 1) <= t.link_mass)
    assert np.all(np.abs(d.com_shift_m) <= t.com_offset_m)
    assert np.all(np.abs(d.valve_flow_scale - 1) <= t.valve_flow)
    assert np.all(np.abs(d.sensor_gain - 1) <= t.sensor_gain)
    # and the muscles really differ from each other (an antagonist pair is no longer matched)
    assert np.ptp(d.fiber_length_scale) > 0.5 * t.fiber_length


def test_the_nominal_preset_is_exactly_the_model() -> None:
    plant = ArmPlant("baseline", mismatch=PlantMismatch())
    assert plant.built is None and plant.morph is plant.arm.morph
    assert plant.mjcf == ArmPlant("baseline").mjcf


def test_the_plant_is_built_to_tolerance_while_its_arm_stays_the_design() -> None:
    plant = ArmPlant("baseline", mismatch=REALISTIC)
    design = load_arm("baseline").morph
    d = plant.built
    assert d is not None
    assert plant.arm.morph.links[3].mass_kg == design.links[3].mass_kg  # what the host and limits use
    assert plant.morph.links[3].mass_kg == pytest.approx(design.links[3].mass_kg * d.link_mass_scale[3])
    assert np.allclose(plant.morph.pulley_radius, design.pulley_radius * d.moment_arm_scale)
    assert np.allclose(plant.muscles.B, design.fiber_length_m * d.fiber_length_scale)
    # equal pressures on both muscles of every pair no longer hold the arm straight
    plant.set_ideal_pressures(np.full(24, 150e3))
    plant.settle(max_time_s=20.0)
    assert np.max(np.abs(plant.q)) > 0.01


def test_dead_volume_adds_gas_but_no_force() -> None:
    morph = load_arm("baseline").morph
    d = draw(PlantMismatch(Tolerances(dead_volume=0.2), 1, "dead volume"))
    nominal, built = MuscleDrive(morph), MuscleDrive(morph, d)
    q = np.linspace(-0.2, 0.2, 12)
    assert np.allclose(built.volumes(q) - nominal.volumes(q), built.dead_volume_m3)
    assert np.all(built.dead_volume_m3 >= 0) and built.dead_volume_m3.max() > 0
    p = np.full(24, 200e3)
    assert np.array_equal(built.torques(q, p)[0], nominal.torques(q, p)[0])


def test_braid_friction_makes_a_rate_independent_loop_of_the_stated_width() -> None:
    fraction = 0.05

    def loop(steps: int) -> tuple[float, float]:
        f = BraidFriction(np.full(24, fraction), length_m=0.5e-3)
        F = np.full((6, 4), 100.0)
        path = np.concatenate((np.linspace(0.0, 0.01, steps), np.linspace(0.01, 0.0, steps)))
        f.rest(np.full((6, 4), 0.15))
        out = []
        for x in path:
            f.travel(np.full((6, 4), 0.15 + x))
            out.append(float(f.force(F)[0, 0]))
        half = len(path) // 2
        return out[half // 2], out[half + half // 2]  # mid-stroke going out, mid-stroke coming back

    up, down = loop(200)
    assert up == pytest.approx(fraction * 100.0, rel=1e-3)  # stretched: pulls back harder
    assert down == pytest.approx(-fraction * 100.0, rel=1e-3)  # contracting: pulls less
    assert loop(2000) == pytest.approx((up, down), rel=1e-4)  # the speed of travel does not matter


def test_the_node_hardware_is_built_to_tolerance() -> None:
    arm = load_arm("baseline")
    d = draw(REALISTIC)
    bank = bank_for_arm(arm)
    k_before = bank.hardware.valve.orifices.k.copy()
    build_nodes_to_tolerance(bank, d)
    scale = np.concatenate((d.valve_flow_scale, d.valve_flow_scale))
    assert np.allclose(bank.hardware.valve.orifices.k, k_before * scale)
    hw = bank.hardware
    hw.advance(0.0, 0.002, np.full(24, 300e3))  # the chambers at 300 kPa: every node samples its sensor
    reading = hw.sensor.measured_kpa - hw.sensor.offset_kpa
    assert np.allclose(reading, 300.0 * d.sensor_gain, atol=2.0)  # quantisation and noise: < 2 kPa
    assert np.max(np.abs(reading - 300.0)) > 2.0  # a 2 % gain error at 300 kPa is visible


def test_a_scenario_plant_section_is_validated_with_the_file_and_field() -> None:
    sc = parse_scenario({"scenario": {"seed": 5}, "plant": {"preset": "realistic", "hysteresis": 0.1}},
                        "s.toml")
    assert sc.plant is not None and sc.plant.seed == 5 and sc.plant.tolerances.hysteresis == 0.1
    for table, words in [({"preset": "perfect"}, "plant.preset = 'perfect'"),
                         ({"hysteresis": 0.5}, "plant.hysteresis = 0.5: expected a number in [0, 0.2]"),
                         ({"seed": -1}, "plant.seed = -1"),
                         ({"mass": 0.1}, "unknown key 'mass'")]:
        with pytest.raises(ConfigError, match=r"s\.toml") as err:
            parse_mismatch(table, "s.toml")
        assert words in str(err.value)
    assert set(LIMITS) == {f for f in Tolerances.__dataclass_fields__}


def test_the_mismatch_option_reads_preset_and_seed() -> None:
    m = parse_mismatch_option("realistic:7")
    assert (m.preset, m.seed, m.tolerances) == ("realistic", 7, PRESETS["realistic"])
    with pytest.raises(ConfigError, match="--mismatch 'exact'"):
        parse_mismatch_option("exact")
    with pytest.raises(ConfigError, match="seed after ':'"):
        parse_mismatch_option("realistic:x")
    m = parse_mismatch_option("realistic:1,hysteresis=0,valve_flow=0.3")
    assert (m.seed, m.tolerances.hysteresis, m.tolerances.valve_flow) == (1, 0.0, 0.3)
    assert m.tolerances.fiber_length == PRESETS["realistic"].fiber_length
    with pytest.raises(ConfigError, match="'hysteresis' is not NAME=NUMBER"):
        parse_mismatch_option("realistic,hysteresis")
    with pytest.raises(ConfigError, match=r"mismatch.hysteresis = 0.9: expected a number in \[0, 0.2\]"):
        parse_mismatch_option("realistic,hysteresis=0.9")


def test_a_scenario_builds_the_emulated_arm_to_tolerance_and_reports_it() -> None:
    from bench.runner import EmulatedArm

    sc = parse_scenario({"scenario": {"seed": 2}, "plant": {"preset": "realistic"}}, "s.toml")
    emulated = EmulatedArm("baseline", sc, with_mocap=False)
    built = draw(PlantMismatch(PRESETS["realistic"], 2, "realistic"))
    assert np.array_equal(emulated.bank.hardware.sensor.kpa_per_pa, 1e-3 * built.sensor_gain)
    assert np.array_equal(emulated.plant.muscles.B, load_arm("baseline").morph.fiber_length_m
                          * built.fiber_length_scale)
    report = emulated.report()["plant_mismatch"]
    assert report["preset"] == "realistic" and report["seed"] == 2
    assert EmulatedArm("baseline", parse_scenario({}, "n.toml"), with_mocap=False).report()[
        "plant_mismatch"] is None
