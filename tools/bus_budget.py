"""CAN bus budget: worst-case frame lengths, bus load and worst-case response times (pure maths).

Response times follow Davis, Burns, Bril and Lukkien, "Controller Area Network (CAN) schedulability
analysis: Refuted, revisited and revised" (Real-Time Systems 35, 2007), Section 3.2: the original
(Tindell) analysis looked only at the first instance of a message in the busy period, which is optimistic
when a message's response time can exceed its period, so every instance q = 0..Q_m-1 of the level-m
busy period is examined:

    t_m     = B_m + sum_{k in hep(m)} ceil((t_m + J_k) / T_k) C_k               (busy period)
    Q_m     = ceil((t_m + J_m) / T_m)
    w_m(q)  = B_m + q C_m + sum_{k in hp(m)} ceil((w_m(q) + J_k + tau_bit) / T_k) C_k
    R_m(q)  = J_m + w_m(q) - q T_m + C_m,      R_m = max_q R_m(q)

B_m = max C_k over lower-priority k (a frame already on the wire cannot be pre-empted), C the worst-case
(fully bit-stuffed) transmission time, lower ID = higher priority. Sporadic messages enter with T = their
minimum inter-arrival time, which makes the result an upper bound for any legal sending pattern.
Deadlines are implicit (D = T).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dbc.frame_length import frame_bits

_EPS = 1e-9  # relative slack on ceil(): (t + J) / T that is an integer in exact arithmetic stays one


@dataclass(frozen=True)
class Frame:
    """One message as the analysis sees it; ``period_s`` is the minimum inter-arrival time if sporadic."""

    name: str
    frame_id: int
    dlc: int
    period_s: float
    jitter_s: float = 0.0
    sporadic: bool = False
    extended: bool = False

    @property
    def bits(self) -> int:
        return frame_bits(self.dlc, self.extended)


@dataclass(frozen=True)
class FrameResult:
    frame: Frame
    load: float
    wcrt_s: float  # math.inf when the busy period does not end (level-m utilisation >= 1)

    @property
    def frame_bits(self) -> int:
        return self.frame.bits

    @property
    def deadline_met(self) -> bool:
        return self.wcrt_s <= self.frame.period_s * (1 + _EPS)


@dataclass(frozen=True)
class BudgetResult:
    bitrate: float
    results: list[FrameResult]

    @property
    def total_load(self) -> float:
        return float(sum(r.load for r in self.results))

    @property
    def deadlines_met(self) -> bool:
        return all(r.deadline_met for r in self.results)


def _ceil(x: np.ndarray | float) -> np.ndarray:
    return np.ceil(np.asarray(x) - _EPS * np.maximum(1.0, np.abs(x)))


def _fixed_point(base: float, start: float, C: np.ndarray, T: np.ndarray, J_plus: np.ndarray,
                 limit: float) -> float:
    """Smallest x >= start with x = base + sum(ceil((x + J_plus) / T) * C), or inf beyond ``limit``.

    The recurrence is monotone in x, so iterating from below either converges or runs past ``limit``.
    """
    x = start
    while True:
        nxt = base + float(_ceil((x + J_plus) / T) @ C)
        if nxt > limit:
            return math.inf
        if nxt <= x * (1 + 1e-12):
            return nxt
        x = nxt


def analyse(frames: Sequence[Frame], bitrate: float) -> BudgetResult:
    """Load and WCRT of every frame on one bus at ``bitrate`` bit/s."""
    if bitrate <= 0:
        raise ValueError(f"bitrate must be positive, got {bitrate}")
    ids = [f.frame_id for f in frames]
    if len(set(ids)) != len(ids):
        raise ValueError("two frames share an ID; CAN arbitration needs unique IDs")
    order = sorted(range(len(frames)), key=lambda i: frames[i].frame_id)
    fs = [frames[i] for i in order]
    tau = 1.0 / bitrate
    C = np.array([f.bits * tau for f in fs])
    T = np.array([f.period_s for f in fs])
    J = np.array([f.jitter_s for f in fs])
    if np.any(T <= 0):
        bad = fs[int(np.argmax(T <= 0))]
        raise ValueError(f"frame {bad.name} has period {bad.period_s} s; expected > 0")
    # Blocking: longest lower-priority frame (suffix maximum, shifted by one).
    B = np.zeros(len(fs))
    if len(fs) > 1:
        B[:-1] = np.maximum.accumulate(C[::-1])[::-1][1:]
    limit = 1000.0 * float(T.max()) + float(J.max()) + 1.0
    results: dict[int, FrameResult] = {}
    for m, f in enumerate(fs):
        # Level-m busy period over hep(m) = hp(m) and m itself.
        t = _fixed_point(float(B[m]), float(C[m]), C[: m + 1], T[: m + 1], J[: m + 1], limit)
        wcrt = math.inf
        if not math.isinf(t):
            Q = max(int(_ceil((t + J[m]) / T[m])), 1)
            wcrt, w = 0.0, float(B[m])
            for q in range(Q):
                base = float(B[m] + q * C[m])
                w = _fixed_point(base, max(w, base), C[:m], T[:m], J[:m] + tau, limit)
                if math.isinf(w):
                    wcrt = math.inf
                    break
                wcrt = max(wcrt, float(J[m] + w - q * T[m] + C[m]))
        results[order[m]] = FrameResult(f, f.bits / (bitrate * f.period_s), float(wcrt))
    return BudgetResult(float(bitrate), [results[i] for i in range(len(frames))])


def highest_feasible_rate(
    frames_at: Callable[[float], Sequence[Frame]],
    bitrate: float,
    hi_hz: float = 100_000.0,
    tol_hz: float = 0.1,
) -> float:
    """Highest control rate (Hz) at which every deadline holds, by bisection (0.0 if none from 1 Hz).

    ``frames_at(rate)`` builds the frame set with the control-cycle messages at ``rate``. Feasibility is
    monotone in practice (more frequent frames only add interference); the returned rate is verified.
    """
    def ok(rate: float) -> bool:
        return analyse(frames_at(rate), bitrate).deadlines_met

    lo = 1.0
    if not ok(lo):
        return 0.0
    hi = hi_hz
    if ok(hi):
        return hi
    while hi - lo > tol_hz:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo
