"""Chamber gas dynamics and the fixed-volume chamber for standalone node runs.

Coupling contract with the plant (the plant owns the 24 real chambers): each step the plant hands the
node bank the chamber gauge pressures, the bank returns each valve's mass flow (kg/s, + into the
chamber) averaged over the step, and the chamber integrates

    dp/dt = (R T mdot - p_abs dV/dt) / V            (isothermal ideal gas, p V = m R T)

Why isothermal: the McKibben bladder is thin-walled with a large surface per volume and the bench's
cycles are slow next to its thermal time constant; the adiabatic form would multiply the first term
by kappa = 1.4 and is a one-line change if a faster plant needs it.

``FixedVolumeChamber`` is the dV/dt = 0 case, used by the unit tests, the step-response report and
standalone bench runs until the plant provides the real, moving chambers. Pure maths, no I/O.
"""

from __future__ import annotations

import numpy as np

from node_emulator.orifice import R_AIR


def pressure_rate(mdot_kg_s: np.ndarray, p_abs_pa: np.ndarray, volume_m3: np.ndarray,
                  dvolume_dt_m3_s: np.ndarray | float, temperature_k: float) -> np.ndarray:
    """dp/dt (Pa/s) of isothermal chambers: (R T mdot - p_abs dV/dt) / V."""
    return (R_AIR * temperature_k * mdot_kg_s - p_abs_pa * dvolume_dt_m3_s) / volume_m3


class FixedVolumeChamber:
    """N sealed chambers of constant volume, integrated with explicit Euler at the caller's step.

    Stable for the bank's flows at plant steps up to a few ms: the orifice law's slope is bounded by
    its laminar linearisation (see ``orifice``).
    """

    def __init__(self, volume_ml: np.ndarray | float, n: int, temperature_k: float,
                 atmosphere_kpa_abs: float, p0_gauge_kpa: np.ndarray | float = 0.0) -> None:
        self.volume_m3 = np.broadcast_to(np.asarray(volume_ml, dtype=float) * 1e-6, (n,)).copy()
        self.temperature_k = temperature_k
        self.p_atm_pa = atmosphere_kpa_abs * 1e3
        self.gauge_pa = np.broadcast_to(np.asarray(p0_gauge_kpa, dtype=float) * 1e3, (n,)).copy()

    @property
    def gauge_kpa(self) -> np.ndarray:
        return self.gauge_pa * 1e-3

    def step(self, dt: float, mdot_kg_s: np.ndarray) -> None:
        self.gauge_pa = self.gauge_pa + dt * pressure_rate(mdot_kg_s, self.gauge_pa + self.p_atm_pa,
                                                           self.volume_m3, 0.0, self.temperature_k)
