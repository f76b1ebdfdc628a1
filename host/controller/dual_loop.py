"""The paper's low-level dual loop, per antagonistic pair r (muscles 2r "+" leading, 2r+1 "-" trailing).

    d_r = PID_q(q_d - q)                          differential pressure (angle loop)
    c_r = PID_E((E_d - E) / (V+ + V-))            common-mode pressure (energy loop)
    p+  = ff+ + c + d,   p- = ff- + c - d         ff = model equilibrium pressures at q_d

Why the energy error is divided by the pair's volume: dE/dc = V+ + V-, so the quotient is the
common-mode pressure error in Pa and one dimensionless gain set works for every joint size.
Why the common mode yields first at a bound: the differential sets the angle; when both cannot fit in
[p_min, p_max], the common mode (stiffness) is shifted so the pair keeps its differential.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.controller import compiled
from host.controller.pid import PidGains, VectorPid


@dataclass(frozen=True)
class DualLoopGains:
    angle: PidGains  # Pa per rad
    energy: PidGains  # Pa per Pa (dimensionless)


@dataclass
class PairCommand:
    p_plus: np.ndarray  # (n,) Pa
    p_minus: np.ndarray  # (n,) Pa
    differential: np.ndarray  # d (n,)
    common: np.ndarray  # c (n,)


class DualLoop:
    def __init__(self, gains: DualLoopGains, n_pairs: int, p_min: np.ndarray, p_max: np.ndarray) -> None:
        self.angle = VectorPid(gains.angle, n_pairs)
        self.energy = VectorPid(gains.energy, n_pairs)
        self.p_min_plus, self.p_min_minus = np.asarray(p_min, float)[0::2], np.asarray(p_min, float)[1::2]
        self.p_max_plus, self.p_max_minus = np.asarray(p_max, float)[0::2], np.asarray(p_max, float)[1::2]
        self._gains: tuple[np.ndarray, np.ndarray] | None = None  # packed for the compiled step

    def reset(self) -> None:
        self.angle.reset()
        self.energy.reset()

    def reset_pairs(self, pairs: np.ndarray) -> None:
        """Zero the integral terms of the pairs in ``pairs`` (12 bools or indices): a pair held out of the
        loop (its node lost, host.stop_sequence) cannot act, so integrating its error would only wind up
        and overshoot when it rejoins."""
        for pid in (self.angle, self.energy):
            pid.integral[pairs] = 0.0

    def step(
        self,
        q_d: np.ndarray,
        q: np.ndarray,
        e_d: np.ndarray,
        e: np.ndarray,
        volume_pair: np.ndarray,
        ff_plus: np.ndarray,
        ff_minus: np.ndarray,
        dt: float,
        integrate: bool = True,
        use_kernel: bool = True,
    ) -> PairCommand:
        """One cycle of both loops: the compiled kernel where numba is, else (or with ``use_kernel``
        False: the reference the kernel is tested against) each PID by its own step, below."""
        k = compiled.kernels() if use_kernel else None
        n = self.p_min_plus.shape[0]
        if k is not None and all(a.shape == (n,) for a in (q_d, q, e_d, e, volume_pair, ff_plus, ff_minus)):
            return self._step_compiled(k, q_d, q, e_d, e, volume_pair, ff_plus, ff_minus, dt, integrate)
        d = self.angle.step(q_d - q, q, dt, integrate)
        e_norm = e / volume_pair
        c = self.energy.step(e_d / volume_pair - e_norm, e_norm, dt, integrate)
        a = ff_plus + d
        b = ff_minus - d
        c_lo = np.maximum(self.p_min_plus - a, self.p_min_minus - b)
        c_hi = np.minimum(self.p_max_plus - a, self.p_max_minus - b)
        c_fit = np.clip(c, c_lo, c_hi)
        c = np.where(c_lo <= c_hi, c_fit, c)
        p_plus = np.clip(a + c, self.p_min_plus, self.p_max_plus)
        p_minus = np.clip(b + c, self.p_min_minus, self.p_max_minus)
        return PairCommand(p_plus, p_minus, d, c)

    def _step_compiled(self, k, q_d, q, e_d, e, volume_pair, ff_plus, ff_minus, dt, integrate) -> PairCommand:
        """:meth:`step` as one compiled call (host.controller.kernels.dual_loop_step): both PIDs and the
        bounds, with the PIDs' state kept in the same arrays and with the same updates as their own step."""
        ang, en = self.angle, self.energy
        if self._gains is None:
            self._gains = tuple(np.array([g.kp, g.ki, g.kd, g.out_limit, g.i_limit, g.d_cutoff_hz], float)
                                for g in (ang.g, en.g))
        pa, pe = ang.prev_meas, en.prev_meas
        integrate = bool(integrate)
        p_plus, p_minus, d, c, int_a, int_e = k.dual_loop_step(
            q_d, q, e_d, e, volume_pair, ff_plus, ff_minus, float(dt), integrate,
            self._gains[0], ang.integral, ang.d_state, q if pa is None else pa, pa is not None,
            self._gains[1], en.integral, en.d_state, e if pe is None else pe, pe is not None,
            self.p_min_plus, self.p_min_minus, self.p_max_plus, self.p_max_minus,
        )
        for pid, integral, meas in ((ang, int_a, q), (en, int_e, None)):
            if pid.g.kd:
                pid.prev_meas = (meas if meas is not None else e / volume_pair).copy()
            if integrate and pid.g.ki:
                pid.integral = integral
        return PairCommand(p_plus, p_minus, d, c)

