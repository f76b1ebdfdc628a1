"""Pairs out of the control loop: a lost node's pair under ``hold-others``, a pair the residual monitor
isolated, and their return.

Why a pair and not a muscle: the two muscles of an axis pull against each other, so one vented muscle
beside a regulated one swings the joint; both leave the loop together and come back together. A pair of
a lost node keeps its last two commands for ``node_vent_s`` (the lost muscle may hold that long before
its own watchdog vents it), then both ramp down to the safe pressure over ``stop_ramp_s``
(``host.stop_sequence.balanced_targets``, the same ramp as the balanced stop). A pair the residual
monitor isolated is reachable, so it ramps down at once, and it never rejoins (a sensor does not heal).
A pair whose nodes are back and OPERATIONAL rejoins, blended from what it was sent to the controller's
output over the controller's ``ramp_s``, like the start-up; its integrators are held at zero while it
is out of the loop or rejoining.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dbc.names import NodeState
from host.controller.core import Controller
from host.stop_sequence import balanced_targets, pair_mask
from host.supervision import NodeSupervisor, SupervisionConfig


class PairIsolation:
    """What is out of the loop and since when; ``apply`` turns the controller's output into what is sent."""

    def __init__(self, supervision: SupervisionConfig, ramp_s: float, log: Callable[[str], None]) -> None:
        self.sc = supervision
        self.ramp_s = ramp_s
        self.log = log
        self.suspect: set[int] = set()  # pairs the residual monitor took out of the loop (for good)
        # pair r -> (time it was taken out, the pair's last two commands in Pa, how long they are held)
        self.isolated: dict[int, tuple[float, np.ndarray, float]] = {}
        self.rejoining: dict[int, tuple[float, np.ndarray]] = {}  # pair -> (rejoin time, targets then)

    @property
    def active(self) -> bool:
        """A pair is out of the loop or on its way back (the arm swings: no static balance holds)."""
        return bool(self.isolated or self.rejoining)

    def isolate_suspect(self, pair: int) -> None:
        self.suspect.add(pair)

    def apply(self, p_cmd: np.ndarray, t_s: float, last_cmd_pa: np.ndarray, sup: NodeSupervisor,
              ctl: Controller) -> np.ndarray:
        """The 24 targets to send at host time ``t_s`` given the controller's ``p_cmd`` (Pa) and what was
        sent last cycle (``last_cmd_pa``, NaN before the first); tells the controller what was sent."""
        lost = sup.lost & sup.required
        if not lost.any() and not self.isolated and not self.rejoining and not self.suspect:
            return p_cmd  # the common case: every pair in the loop, nothing to hold or blend
        sc = self.sc
        lost_pairs = pair_mask(lost)[0::2]
        last = np.where(np.isnan(last_cmd_pa), ctl.p_safe, last_cmd_pa)
        for r in np.flatnonzero(lost_pairs):
            if int(r) not in self.isolated:
                self.rejoining.pop(int(r), None)
                self.isolated[int(r)] = (t_s, last[2 * r:2 * r + 2].copy(), sc.node_vent_s)
                self.log(f"isolate   pair {r}: VALVE_{2 * r + 1:02d}/VALVE_{2 * r + 2:02d} held "
                         f"{sc.node_vent_s:g} s, then vented over {sc.stop_ramp_s:g} s")
        for r in sorted(self.suspect - set(self.isolated)):  # reachable nodes: vented at once
            self.rejoining.pop(r, None)
            self.isolated[r] = (t_s, last[2 * r:2 * r + 2].copy(), 0.0)
        for r in list(self.isolated):
            k = slice(2 * r, 2 * r + 2)
            if (r not in self.suspect and not lost_pairs[r]
                    and (sup.state[k] == NodeState.OPERATIONAL).all()):
                del self.isolated[r]
                self.rejoining[r] = (t_s, last_cmd_pa[k].copy())
                self.log(f"rejoin    pair {r}: both nodes OPERATIONAL again")
        if not self.isolated and not self.rejoining:
            return p_cmd
        p = p_cmd.copy()
        for r, (t0, p_last, vent_s) in self.isolated.items():
            k = slice(2 * r, 2 * r + 2)
            p[k] = balanced_targets(p_last, ctl.p_safe[k], np.ones(2, bool), t_s - t0, vent_s,
                                    sc.stop_ramp_s, ctl.p_lo[k], ctl.p_hi[k])
        ramp_s = self.ramp_s
        for r, (t0, p_from) in list(self.rejoining.items()):
            k = slice(2 * r, 2 * r + 2)
            s = 1.0 if ramp_s <= 0 else min(1.0, (t_s - t0) / ramp_s)
            p[k] = np.clip(p_from + s * (p_cmd[k] - p_from), ctl.p_lo[k], ctl.p_hi[k])
            if s >= 1.0:
                del self.rejoining[r]
        ctl.loops.reset_pairs(np.array(sorted(set(self.isolated) | set(self.rejoining)), int))
        ctl.commanded(p)
        return p
