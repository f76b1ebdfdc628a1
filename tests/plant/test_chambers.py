"""The chamber bank: closed-chamber gas law, mass-flow filling, the ideal hold."""

import numpy as np
import pytest

from plant.chambers import ChamberBank, GasParams
from umarm_errors import UmarmError


def test_closed_chamber_isothermal_pressure_rises_as_volume_shrinks() -> None:
    v0 = np.full(24, 20e-6)
    bank = ChamberBank(v0, gauge_pa=100e3)
    p_abs0 = bank.absolute_pa
    bank.step(np.zeros(24), v0 * 0.8, dt=1e-3)
    np.testing.assert_allclose(bank.absolute_pa * 0.8, p_abs0, rtol=1e-12)  # p V = const
    assert np.all(bank.gauge_pa > 100e3)


def test_closed_chamber_adiabatic_follows_p_v_to_the_n() -> None:
    v0 = np.full(3, 10e-6)
    bank = ChamberBank(v0, gauge_pa=50e3, gas=GasParams(polytropic_n=1.4))
    p0 = bank.absolute_pa
    for k in range(1, 11):  # many small steps compose exactly
        bank.step(np.zeros(3), v0 * (1 - 0.02 * k), dt=1e-3)
    np.testing.assert_allclose(bank.absolute_pa * (0.8 * v0) ** 1.4, p0 * v0**1.4, rtol=1e-12)


def test_mass_flow_fills_rigid_chamber_by_ideal_gas_law() -> None:
    gas = GasParams()
    v = np.array([10e-6, 20e-6])
    bank = ChamberBank(v)
    mdot = np.array([1e-5, 1e-5])
    for _ in range(100):
        bank.step(mdot, v, dt=1e-3)
    dm = 1e-5 * 0.1
    expected = dm * gas.gas_constant * gas.temperature_k / v
    np.testing.assert_allclose(bank.gauge_pa, expected, rtol=1e-9)
    np.testing.assert_allclose(bank.mass_kg - ChamberBank(v).mass_kg, dm, rtol=1e-9)


def test_exhaust_cannot_drive_absolute_pressure_negative() -> None:
    bank = ChamberBank(np.full(2, 1e-6))
    bank.step(np.full(2, -1.0), np.full(2, 1e-6), dt=1e-3)
    assert np.all(bank.absolute_pa > 0)


def test_hold_sets_gauge_pressure() -> None:
    bank = ChamberBank(np.full(24, 1e-5))
    target = np.linspace(0, 300e3, 24)
    bank.hold(target)
    np.testing.assert_allclose(bank.gauge_pa, target)


def test_bad_volumes_and_gas_are_rejected_with_a_message() -> None:
    with pytest.raises(UmarmError, match="positive"):
        ChamberBank(np.array([1e-5, -1.0]))
    with pytest.raises(UmarmError, match="polytropic_n"):
        GasParams(polytropic_n=2.0)
