"""Model-based fault detection (analytical redundancy): the pose predicts each pair's pressures.

Why: a valve node regulates its chamber on its own pressure sensor, trips on overpressure with the same
sensor, and reports that sensor to the host. A sensor that reads low therefore over-inflates its
chamber while every figure the node sends looks right. The host has information the node has not: the
measured joint angles (mocap) and the arm model. At rest, and slowly moving, the arm is in static
equilibrium, so at the measured q the leading pressure of a pair fixes what its trailing pressure must
be (``ArmModel.trailing_pressures``: actuator torque + gravity = 0, the controller's own torque
balance). The residual of pair r is

    d_r = p_trail,measured - p_trail,predicted(q_measured, p_lead,measured)      (kPa)

A node whose sensor reads b off moves d_r by about -b (the leading node) or +b (the trailing node): its
chamber holds the target minus b while the host sees the target. The sign says which pair of
explanations holds, never which of the two: ``d_r > 0`` is "the leading sensor reads low (its chamber
over-inflated) or the trailing one reads high", ``d_r < 0`` the mirror. The static balance cannot tell
them apart (both give the same measured q and pressures). The onset can: a bias appears as a step of
the sensor reading away from its node's target, which the node then regulates away within a few
cycles, so the node whose reading jumped the consistent way when the residual rose is named; a slow
drift leaves no such mark, and the report then names both nodes.

Robustness during motion: the residual ignores the arm's inertia and damping. Nominal runs (hold,
steps, figure-8 with compliance profile switches) stay within 10.4 kPa filtered; the monitor low-passes
d_r (``filter_s``) and runs a two-sided CUSUM with an allowance above that (``allowance_kpa``) and a
decision level in kPa*s (``decision_kpa_s``), so a large residual is found in a few cycles and a brief
excursion never adds up. A stuck valve or a leak with truthful sensors leaves a static balance intact
(the measured pressures are the true ones); one that moves the arm is found, and told from a sensor
bias by its node's reading sinking away from its target and staying ("air path", docs/hil.md).

Pure maths, no I/O, no clock: the caller hands in the cycle's time (the event loop's, host.app).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.model.arm import LEADING_MUSCLES, TRAILING_MUSCLES, ArmModel

# "report": findings are logged and counted (events.log, summary.json) and nothing is done -- how a
# detector is commissioned on a new arm, whose own model error it has not been shown yet
POLICIES = ("stop", "isolate", "report")
ONSET_WINDOW_S = 0.1  # a bias's reading step is regulated away by its node within this (a few cycles)
N_PAIRS = 12


@dataclass(frozen=True)
class ResidualConfig:
    enabled: bool = True
    policy: str = "stop"  # "stop": safe stop of the arm; "isolate": the pair out of the loop, vented;
    # "report": logged only (see POLICIES)
    filter_s: float = 0.03  # first-order low-pass of d_r (one bad sample never reaches the allowance)
    # CUSUM k: above what motion and model error give (nominal runs <= 10.4 kPa filtered) and above a
    # 15 kPa bias (up to 17.9 kPa in bench/scenarios/hil/sensor_bias_drift.toml), the detection floor
    allowance_kpa: float = 20.0
    decision_kpa_s: float = 0.2  # CUSUM h: accumulated excess that decides
    # look-back before the residual exceeded the allowance: a step (bias) rose from near zero within it, a
    # ramp (drift) did not; the node is named from its tracking error over it
    onset_s: float = 1.0


@dataclass(frozen=True)
class ResidualFault:
    """One pair found inconsistent with the model; what the log, the summary and the stop name."""

    t_s: float  # host time of the deciding cycle
    cycle: int  # monitor cycle of the decision
    pair: int  # r: axis q[r], muscles 2r (leading) and 2r+1 (trailing)
    residual_kpa: float  # filtered d_r when decided
    onset_cycles: int  # cycles from the CUSUM leaving zero to the decision
    kind: str  # "sensor bias" | "sensor drift" | "air path" (a chamber that cannot hold its target)
    suspect: int | None  # node number named, None when the signature cannot tell the two apart
    reads: str  # "low" | "high": how the suspect's sensor reads (the leading node's, if none is named)

    @property
    def nodes(self) -> tuple[int, int]:
        return 2 * self.pair + 1, 2 * self.pair + 2

    @property
    def cause(self) -> str:
        """One line naming the node(s) and the likely cause."""
        lead, trail = self.nodes
        size = f"residual {self.residual_kpa:+.0f} kPa when decided"
        if self.kind == "air path":
            where = "below" if self.reads == "low" else "above"
            return (f"VALVE_{self.suspect:02d} air path: its chamber stays {where} its target, the sensor "
                    f"agrees (leak, valve or supply; {size})")
        if self.suspect is not None:
            return f"VALVE_{self.suspect:02d} {self.kind}: sensor reads {self.reads} ({size})"
        a, b = ("low", "high") if self.residual_kpa > 0 else ("high", "low")
        return (f"VALVE_{lead:02d}/VALVE_{trail:02d} {self.kind}: VALVE_{lead:02d} reads {a} or "
                f"VALVE_{trail:02d} reads {b}, the balance cannot tell which ({size})")

    def as_dict(self) -> dict[str, object]:
        return {"t_s": round(self.t_s, 6), "pair": self.pair, "nodes": list(self.nodes),
                "suspect": self.suspect, "kind": self.kind, "reads": self.reads,
                "residual_kpa": round(self.residual_kpa, 1), "onset_cycles": self.onset_cycles,
                "cause": self.cause}


class ResidualMonitor:
    """Per cycle: the twelve pair residuals, their CUSUMs, and the pairs newly found faulty."""

    def __init__(self, arm: ArmModel, cfg: ResidualConfig, period_s: float, gravity: bool = True) -> None:
        self.arm, self.cfg, self.dt, self.gravity = arm, cfg, float(period_s), gravity
        self.alpha = 1.0 if cfg.filter_s <= 0 else self.dt / (cfg.filter_s + self.dt)
        self.n_onset = max(1, round(cfg.onset_s / self.dt))
        self.n_hist = 2 * self.n_onset + 1  # the look-back plus as long again for the CUSUM to decide
        self.cycle = 0
        self.raw = np.zeros(N_PAIRS)  # d_r this cycle, kPa
        self.filtered = np.zeros(N_PAIRS)
        self.s_pos = np.zeros(N_PAIRS)  # CUSUM of filtered - k (kPa s)
        self.s_neg = np.zeros(N_PAIRS)  # CUSUM of -filtered - k
        self.started = np.full(N_PAIRS, -1, np.int64)  # cycle the active CUSUM left zero
        self.faulted = np.zeros(N_PAIRS, bool)  # latched: a pair is reported once
        self.peak = np.zeros(N_PAIRS)  # largest |filtered| seen, kPa (the summary's figure)
        self._hist = np.zeros((self.n_hist, N_PAIRS))  # filtered d_r, ring indexed by cycle
        self._track = np.zeros((self.n_hist, 24))  # measured - commanded per muscle, kPa, ring
        self.faults: list[ResidualFault] = []

    def predicted(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(24,) Pa: the measured leading pressures and the trailing ones that hold q (the model)."""
        arm = self.arm
        qc = np.minimum(np.maximum(q, arm.q_min), arm.q_max)
        return arm.fused.reference_terms(qc, np.ascontiguousarray(p[LEADING_MUSCLES]), self.gravity)[0]

    def update(self, t_s: float, q: np.ndarray, p: np.ndarray, p_cmd: np.ndarray,
               usable: np.ndarray) -> list[ResidualFault]:
        """One cycle: ``q`` measured (12,), ``p`` measured (24,) Pa, ``p_cmd`` the targets the nodes were
        last sent (24,) Pa (NaN before the first), ``usable`` (24,) bool (heard this cycle and trusted).
        Returns the pairs found faulty in this cycle (each pair once)."""
        cfg, k = self.cfg, self.cycle
        self.cycle += 1
        slot = k % self.n_hist
        pair_ok = np.asarray(usable, bool).reshape(N_PAIRS, 2).all(axis=1) & ~self.faulted
        if not np.isfinite(q).all() or not pair_ok.any():
            self._reset(~self.faulted)
            return []
        p_use = np.where(np.isfinite(p), p, 0.0)
        d = (p_use[TRAILING_MUSCLES] - self.predicted(q, p_use)[TRAILING_MUSCLES]) / 1e3
        # the pair index r = 2j + a; LEADING_MUSCLES lists muscles 4j + 2a, i.e. 2r, in order r
        self.raw = np.where(pair_ok, d, 0.0)
        track = np.where(np.isfinite(p_cmd), p_use - p_cmd, 0.0) / 1e3
        self._track[slot] = np.where(np.repeat(pair_ok, 2), track, 0.0)
        f = self.filtered + self.alpha * (self.raw - self.filtered)
        self.filtered = np.where(pair_ok, f, 0.0)
        self.peak = np.maximum(self.peak, np.abs(self.filtered))
        self._hist[slot] = self.filtered
        was_zero = (self.s_pos <= 0) & (self.s_neg <= 0)
        k_a, dt = cfg.allowance_kpa, self.dt
        self.s_pos = np.where(pair_ok, np.maximum(0.0, self.s_pos + (self.filtered - k_a) * dt), 0.0)
        self.s_neg = np.where(pair_ok, np.maximum(0.0, self.s_neg + (-self.filtered - k_a) * dt), 0.0)
        active = (self.s_pos > 0) | (self.s_neg > 0)
        self.started = np.where(active & was_zero, k, np.where(active, self.started, -1))
        hit = pair_ok & (np.maximum(self.s_pos, self.s_neg) >= cfg.decision_kpa_s)
        out = [self._classify(t_s, k, int(r)) for r in np.flatnonzero(hit)]
        self.faulted |= hit
        self.faults += out
        return out

    def _reset(self, pairs: np.ndarray) -> None:
        for a in (self.raw, self.filtered, self.s_pos, self.s_neg):
            a[pairs] = 0.0
        self.started[pairs] = -1

    def _classify(self, t_s: float, k: int, r: int) -> ResidualFault:
        """Bias or drift from how the residual rose; the node from the onset of the tracking errors.

        The look-back is the ``onset_s`` before the CUSUM left zero up to now (cycles before the run
        count as zero): a bias's residual was near zero in it (below a quarter of its level now), a
        drift's was already most of the way there."""
        d = float(self.filtered[r])
        start = int(self.started[r]) if self.started[r] >= 0 else k
        first = max(start - self.n_onset, k - self.n_hist + 1, 0)
        cycles = np.arange(first, k + 1) % self.n_hist
        before = np.abs(self._hist[cycles, r]).min() if start - self.n_onset >= 0 else 0.0
        kind = "sensor bias" if before <= 0.25 * abs(d) else "sensor drift"
        # d > 0: the leading sensor reads low (its reading dropped below its target at the onset) or the
        # trailing one reads high (its reading rose above its target); d < 0 the mirror
        sign = 1.0 if d > 0 else -1.0
        # the onset: the last cycle of the look-back with the residual below a quarter of its level. A
        # bias is a step of one node's reading away from its target: the largest one-cycle jump of its
        # tracking error, in the direction the sign of d says, from the look-back's start to
        # ONSET_WINDOW_S past the onset (later jumps are motion). Jumps, not the errors themselves: a
        # node's steady tracking offset (10 kPa while holding) summed over the window named the other
        # node of the pair for +25..+40 kPa biases on a leading node.
        low = np.flatnonzero(np.abs(self._hist[cycles, r]) < 0.25 * abs(d))
        i0 = int(low[-1]) + 1 if low.size else 0
        n_ev = max(2, round(ONSET_WINDOW_S / self.dt))
        # tracking errors signed so that the fault's direction is positive for either node
        track = self._track[cycles][:, 2 * r:2 * r + 2] * np.array([-sign, sign])
        jumps = np.diff(track[:i0 + n_ev], axis=0) if min(len(track), i0 + n_ev) > 1 else np.zeros((1, 2))
        lead_j, trail_j = (float(x) for x in np.maximum(0.0, jumps.max(axis=0)))
        suspect: int | None = None
        reads = "low" if d > 0 else "high"
        if kind == "sensor bias" and max(lead_j, trail_j) >= 2.0 * min(lead_j, trail_j):
            side = 0 if lead_j >= trail_j else 1
            suspect = 2 * r + 1 + side
            if side:
                reads = "high" if d > 0 else "low"
            # A bias is regulated away by its node (its reading back on target within a few cycles);
            # a chamber that cannot hold its target (a leak passing more air than the valve fills, a
            # valve that does not open, the supply) drifts away from it over several cycles and stays:
            # no one-cycle step of the size of the excursion, and still near its largest at the decision.
            own = track[:, side] - track[:max(1, i0 - 2), side].mean()  # from its level before the onset
            excursion, now = float(own.max()), float(own[-3:].mean())
            if (now >= max(self.cfg.allowance_kpa, 0.75 * excursion)
                    and max(lead_j, trail_j) < 0.5 * excursion):
                kind = "air path"
        onset = int(k - self.started[r]) if self.started[r] >= 0 else 0
        return ResidualFault(t_s, k, r, d, onset, kind, suspect, reads)

    def summary(self) -> dict[str, object]:
        c = self.cfg
        return {"enabled": c.enabled, "policy": c.policy, "allowance_kpa": c.allowance_kpa,
                "decision_kpa_s": c.decision_kpa_s, "filter_s": self.cfg.filter_s,
                "cycles": self.cycle, "peak_kpa": [round(float(x), 1) for x in self.peak],
                "faults": [f.as_dict() for f in self.faults]}
