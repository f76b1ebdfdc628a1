"""Commissioning's judgement: what the model expects of each muscle, and what a node's recording says.

Pure (numpy and the arm model, no bus, no clock): ``host.commission`` records, this decides. Why a model
pattern per muscle and not "the joint with the largest motion": a hanging arm couples its joints through
gravity -- when one U-joint tilts, the joints below swing back to keep their links hanging -- so one
muscle moves several joints, by amounts of the same order. The static model at the commissioning
pressures (``ArmModel.equilibrium_q``) predicts the whole 12-vector for each of the 24 muscles; the
measured motion is matched against all 24 patterns, and a node whose motion matches another muscle's
pattern is on that muscle's tube (or answers with that node's ID). The step is shorter than the arm's
settling time (~0.4 s), so the amount is checked loosely: within ``AMOUNT_RANGE`` of the static model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from host.model import N_AXES, N_MUSCLES, ArmModel

AMOUNT_RANGE = (0.1, 1.5)  # measured / static model displacement along the model's pattern
MATCH_MIN = 0.6  # cosine of measured and expected motion below this: not the expected pattern
MIN_MOTION_FRACTION = 0.1  # motion below this fraction of the model's: the joint did not move
SENSOR_DEAD_FRACTION = 0.2  # reading below this fraction of the target while the valve is open wide
INVERTED_KPA = -3.0  # a reading this far below 0 gauge: the sensor falls while the chamber fills
VALVE_OPEN = 0.3  # valve_cmd at or above this with no pressure to show for it: the valve is filling
SETTLE_TOLERANCE_KPA = 3.0  # pressure reached: within this of the target at the end of a step


DOUBLED_HEARTBEATS = 1.5  # heartbeats at this multiple of the nodes' median: two nodes send that ID


def listen_suspects(heartbeats: np.ndarray, e2e_errors: np.ndarray) -> tuple[list[int], list[int]]:
    """(silent, doubled) node numbers from what the bus said before any command: a node set to another's
    ID leaves its own silent and makes the other's heard twice -- its heartbeats at twice the rate and,
    where the two nodes' alive counters meet, counter errors. Why both signs: counters that happen to
    interleave cleanly give no E2E error, but the heartbeat count still doubles."""
    hb = np.asarray(heartbeats)
    heard = hb[hb > 0]
    median = float(np.median(heard)) if heard.size else 0.0
    silent = [int(i) + 1 for i in np.flatnonzero(hb == 0)]
    doubled = [int(i) + 1 for i in np.flatnonzero((hb > 0) & ((hb >= DOUBLED_HEARTBEATS * max(median, 1.0))
                                                               | (np.asarray(e2e_errors) > 0)))]
    if not silent:  # counter errors without a silent ID: a bad cable or a babbler, not a doubled ID
        doubled = [int(i) + 1 for i in np.flatnonzero(hb >= DOUBLED_HEARTBEATS * max(median, 1.0))]
    return silent, doubled


def axis_of(muscle: int) -> tuple[int, int, int]:
    """(joint j, axis a, sign) that muscle i drives (docs/CONVENTIONS.md: i = 4j + 2a + s)."""
    return muscle // 4, (muscle // 2) % 2, 1 if muscle % 2 == 0 else -1


def describe_axis(muscle: int) -> str:
    j, a, sign = axis_of(muscle)
    return f"joint {j} axis {a} {'+' if sign > 0 else '-'}"


def expected_motion(arm: ArmModel, base_kpa: np.ndarray, step_kpa: float) -> tuple[np.ndarray, np.ndarray]:
    """(q at the base pressures (12,), D (24, 12)): D[i] the static motion when muscle i alone goes from
    ``base_kpa[i]`` to ``step_kpa`` with every other muscle held at its ``base_kpa`` (24, kPa)."""
    p0 = np.asarray(base_kpa, dtype=float) * 1e3
    q0 = arm.equilibrium_q(p0)
    D = np.empty((N_MUSCLES, N_AXES))
    for i in range(N_MUSCLES):
        p = p0.copy()
        p[i] = step_kpa * 1e3
        D[i] = arm.equilibrium_q(p, q0) - q0
    return q0, D


def rise_time_s(t: np.ndarray, p: np.ndarray, p_from: float, p_to: float) -> float | None:
    """10 -> 90 % time of a step from ``p_from`` to ``p_to`` in the samples (t, p); None if not reached.
    Works for a fall as well (p_to < p_from)."""
    if t.size == 0:
        return None
    x = (np.asarray(p, float) - p_from) / (p_to - p_from)
    lo, hi = np.flatnonzero(x >= 0.1), np.flatnonzero(x >= 0.9)
    if lo.size == 0 or hi.size == 0:
        return None
    return float(t[hi[0]] - t[lo[0]])


def judge_identity(res: NodeResult, identity: tuple[int, int, int] | None, usual_firmware: str | None,
                   protocol: int) -> None:
    """The node's answer to HOST_IDENTIFY, (protocol, firmware major, minor) or None: the protocol must be
    the host's (the DBC's VERSION umarm-N); a firmware other than most nodes' is noted, not failed."""
    if identity is None:
        res.problems.append(f"no answer to HOST_IDENTIFY: firmware older than protocol umarm-{protocol}?")
        return
    proto, major, minor = identity
    res.protocol, res.firmware = proto, f"{major}.{minor}"
    if proto != protocol:
        res.problems.append(f"speaks protocol umarm-{proto}, the host's DBC is umarm-{protocol}: update its "
                            "firmware (or the host)")
    elif usual_firmware is not None and res.firmware != usual_firmware:
        res.notes.append(f"firmware {res.firmware}, most nodes run {usual_firmware}")


