"""bench.cosim.SimBus.recv: its shortcut for the Notifier's ``recv(0)`` returns what ``BusABC.recv`` does.

The lock-step host reads every frame through ``SimBus.recv(0)``; the shortcut skips BusABC's wall-clock
reads and retry loop. It must hand back the frames in delivery order, keep the eventfd count in step
(the loop watches it), hand back a frame without data bytes too, and leave filtered receives to
BusABC.
"""

from __future__ import annotations

import can

from bench.cosim import CoSim
from bench.runner import EmulatedArm


def _frames() -> list[can.Message]:
    return [can.Message(arbitration_id=0x181 + k, data=bytes([k, 1, 2, 3]), dlc=4) for k in range(3)]


def _reference(bus: can.BusABC, timeout: float = 0.0) -> can.Message | None:
    return can.BusABC.recv(bus, timeout)


def test_recv_matches_busabc() -> None:
    world = CoSim(EmulatedArm("baseline", with_mocap=False))
    try:
        bus = world.bus
        for recv in (bus.recv, lambda t: _reference(bus, t)):
            for m in _frames():
                bus.deliver(m)
            bus.deliver(can.Message(arbitration_id=0x200, data=b"", dlc=0))
            got = [recv(0) for _ in range(4)]
            assert [m.arbitration_id for m in got] == [0x181, 0x182, 0x183, 0x200]
            assert bus.pending == 0
            assert recv(0) is None
        bus.set_filters([{"can_id": 0x182, "can_mask": 0x7FF}])
        for m in _frames():
            bus.deliver(m)
        # BusABC.recv(0): one frame looked at per call, 0x181 dropped by the filter
        assert bus.recv(0) is None and bus.recv(0).arbitration_id == 0x182
    finally:
        world.close()
