"""The 24 McKibben gas chambers as one vectorised bank.

Why a bank and not 24 objects: the plant steps at 500-1000 Hz and every Python-level object per chamber
costs more than the physics. All state is a length-24 numpy array; one step is a handful of array ops.

Thermodynamics (documented choice): each chamber is a polytropic control volume with gas entering or
leaving through its valve at supply temperature. The energy balance of such a volume (Richer & Hurmuzlu
2000) is

    dp/dt = n (R T mdot - p dV/dt) / V            (p absolute)

with n = 1 the isothermal limit (default: thin-walled rubber bladders exchange heat quickly compared with
the slow regulation) and n = 1.4 the adiabatic one. The step integrates the closed-chamber part exactly
(p V^n = const, so pressure rises as the muscle contracts even with the valve shut) and adds the mass-flow
part explicitly: p1 = p0 (V0/V1)^n + n R T mdot dt / V1. Gas mass is tracked separately for reporting.

Pressures are gauge (Pa) at the interface, like everywhere else in umarm; absolute pressure is internal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umarm_errors import UmarmError

#: The lowest absolute pressure a chamber is allowed to reach. A chamber can only drop below atmosphere
#: by expanding with its valve shut; clamping keeps the explicit flow term from driving it negative.
MIN_ABSOLUTE_PA = 1.0e3


@dataclass(frozen=True)
class GasParams:
    """Air properties the chambers share; a dataclass so a scenario can state them as data."""

    gas_constant: float = 287.05  # J/(kg K), dry air
    temperature_k: float = 293.15  # supply and chamber temperature
    atmosphere_pa: float = 101_325.0
    polytropic_n: float = 1.0  # 1.0 isothermal, 1.4 adiabatic

    def __post_init__(self) -> None:
        if not 1.0 <= self.polytropic_n <= 1.4:
            raise UmarmError(f"GasParams.polytropic_n = {self.polytropic_n}: expected 1.0..1.4")
        if self.temperature_k <= 0 or self.gas_constant <= 0 or self.atmosphere_pa <= 0:
            raise UmarmError(f"GasParams {self}: temperature, gas constant and atmosphere must be > 0")


class ChamberBank:
    """Pressure and gas mass of n chambers, advanced from valve mass flow and volume change."""

    def __init__(self, volume_m3: np.ndarray, gauge_pa: np.ndarray | float = 0.0,
                 gas: GasParams | None = None) -> None:
        self.gas = gas or GasParams()
        volume = np.asarray(volume_m3, dtype=float).copy()
        if volume.ndim != 1 or np.any(volume <= 0) or not np.all(np.isfinite(volume)):
            raise UmarmError(f"chamber volumes must be a 1-D array of positive numbers, got {volume!r}")
        self._volume = volume
        gauge = np.broadcast_to(np.asarray(gauge_pa, dtype=float), volume.shape)
        self._p_abs = np.maximum(gauge + self.gas.atmosphere_pa, MIN_ABSOLUTE_PA)
        self._rt = self.gas.gas_constant * self.gas.temperature_k
        self._mass = self._p_abs * volume / self._rt

    @property
    def n(self) -> int:
        return self._volume.size

    @property
    def gauge_pa(self) -> np.ndarray:
        """Gauge pressure of each chamber (a copy, so callers cannot corrupt the state)."""
        return self._p_abs - self.gas.atmosphere_pa

    @property
    def absolute_pa(self) -> np.ndarray:
        return self._p_abs.copy()

    @property
    def volume_m3(self) -> np.ndarray:
        return self._volume.copy()

    @property
    def mass_kg(self) -> np.ndarray:
        return self._mass.copy()

    def step(self, mdot_kg_s: np.ndarray, volume_m3: np.ndarray, dt: float) -> None:
        """Advance dt seconds: mdot > 0 fills the chamber; volume_m3 is the volume at the end of the step."""
        v1 = np.asarray(volume_m3, dtype=float)
        mdot = np.asarray(mdot_kg_s, dtype=float)
        n = self.gas.polytropic_n
        ratio = self._volume / v1
        compressed = self._p_abs * (ratio if n == 1.0 else ratio**n)
        self._p_abs = np.maximum(compressed + (n * self._rt * dt) * mdot / v1, MIN_ABSOLUTE_PA)
        self._mass = np.maximum(self._mass + mdot * dt, 0.0)
        self._volume = v1.copy()

    def hold(self, gauge_pa: np.ndarray | float, volume_m3: np.ndarray | None = None) -> None:
        """Ideal pressure source: force the pressures (and the gas mass that goes with them)."""
        if volume_m3 is not None:
            self._volume = np.asarray(volume_m3, dtype=float).copy()
        p = np.broadcast_to(np.asarray(gauge_pa, dtype=float), self._volume.shape)
        self._p_abs = np.maximum(p + self.gas.atmosphere_pa, MIN_ABSOLUTE_PA)
        self._mass = self._p_abs * self._volume / self._rt
