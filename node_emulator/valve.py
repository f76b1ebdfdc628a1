"""Proportional 3/3 valve of every node: spool dynamics and the two orifices it meters.

Command u in [-1, 1]: +1 opens the supply->chamber orifice fully, -1 the chamber->atmosphere orifice,
0 closes both (zero-lap spool). The spool follows the command with a first-order lag, advanced once per
firmware tick (zero-order hold of the command, exact discretisation), and the open conductance is
proportional to the spool travel. Mass flow is linear in the spool position at a given chamber
pressure, which is what lets the bank time-average the spool over a plant step and evaluate the
orifice law once per step instead of once per tick.

Vectorised over the nodes; pure maths, no I/O.
"""

from __future__ import annotations

import numpy as np

from node_emulator.orifice import Orifices, conductance_si


class ValveBank:
    """Spool state and orifice parameters of N valves (one entry per node)."""

    def __init__(self, fill_c_l_s_bar: np.ndarray, exhaust_c_l_s_bar: np.ndarray, critical_ratio: np.ndarray,
                 time_constant_s: np.ndarray, tick_s: float, temperature_k: float) -> None:
        self.fill_c = conductance_si(fill_c_l_s_bar)
        self.exhaust_c = conductance_si(exhaust_c_l_s_bar)
        self.b = np.asarray(critical_ratio, dtype=float)
        n = self.fill_c.shape[0]
        self.n = n
        self.temperature_k = temperature_k
        self.flow_scale = np.ones(n)
        self._build_orifices()
        # Exact first-order step for one nominal tick: x += alpha (u - x).
        self.alpha = 1.0 - np.exp(-tick_s / np.asarray(time_constant_s, dtype=float))
        self.position = np.zeros(n)  # the spool (what the orifices see; its feedback sensor reads it)
        # The firmware's model of a healthy spool driven by the same commands: the valve-fault monitor
        # compares the feedback with it, so a healthy spool lagging a fast-changing command is no fault.
        self.expected = np.zeros(n)
        self.stuck = np.zeros(n, dtype=bool)  # bench-injected fault: the spool stops moving

    def _build_orifices(self) -> None:
        # Fill orifices are entries 0..n-1, exhaust orifices n..2n-1: one vectorised orifice call.
        scale = np.concatenate((self.flow_scale, self.flow_scale))
        self.orifices = Orifices(np.concatenate((self.fill_c, self.exhaust_c)) * scale,
                                 np.concatenate((self.b, self.b)), self.temperature_k)

    def set_flow_scale(self, scale: np.ndarray) -> None:
        """The valves as built: each node's sonic conductances times ``scale`` (n,). The firmware's flow
        schedule stays the datasheet's, as a real node's firmware is tuned to the catalogue value."""
        self.flow_scale = np.asarray(scale, dtype=float).copy()
        self._build_orifices()

    def tick(self, mask: np.ndarray | None, command: np.ndarray) -> None:
        """One tick of the spool on the nodes in ``mask`` (None = all)."""
        expected = self.expected + self.alpha * (command - self.expected)
        self.expected = expected if mask is None else np.where(mask, expected, self.expected)
        if self.stuck.any():
            moving = ~self.stuck if mask is None else mask & ~self.stuck
            self.position = np.where(moving, expected, self.position)
        else:
            self.position = self.expected

    def unit_flows(self, chamber_abs_pa: np.ndarray, supply_abs_pa: np.ndarray,
                   atmosphere_abs_pa: float) -> tuple[np.ndarray, np.ndarray]:
        """Mass flow (kg/s) into the chamber with the fill side fully open, and out with the exhaust open.

        The fill flow turns negative if the chamber is above the supply (no check valve).
        """
        n = self.n
        p1 = np.empty(2 * n)
        p2 = np.empty(2 * n)
        p1[:n] = supply_abs_pa
        p1[n:] = chamber_abs_pa
        p2[:n] = chamber_abs_pa
        p2[n:] = atmosphere_abs_pa
        m = self.orifices.mass_flow(p1, p2)
        return m[:n], m[n:]
