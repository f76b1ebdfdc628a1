"""Balanced pressure profiles for stopping (go-safe) or isolating (hold-others) a pair whose node is lost.

Why: an unreachable node keeps regulating its last target until its own watchdog vents it
(``safe_after_s``, 0.5 s on the shipped nodes). Venting its antagonist at once unbalances the pair: the
joint swings to its limit. The host cannot measure the lost muscle, so its last commanded pressure is the
best estimate of what that muscle holds; the profile therefore

- keeps both muscles of a lost pair at their last commands for ``vent_s`` (the node's watchdog vent
  time, counted from when the host noticed the loss, so the node has already started venting by the
  end of it), then ramps both down to the safe pressure over ``ramp_s``;
- ramps every other pair (go-safe) down together over ``ramp_s`` from the start.

Every ramp is p(t) = p_safe + s(t) (p_last - p_safe) with one s per pair, s falling from 1 to 0, so a
pair's pressure difference only shrinks, and p stays between two in-limit values, i.e. within the limits.

Pure functions of time (no bus, no clock) so the unit tests drive them directly; ``host.app`` sends them.
"""

from __future__ import annotations

import numpy as np

N_PAIRS = 12


def pair_mask(muscles: np.ndarray) -> np.ndarray:
    """(24,) bool: True for both muscles of every pair that contains a True muscle (pair r = 2r, 2r+1)."""
    pairs = np.asarray(muscles, bool).reshape(N_PAIRS, 2).any(axis=1)
    return np.repeat(pairs, 2)


def ramp_scale(t_s: float | np.ndarray, start_s: float | np.ndarray, ramp_s: float) -> np.ndarray:
    """1 until ``start_s``, then linearly to 0 over ``ramp_s`` (a step when ``ramp_s`` is 0, or below a
    nanosecond, where t / ramp_s would overflow)."""
    t = np.asarray(t_s, float) - np.asarray(start_s, float)
    if ramp_s <= 1e-9:
        return np.where(t < 0.0, 1.0, 0.0)
    return np.clip(1.0 - t / ramp_s, 0.0, 1.0)


def balanced_targets(
    p_last: np.ndarray,
    p_safe: np.ndarray,
    lost_pairs: np.ndarray,
    t_s: float,
    vent_s: float,
    ramp_s: float,
    p_lo: np.ndarray,
    p_hi: np.ndarray,
) -> np.ndarray:
    """24 targets (Pa) ``t_s`` seconds into a balanced stop.

    ``p_last``: the last commanded pressures; ``lost_pairs``: (24,) bool from :func:`pair_mask` (both
    muscles of a pair with a lost node). Lost pairs hold for ``vent_s`` then ramp; the others ramp at once.
    """
    p_last = np.clip(np.asarray(p_last, float), p_lo, p_hi)
    p_safe = np.clip(np.asarray(p_safe, float), p_lo, p_hi)
    start = np.where(np.asarray(lost_pairs, bool), vent_s, 0.0)
    s = ramp_scale(t_s, start, ramp_s)
    return np.clip(p_safe + s * (p_last - p_safe), p_lo, p_hi)


def stop_duration_s(any_lost: bool, vent_s: float, ramp_s: float) -> float:
    """How long a balanced stop runs before every target is at the safe pressure."""
    return (vent_s if any_lost else 0.0) + ramp_s
