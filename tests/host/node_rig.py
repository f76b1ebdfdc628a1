"""A one-process node rig for the host tests: the 24 emulated valve nodes (the real NodeBank firmware) on a
python-can ``virtual`` bus, fixed-volume chambers, and a quasi-static arm sending mocap datagrams.

Runs in a background thread with its own bus handle, like a second ECU on the bus. Faults are injected
here, on the bench side (``silence``), never in the host.
"""

from __future__ import annotations

import contextlib
import threading
import time

import can
import numpy as np

from bench.node_coupling import bank_for_arm
from dbc.names import split_name
from host.model.arm import ArmModel
from host.pose_format import MocapFrame
from node_emulator.chamber import FixedVolumeChamber
from plant.mocap_udp import MocapSender


class NodeRig(threading.Thread):
    def __init__(
        self, channel: str, arm: ArmModel, pose_port: int, step_s: float = 0.002, pose_period_s: float = 0.01
    ) -> None:
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.bank = bank_for_arm(arm)  # the nodes clamp to this arm's per-muscle limits
        self.arm = arm
        q0, p0 = arm.default_state()
        volumes_ml = arm.muscle_volumes(q0) * 1e6
        cfg = self.bank.cfg
        self.chamber = FixedVolumeChamber(
            volumes_ml, 24, cfg.supply.temperature_k, cfg.supply.atmosphere_kpa_abs, p0_gauge_kpa=p0 / 1e3
        )
        self.q = q0.copy()
        self.sender = MocapSender(pose_port)
        self.step_s = step_s
        self.pose_period_s = pose_period_s
        self.silenced: set[int] = set()
        self.stop_event = threading.Event()
        self.seq = 0
        self.error: BaseException | None = None
        self.frames_from_host: list[can.Message] = []
        self.pose_enabled = True
        self.max_gap_s = 0.0

    def silence(self, nn: int) -> None:
        """Drop every frame node nn sends (a broken wire to that node)."""
        self.silenced.add(nn)

    def isolate(self, nn: int) -> None:
        """Cut node nn off the bus both ways (dropout, bus-off): its firmware runs on and its own
        watchdog holds, then vents -- the case the host's balanced stop is for."""
        self.bank.isolate(nn, True)

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # surfaced by the test
            self.error = exc

    def _run(self) -> None:
        bank, bus = self.bank, self.bus
        last = time.monotonic()
        next_pose = last
        while not self.stop_event.is_set():
            msg = bus.recv(timeout=self.step_s)
            while msg is not None:
                self.frames_from_host.append(msg)
                bank.receive(msg)
                msg = bus.recv(timeout=0.0)
            now = time.monotonic()
            self.max_gap_s = max(self.max_gap_s, now - last)  # how long this thread was kept from running
            dt = min(now - last, 0.005)
            last = now
            mdot = bank.advance(dt, self.chamber.gauge_pa)
            self.chamber.step(dt, mdot)
            for out in bank.drain():
                _kind, nn = split_name(bank.protocol.message(out.arbitration_id).name)
                if nn is not None and nn in self.silenced:
                    continue
                bus.send(out)
            if self.pose_enabled and now >= next_pose:
                next_pose = now + self.pose_period_s
                p = np.clip(self.chamber.gauge_pa, self.arm.p_min, self.arm.p_max)
                with contextlib.suppress(Exception):  # keep the last posture; the host is under test
                    self.q = self.arm.equilibrium_q(p, self.q, tol=1e-5, max_iter=8)
                self.seq += 1
                self.sender.send(
                    MocapFrame(
                        self.seq, int(now * 1e6), self.q, np.full(7, np.nan), np.full((7, 7), np.nan), flags=1
                    )
                )

    def close(self) -> None:
        self.stop_event.set()
        self.join(timeout=5.0)
        self.sender.close()
        self.bus.shutdown()
