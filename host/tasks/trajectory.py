"""Tip trajectories x_d(t): hold, point-to-point (minimum-jerk) and figure-8.

Pure functions of time so the controller, the tests and the benchmarks sample the same reference. A
trajectory is anchored at the tip position the arm starts from (``origin``) unless the task gives
absolute coordinates, because a hanging arm's start pose is only known once the pose stream arrives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def min_jerk(s: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk blend 0 -> 1 on s in [0, 1]: zero velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


@dataclass(frozen=True)
class Hold:
    """Hold one point; ``position`` None means 'where the tip is at start'; ``offset`` is added."""

    duration_s: float
    position: tuple[float, float, float] | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def sample(self, t: np.ndarray | float, origin: np.ndarray) -> np.ndarray:
        base = origin if self.position is None else np.asarray(self.position)
        target = np.asarray(base, float) + np.asarray(self.offset)
        t = np.asarray(t, float)
        return np.broadcast_to(target, (*t.shape, 3)).copy()


@dataclass(frozen=True)
class PointToPoint:
    """Waypoints reached at given times with minimum-jerk segments, starting from the start tip.

    ``relative`` waypoints are offsets from the start tip so one task file works for any start pose.
    """

    times_s: tuple[float, ...]
    points: tuple[tuple[float, float, float], ...]
    relative: bool = True
    hold_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1]) + self.hold_s

    def sample(self, t: np.ndarray | float, origin: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        pts = np.asarray(self.points, float)
        if self.relative:
            pts = pts + origin
        knots_t = np.concatenate([[0.0], np.asarray(self.times_s, float)])
        knots_x = np.vstack([origin[None, :], pts])
        tt = np.clip(t, 0.0, knots_t[-1])
        seg = np.clip(np.searchsorted(knots_t, tt, side="right") - 1, 0, len(knots_t) - 2)
        t0, t1 = knots_t[seg], knots_t[seg + 1]
        s = min_jerk((tt - t0) / np.maximum(t1 - t0, 1e-12))
        return knots_x[seg] + s[..., None] * (knots_x[seg + 1] - knots_x[seg])


@dataclass(frozen=True)
class Figure8:
    """The paper's figure-8: x = a sin(wt), y = b sin(2wt) in ``plane``, centred on the start tip.

    It passes through its centre at t = 0 with non-zero velocity, so ``lead_in_s`` ramps the amplitude
    in with a minimum-jerk envelope; otherwise the first cycle would ask for a velocity step.
    """

    amplitude_m: tuple[float, float]
    period_s: float
    cycles: float
    plane: str = "xy"
    center: tuple[float, float, float] | None = None
    center_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lead_in_s: float = 0.0
    settle_s: float = 0.0
    _axes: tuple[int, int] = field(init=False, repr=False, default=(0, 1))

    def __post_init__(self) -> None:
        object.__setattr__(self, "_axes", PLANES[self.plane])

    @property
    def duration_s(self) -> float:
        return self.settle_s + self.lead_in_s + self.cycles * self.period_s

    def sample(self, t: np.ndarray | float, origin: np.ndarray) -> np.ndarray:
        if isinstance(t, float | int):
            return self._sample_scalar(float(t), origin)
        t = np.asarray(t, float)
        c = self._center(origin)
        # Settle: blend from the start tip to the centre before the motion starts.
        settle = min_jerk(t / self.settle_s) if self.settle_s > 0 else np.ones_like(t)
        start = origin + settle[..., None] * (c - origin)
        tm = np.clip(t - self.settle_s, 0.0, self.lead_in_s + self.cycles * self.period_s)
        env = min_jerk(tm / self.lead_in_s) if self.lead_in_s > 0 else np.ones_like(tm)
        phase = 2.0 * np.pi * tm / self.period_s
        out = np.broadcast_to(start, (*t.shape, 3)).copy()
        a0, a1 = self._axes
        out[..., a0] += env * self.amplitude_m[0] * np.sin(phase)
        out[..., a1] += env * self.amplitude_m[1] * np.sin(2.0 * phase)
        return out

    def _center(self, origin: np.ndarray) -> np.ndarray:
        base = origin if self.center is None else np.asarray(self.center, float)
        return base + np.asarray(self.center_offset)

    def _sample_scalar(self, t: float, origin: np.ndarray) -> np.ndarray:
        """The per-cycle path: plain floats (numpy on 0-d arrays costs ~10x more per operation)."""
        c = self._center(origin)
        settle = min_jerk_scalar(t / self.settle_s) if self.settle_s > 0 else 1.0
        out = origin + settle * (c - origin)
        tm = min(max(t - self.settle_s, 0.0), self.lead_in_s + self.cycles * self.period_s)
        env = min_jerk_scalar(tm / self.lead_in_s) if self.lead_in_s > 0 else 1.0
        phase = 2.0 * math.pi * tm / self.period_s
        a0, a1 = self._axes
        out[a0] += env * self.amplitude_m[0] * math.sin(phase)
        out[a1] += env * self.amplitude_m[1] * math.sin(2.0 * phase)
        return out


def min_jerk_scalar(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


Trajectory = Hold | PointToPoint | Figure8
