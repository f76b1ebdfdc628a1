"""Pressure sensor and ADC of every node: offset, white noise, ratiometric output, quantisation.

The sensor is ratiometric: 10 % of the rail at 0 kPa gauge, 90 % at full scale, so a broken wire
(output at a rail) is distinguishable from a real reading; codes outside
[rail_low_fraction, rail_high_fraction] of full code flag ``sensor_fault``. A seeded generator makes
every run reproducible; each node has its own calibration offset drawn once.

Vectorised over the nodes; pure maths, no I/O.
"""

from __future__ import annotations

import numpy as np

from node_emulator.config import SensorParams

ZERO_FRACTION = 0.1  # rail fraction at 0 kPa gauge
SPAN_FRACTION = 0.8  # rail fraction from 0 kPa to full scale
NOISE_BLOCK = 1024


class SensorBank:
    def __init__(self, params: SensorParams, n: int) -> None:
        self.p = params
        self.rng = np.random.default_rng(params.seed)
        self.offset_kpa = self.rng.normal(0.0, params.offset_sigma_kpa, n)
        self.full_code = float(2**params.adc_bits - 1)
        self.low_code = params.rail_low_fraction * self.full_code
        self.high_code = params.rail_high_fraction * self.full_code
        self.kpa_per_code = params.full_scale_kpa / (SPAN_FRACTION * self.full_code)
        self.n = n
        self.scale = SPAN_FRACTION * self.full_code / params.full_scale_kpa  # codes per kPa
        self.zero = float(round(ZERO_FRACTION * self.full_code))  # the code the firmware calls 0 kPa
        # Bench-injected faults: a forced rail fraction (0 open wire, 1 short) where not NaN.
        self.forced_fraction = np.full(n, np.nan)
        self.forced = np.zeros(n, dtype=bool)
        self.forced_code = np.zeros(n)  # the code a forced output reads, where ``forced``
        self.code = np.full(n, self.zero)
        self.measured_kpa = np.zeros(n)  # the firmware's reading of the latest code, gauge kPa
        self.extra_offset_kpa = np.zeros(n)
        # What the sensor element sees per Pa of chamber gauge pressure, in kPa: 1e-3 as specified, times
        # the element's true gain on an arm built to tolerance (set_gain: the firmware converts with the
        # nominal one), negative for a bench-injected inverted sensor (ports or bridge leads swapped).
        self.kpa_per_pa = np.full(n, 1e-3)
        self._noise = np.empty((0, n))
        self._noise_row = 0  # draw noise in blocks: one generator call per NOISE_BLOCK ticks

    def force(self, i: int, rail_fraction: float | None, extra_offset_kpa: float = 0.0) -> None:
        """Bench fault injection on node index ``i``: output stuck at a rail fraction (None = healthy)."""
        self.forced_fraction[i] = np.nan if rail_fraction is None else float(rail_fraction)
        self.forced = ~np.isnan(self.forced_fraction)
        self.forced_code = np.where(self.forced, np.rint(self.forced_fraction * self.full_code), 0.0)
        self.extra_offset_kpa[i] = float(extra_offset_kpa)

    def set_inverted(self, i: int, inverted: bool) -> None:
        """Bench fault injection on node index ``i``: the sensor reads minus the pressure (or healthy)."""
        self.kpa_per_pa[i] = -abs(self.kpa_per_pa[i]) if inverted else abs(self.kpa_per_pa[i])

    def set_gain(self, gain: np.ndarray) -> None:
        """The sensors as built: each element's gain against the specified one (n,), sign kept."""
        self.kpa_per_pa = np.sign(self.kpa_per_pa) * 1e-3 * np.asarray(gain, dtype=float)

    def sample(self, mask: np.ndarray | None, true_gauge_kpa: np.ndarray) -> None:
        """Take one ADC sample on the nodes in ``mask`` (a firmware tick; None = all nodes)."""
        kpa = true_gauge_kpa + self.offset_kpa + self.extra_offset_kpa
        if self._noise_row >= self._noise.shape[0]:
            self._noise = self.rng.normal(0.0, self.p.noise_kpa, (NOISE_BLOCK, self.n))
            self._noise_row = 0
        noise = self._noise[self._noise_row]
        self._noise_row += 1
        code = np.rint((kpa + noise) * self.scale + self.zero)
        if self.forced.any():
            code = np.where(self.forced, self.forced_code, code)
        code = np.minimum(np.maximum(code, 0.0), self.full_code)
        self.code = code if mask is None else np.where(mask, code, self.code)
        self.measured_kpa = (self.code - self.zero) * self.kpa_per_code

    def noise_rows(self, count: int) -> tuple[np.ndarray, int]:
        """The noise buffer holding at least ``count`` unused rows, and the first unused row's index.

        For the compiled tick loop, which takes row ``row0 + k`` for a node's k-th tick of the step as the
        numpy passes take one row per pass. Blocks are drawn in the same order and shape as ``sample``
        draws them, so both paths see the same noise sequence.
        """
        while self._noise.shape[0] - self._noise_row < count:
            block = self.rng.normal(0.0, self.p.noise_kpa, (NOISE_BLOCK, self.n))
            if self._noise_row >= self._noise.shape[0]:
                self._noise, self._noise_row = block, 0
            else:
                self._noise = np.concatenate((self._noise[self._noise_row:], block))
                self._noise_row = 0
        return self._noise, self._noise_row

    def used_rows(self, count: int) -> None:
        """``count`` rows of ``noise_rows``'s buffer were taken."""
        self._noise_row += count

    @property
    def out_of_range(self) -> np.ndarray:
        return (self.code < self.low_code) | (self.code > self.high_code)
