"""Glue between a running plant and the mocap datagrams: offer the true state, send what is due.

Call ``after_step()`` after every plant step. Poses are only read from MuJoCo when a mocap sample is
due (120 Hz against a 500 Hz plant), so publishing costs almost nothing per step. Timestamps are the
plant's simulated time; in a real-time run that clock is paced to the wall clock (``plant.pacing``).
"""

from __future__ import annotations

from host.pose_format import MocapFrame
from plant.arm_plant import ArmPlant
from plant.mocap_emulation import MocapConfig, MocapEmulator
from plant.mocap_udp import MocapSender


class MocapStream:
    def __init__(self, plant: ArmPlant, sender: MocapSender | None,
                 config: MocapConfig | None = None) -> None:
        self.plant = plant
        self.sender = sender
        self.emulator = MocapEmulator(config)
        self.delivered: list[MocapFrame] = []  # filled only when there is no sender (in-process use)

    def after_step(self) -> None:
        p = self.plant
        t = p.time
        if self.emulator.sample_due(t):
            self.emulator.offer(t, p.data.qpos, p.tip_pose(), p.link_poses())
        for frame in self.emulator.due(t):
            if self.sender is None:
                self.delivered.append(frame)
            else:
                self.sender.send(frame)
