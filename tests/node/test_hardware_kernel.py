"""The compiled 1 kHz layer (node_emulator/hardware_kernel.py) against the numpy passes it replaces.

Two NodeHardware banks from one config, one on each path, are driven through the same steps -- whole
and partial plant steps, regulating and venting nodes, a sensor forced to a rail, a low supply, a valve
stuck and freed -- and must agree to the last bit on the mass flow, every reading, command, spool and
detected fault bit (the pressure feedback makes any difference grow, so a wrong term cannot hide).
"""

from __future__ import annotations

import numpy as np
import pytest

import node_emulator.hardware as hardware
from host.model import jit
from node_emulator.config import load_config
from node_emulator.fault_bits import OVERPRESSURE, SENSOR_FAULT, SUPPLY_LOW, VALVE_FAULT
from node_emulator.regulator import REGULATE, VENT

KERNEL = "node_emulator.hardware_kernel"


@pytest.fixture()
def kernel():
    pytest.importorskip("numba")
    from node_emulator import hardware_kernel

    return hardware_kernel


def _bank(targets: np.ndarray) -> hardware.NodeHardware:
    hw = hardware.NodeHardware(load_config())
    for i in range(hw.n):
        hw.regulator.set_mode(i, VENT if i % 5 == 0 else REGULATE)
    hw.regulator.target_kpa[:] = targets
    hw.sensor.force(3, 1.0)  # node 04's sensor shorted to the upper rail
    hw.supply_gauge_pa[6] = 100e3  # node 07 on a weak supply
    return hw


def test_compiled_ticks_match_the_numpy_passes_bit_for_bit(kernel, monkeypatch: pytest.MonkeyPatch) -> None:
    targets = np.random.default_rng(1).uniform(0.0, 420.0, 24)
    targets[6] = 300.0  # above what node 07's weak supply can give: supply_low
    ref, fast = _bank(targets), _bank(targets)
    p = np.full(24, 50e3)
    t, bits_seen = 0.0, 0
    for step in range(900):
        if step == 300:
            ref.valve.stuck[7] = fast.valve.stuck[7] = True
        if step == 600:
            ref.valve.stuck[7] = fast.valve.stuck[7] = False
            ref.sensor.force(3, None)
            fast.sensor.force(3, None)
        dt = 0.002 if step % 3 else 0.00074  # whole steps and the wire's sub-steps
        monkeypatch.setitem(jit._LOADED, KERNEL, None)
        m_ref = ref.advance(t, dt, p)
        monkeypatch.setitem(jit._LOADED, KERNEL, kernel)
        m_fast = fast.advance(t, dt, p)
        t += dt
        np.testing.assert_array_equal(m_fast, m_ref, err_msg=f"mass flow, step {step}")
        np.testing.assert_array_equal(fast.sensor.measured_kpa, ref.sensor.measured_kpa)
        np.testing.assert_array_equal(fast.regulator.command, ref.regulator.command)
        np.testing.assert_array_equal(fast.regulator.integral, ref.regulator.integral)
        np.testing.assert_array_equal(fast.valve.position, ref.valve.position)
        np.testing.assert_array_equal(fast.clocks.next_tick, ref.clocks.next_tick)
        np.testing.assert_array_equal(fast.detected, ref.detected, err_msg=f"fault bits, step {step}")
        bits_seen |= int(np.bitwise_or.reduce(fast.detected))
        p = np.clip(p + m_ref * 2e8, 0.0, 600e3)  # a crude chamber: the flow moves the pressure
    # every monitor was exercised, so the comparison covered it
    assert bits_seen == OVERPRESSURE | SENSOR_FAULT | SUPPLY_LOW | VALVE_FAULT