@dataclass
class NodeResult:
    """One node's row of the commissioning table (JSON-ready through ``as_dict``)."""

    node: int
    problems: list[str] = field(default_factory=list)
    heartbeats: int = 0
    state: str = "-"
    fault_flags: str = "-"
    protocol: int | None = None  # from NODE_IDENTITY_nn
    firmware: str | None = None
    offset_kpa: float | None = None
    base_kpa: float | None = None
    rise_s: float | None = None
    fall_s: float | None = None
    step_error_kpa: float | None = None
    motion_rad: float | None = None  # measured displacement along the model's pattern
    expected_rad: float | None = None
    matches: str | None = None  # what the motion looked like
    tested_motion: bool = False
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, object]:
        r = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in self.__dict__.items()}
        r["passed"] = self.passed
        return r


def judge_pressure_hold(res: NodeResult, target_kpa: float, reading_kpa: float, valve_cmd: float,
                        min_reading_kpa: float) -> str | None:
    """The node held at ``target_kpa`` (the pretension): its sensor and valve. Returns the cause of a
    failure (also appended to ``res.problems``) or None."""
    why = None
    if min_reading_kpa <= INVERTED_KPA:
        why = (f"pressure fell to {min_reading_kpa:.1f} kPa while commanded {target_kpa:g} kPa: sensor "
               "inverted?")
    elif reading_kpa < SENSOR_DEAD_FRACTION * target_kpa and valve_cmd >= VALVE_OPEN:
        why = (f"pressure stays at {reading_kpa:.1f} kPa while commanded {target_kpa:g} kPa with the valve "
               f"filling ({valve_cmd:+.2f}): sensor dead (or tube off the valve)?")
    elif abs(reading_kpa - target_kpa) > SETTLE_TOLERANCE_KPA:
        why = (f"pressure {reading_kpa:.1f} kPa, commanded {target_kpa:g} kPa (valve {valve_cmd:+.2f}): "
               "valve, supply or a leak?")
    if why:
        res.problems.append(why)
    return why


def judge_motion(res: NodeResult, dq: np.ndarray, D: np.ndarray) -> None:
    """Node ``res.node`` stepped its muscle; ``dq`` (12,) the measured joint motion, ``D`` the 24
    patterns (every muscle's is a candidate: the tube this node drives may be any of them)."""
    i = res.node - 1
    res.tested_motion = True
    d = D[i]
    norm_d = float(np.linalg.norm(d))
    amount = float(dq @ d) / norm_d  # displacement along the expected pattern, rad
    res.motion_rad, res.expected_rad = amount, norm_d
    norms = np.linalg.norm(D, axis=1) * max(float(np.linalg.norm(dq)), 1e-12)
    cos = D @ dq / norms
    best = int(np.argmax(cos))
    res.matches = f"{describe_axis(best)} (node {best + 1:02d}'s pattern, match {cos[best]:.2f})"
    moved = float(np.linalg.norm(dq))
    if moved < MIN_MOTION_FRACTION * norm_d:
        res.problems.append(f"no joint moved ({moved:.3f} rad, expected {norm_d:.3f} rad on "
                            f"{describe_axis(i)}): tube disconnected, blocked or leaking?")
        return
    if best != i and cos[best] >= MATCH_MIN and cos[best] > cos[i] + 0.05:
        a, b = sorted((res.node, best + 1))
        res.problems.append(f"node {res.node:02d} moves {describe_axis(best)}, expected {describe_axis(i)}: "
                            f"tubes of nodes {a:02d} and {b:02d} swapped (or their IDs)?")
        return
    if cos[i] < MATCH_MIN:
        res.problems.append(f"node {res.node:02d} moves the arm unlike any muscle (best "
                            f"{describe_axis(best)}, match {cos[best]:.2f}; expected {describe_axis(i)}, "
                            f"match {cos[i]:.2f})")
        return
    lo, hi = AMOUNT_RANGE
    if not lo * norm_d <= amount <= hi * norm_d:
        res.problems.append(f"{describe_axis(i)} moved {amount:.3f} rad, the model expects about "
                            f"{norm_d:.3f} rad ({lo:g}..{hi:g} x accepted): wrong muscle type or pressure?")
