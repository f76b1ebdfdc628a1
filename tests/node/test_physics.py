"""Orifice, chamber, sensor and clock models against their defining equations."""

from __future__ import annotations

import numpy as np
import pytest

from node_emulator.chamber import FixedVolumeChamber, pressure_rate
from node_emulator.clock import NodeClocks
from node_emulator.config import ClockParams, SensorParams
from node_emulator.orifice import LAMINAR_RATIO, R_AIR, RHO_ANR, conductance_si, mass_flow
from node_emulator.sensor import SensorBank

C = conductance_si(0.15)
B = 0.3
T = 293.15


def test_choked_flow_is_independent_of_downstream_pressure():
    p_up = 701e3
    down = np.array([0.05, 0.1, 0.2, 0.3]) * p_up
    m = mass_flow(C, B, p_up, down, T)
    assert np.allclose(m, C * RHO_ANR * p_up)  # ISO 6358 choked: C rho0 p1 (T = T0)


def test_subsonic_branch_follows_the_ellipse_and_is_continuous():
    p_up = 500e3
    r = np.array([0.4, 0.6, 0.8, 0.95])
    m = mass_flow(C, B, p_up, r * p_up, T)
    expected = C * RHO_ANR * p_up * np.sqrt(1 - ((r - B) / (1 - B)) ** 2)
    assert np.allclose(m, expected)
    r = np.linspace(0.0, 1.0, 20001)
    m = mass_flow(C, B, p_up, r * p_up, T)
    assert np.all(np.diff(m) <= 1e-15)  # monotone in the downstream pressure
    assert np.max(np.abs(np.diff(m))) < 0.01 * m[0]  # no jump at b nor at the laminar ratio
    assert m[-1] == 0.0
    assert mass_flow(C, B, p_up, LAMINAR_RATIO * p_up, T) > 0


def test_reverse_flow_is_antisymmetric():
    a, b = 300e3, 200e3
    assert mass_flow(C, B, a, b, T) == pytest.approx(-mass_flow(C, B, b, a, T))


def test_chamber_integrates_the_isothermal_gas_law():
    ch = FixedVolumeChamber(100.0, 2, T, 101.325)
    mdot = np.array([1e-4, -5e-5])
    for _ in range(100):
        ch.step(1e-3, mdot)
    # p V = m R T: 0.1 s of flow changes the pressure by R T (mdot t) / V.
    assert np.allclose(ch.gauge_pa, R_AIR * T * mdot * 0.1 / 100e-6)
    # A volume growing at dV/dt with no flow: dp/dt = -p dV/dt / V.
    assert pressure_rate(0.0, 200e3, 1e-4, 1e-5, T) == pytest.approx(-200e3 * 0.1)


def test_sensor_quantises_and_flags_broken_wires():
    p = SensorParams(noise_kpa=0.0, offset_sigma_kpa=0.0)
    s = SensorBank(p, 3)
    s.sample(None, np.array([0.0, 123.4, 500.0]))
    lsb = p.full_scale_kpa / (0.8 * (2**p.adc_bits - 1))
    assert np.all(np.abs(s.measured_kpa - [0.0, 123.4, 500.0]) <= lsb / 2 + 1e-9)
    assert np.allclose(np.round(s.measured_kpa / lsb), s.measured_kpa / lsb)
    assert not s.out_of_range.any()
    s.force(1, 0.0)
    s.sample(None, np.array([0.0, 123.4, 500.0]))
    assert s.out_of_range.tolist() == [False, True, False]


def test_sensor_noise_is_seeded_and_per_node():
    p = SensorParams()
    a, b = SensorBank(p, 24), SensorBank(p, 24)
    assert np.array_equal(a.offset_kpa, b.offset_kpa) and np.unique(a.offset_kpa).size == 24
    a.sample(None, np.full(24, 100.0))
    b.sample(None, np.full(24, 100.0))
    assert np.array_equal(a.code, b.code)


def test_clocks_have_phase_offsets_and_drift():
    c = NodeClocks(ClockParams(regulator_hz=1000.0, drift_ppm_sigma=50.0, seed=3), 24)
    assert np.unique(c.next_tick).size == 24 and np.all((c.next_tick > 0) & (c.next_tick <= 1.001e-3))
    assert np.all(np.abs(c.rate - 1.0) < 500e-6) and np.std(c.rate) > 10e-6
    assert np.allclose(c.local_time(10.0) - c.offset, 10.0 * c.rate)


def test_flow_average_does_not_depend_on_how_the_plant_splits_time(cfg):
    """Ticks fall at each node's own phase inside a plant step; the returned mean flow weights the
    spool positions between them exactly, so one 2 ms step moves the same gas as 2 x 1 ms or 8 x 0.25 ms."""
    from node_emulator.hardware import NodeHardware
    from node_emulator.regulator import VENT

    p = np.full(24, 150e3)
    masses = []
    for steps in (1, 2, 8):
        hw = NodeHardware(cfg)
        for i in range(24):
            hw.regulator.set_mode(i, VENT)  # a fixed command: the spool trajectory is the same
        dt, t, mass = 2e-3 / steps, 0.0, np.zeros(24)
        for _ in range(steps * 5):
            mass += hw.advance(t, dt, p) * dt
            t += dt
        masses.append(mass)
    assert np.all(masses[0] < 0)
    assert np.allclose(masses[0], masses[1], rtol=1e-12) and np.allclose(masses[0], masses[2], rtol=1e-12)
