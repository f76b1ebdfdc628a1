"""Compressible orifice mass flow after ISO 6358 (sonic conductance C, critical pressure ratio b).

Why ISO 6358 rather than the ideal-nozzle formula: valve datasheets give C and b, so the model is
parametrised the way the real valves are specified, and b < 0.528 captures the losses of a real valve
passage. Flow is choked (independent of downstream pressure) for p_down/p_up <= b and follows the
elliptic subsonic law above it:

    mdot = C rho0 p_up sqrt(T0/T)                                  p_down/p_up <= b
    mdot = C rho0 p_up sqrt(T0/T) sqrt(1 - ((r - b)/(1 - b))^2)    b < r = p_down/p_up < 1

Close to r = 1 the elliptic law has an infinite slope, which makes any explicit chamber integrator
ring; as in common system-simulation tools the last ``LAMINAR_RATIO`` of the range is replaced by a
straight line to zero (laminar flow), so the flow stays continuous with a bounded slope.

Pure maths, vectorised (one entry per orifice); ``Orifices`` precomputes the per-orifice constants
because the plant calls it every step.
"""

from __future__ import annotations

import numpy as np

RHO_ANR = 1.185  # kg/m^3, air at the ISO 8778 reference atmosphere (20 degC, 100 kPa, 65 % RH)
T_ANR = 293.15  # K
R_AIR = 287.05  # J/(kg K), specific gas constant of dry air
LAMINAR_RATIO = 0.995  # pressure ratio above which the flow is linearised to zero at ratio 1
MIN_ABS_PA = 1.0  # guards the ratio against a (non-physical) zero absolute pressure


def conductance_si(l_per_s_bar: float | np.ndarray) -> np.ndarray:
    """Datasheet sonic conductance dm^3/(s bar) -> m^3/(s Pa)."""
    return np.asarray(l_per_s_bar, dtype=float) * 1e-3 / 1e5


class Orifices:
    """A fixed set of orifices (C, b per entry) at one gas temperature."""

    def __init__(self, c_si: np.ndarray, b: np.ndarray, temperature_k: float) -> None:
        self.b = np.asarray(b, dtype=float)
        self.k = np.asarray(c_si, dtype=float) * RHO_ANR * np.sqrt(T_ANR / temperature_k)
        self.inv_1mb = 1.0 / (1.0 - self.b)
        x_l = (LAMINAR_RATIO - self.b) * self.inv_1mb
        # phi(r) = laminar_slope * (1 - r) above LAMINAR_RATIO, continuous with the elliptic law there.
        self.laminar_slope = np.sqrt(1.0 - x_l * x_l) / (1.0 - LAMINAR_RATIO)

    def mass_flow(self, p1_abs: np.ndarray, p2_abs: np.ndarray) -> np.ndarray:
        """Signed mass flow (kg/s) from port 1 to port 2; negative when p2 > p1 (reverse flow).

        The orifice is symmetric: flow goes from the higher to the lower pressure, the upstream
        pressure setting the scale.
        """
        up = np.maximum(np.maximum(p1_abs, p2_abs), MIN_ABS_PA)
        r = np.minimum(p1_abs, p2_abs) / up
        x = np.maximum(r - self.b, 0.0) * self.inv_1mb
        phi = np.sqrt(np.maximum(1.0 - x * x, 0.0))
        phi = np.where(r > LAMINAR_RATIO, self.laminar_slope * (1.0 - r), phi)
        return self.k * up * phi * np.sign(np.subtract(p1_abs, p2_abs))


def mass_flow(c_si: np.ndarray | float, b: np.ndarray | float, p1_abs: np.ndarray | float,
              p2_abs: np.ndarray | float, temperature_k: float) -> np.ndarray:
    """One-off form of :meth:`Orifices.mass_flow` (broadcasting over all arguments)."""
    c, bb = np.broadcast_arrays(np.asarray(c_si, dtype=float), np.asarray(b, dtype=float))
    return Orifices(c, bb, temperature_k).mass_flow(np.asarray(p1_abs, dtype=float),
                                                    np.asarray(p2_abs, dtype=float))
