"""Lock-step co-simulation: the unchanged host program and the emulated arm on one loop in virtual time.

``CoSim`` is the world behind ``bench.virtual_time.VirtualTimeLoop``. Whenever the host's event loop
would wait, the loop asks ``CoSim.advance(now, limit)`` to move the emulated arm (plant, 24 node
firmwares, wire model, faults, mocap emulation) forward; it stops exactly at the next host timer, or
earlier at the first instant the wire delivers a frame to the host side or a mocap sample is released.
The host then handles that frame or datagram through its ordinary asyncio code at that simulated instant.
Nothing in ``host/`` changes or knows: it gets

- ``SimBus``, a python-can bus. Frames it is handed enter the wire model at the loop's time plus the
  modelled host transmit delay (below); frames the wire delivers wait in its inbox and are announced
  on an eventfd, so python-can's ``Notifier`` watches it with ``loop.add_reader`` as it watches a
  socketcan bus;
- a ``PoseSource`` on one end of an in-process datagram socket pair; the runner writes each mocap
  frame, encoded in the versioned datagram format, into the other end at its delivery instant, so the
  host's own datagram endpoint and parser read it.

The host's compute time is modelled, not zero: the frames of one send instant (a control cycle) reach
the wire ``tx_delay_s`` + U(-``tx_jitter_s``, ``tx_jitter_s``) after the loop time at which they were
sent (seeded from the scenario), so the bus sees a real cycle's timing. A ``host_stall`` fault takes
the host off its core for ``duration_s`` from ``start_s`` (garbage collection, page faults, another
process): frames and datagrams arriving meanwhile wait in its buffers, timers due meanwhile fire late.

Determinism: the loop's clock is integer nanoseconds, every random draw is seeded, the world advances
the same way for the same inputs, so a run is a pure function of (arm, task, scenario, seed): two runs
give the same CAN trace bytes and the same state log.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from bench.runner import EmulatedArm
from bench.virtual_time import VirtualTimeError
from host.pose_format import encode
from host.pose_source import PoseSource

IDLE_LIMIT_S = 60.0  # the loop waits with no timer at all for longer than this: give up (a hung host)


@dataclass(frozen=True)
class HostStall:
    start_s: float
    duration_s: float

    @property
    def start_ns(self) -> int:
        return round(self.start_s * 1e9)

    @property
    def end_ns(self) -> int:
        return round((self.start_s + self.duration_s) * 1e9)


@dataclass(frozen=True)
class HostRefusal:
    """A window in which the host's bus refuses its frames: each send raises with ``probability``
    (``host_tx_failure``), or every send raises and nothing is delivered (``bus_off``)."""

    start_s: float
    duration_s: float
    bus_off: bool = False
    probability: float = 1.0
    mode: str = "raise"  # raise | queue_full
    index: int = 0  # the fault's position in the scenario (its random stream)

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s


@dataclass(frozen=True)
class HostTiming:
    """The simulated host platform. Default delay: the real host's read-to-send time, measured p50
    (``umarm host`` on this machine, docs/hil.md)."""

    tx_delay_s: float = 0.0008
    tx_jitter_s: float = 0.0002
    stalls: tuple[HostStall, ...] = field(default_factory=tuple)
    refusals: tuple[HostRefusal, ...] = field(default_factory=tuple)


class SimBus(can.BusABC):
    """The host's bus handle in a lock-step run (see the module docstring)."""

    def __init__(self, world: CoSim, channel: str = "cosim", **kwargs: Any) -> None:
        self._world = world
        self._inbox: deque[can.Message] = deque()
        self._fd = os.eventfd(0, os.EFD_NONBLOCK | os.EFD_SEMAPHORE | os.EFD_CLOEXEC)
        self.channel_info = f"lock-step wire model ({channel})"
        self.accepting = True  # False once the host has stopped: deliveries are dropped (and counted)
        self.dropped_after_stop = 0
        self.dropped_bus_off = 0  # delivered while the host's controller was bus-off (never received)
        super().__init__(channel=channel, **kwargs)

    def fileno(self) -> int:
        return self._fd

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._world.refuse_or_pass(msg)  # raises as python-can's interfaces do on a refused frame
        # a copy: the host stamps its own for the trace after the send
        self._world.from_host(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                          is_extended_id=msg.is_extended_id, dlc=msg.dlc, is_rx=False))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """``BusABC.recv(0)`` without its wall-clock reads and retry loop, for the Notifier's call on
        every frame (no filters set): the next frame. Anything else goes through ``BusABC.recv``."""
        if timeout != 0 or self._filters is not None or not self._inbox:
            return super().recv(timeout)
        return self._recv_internal(0.0)[0]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._inbox:
            return None, False
        with contextlib.suppress(BlockingIOError):
            os.eventfd_read(self._fd)
        return self._inbox.popleft(), False

    def deliver(self, msg: can.Message) -> None:
        if not self.accepting:
            self.dropped_after_stop += 1
            return
        if self._world.host_bus_off():
            self.dropped_bus_off += 1
            return
        msg.is_rx = True
        msg.channel = None
        self._inbox.append(msg)
        os.eventfd_write(self._fd, 1)

    @property
    def pending(self) -> int:
        return len(self._inbox)

    def shutdown(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        super().shutdown()


class CoSim:
    """The world of a lock-step run: ``advance`` for the virtual-time loop, the host's bus and pose."""

    def __init__(self, arm: EmulatedArm, timing: HostTiming | None = None, seed: int = 0) -> None:
        self.arm = arm
        self.timing = timing or HostTiming()
        self.bus = SimBus(self)
        self._pose_tx, pose_rx = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._pose_tx.setblocking(False)
        self.pose = PoseSource(sock=pose_rx)
        self._rng = np.random.default_rng([seed, 0x7E57])
        self._now_ns = 0
        self._send_at_ns = -1
        self._send_t = 0.0
        self._stalls = sorted(self.timing.stalls, key=lambda s: s.start_s)
        self.stalls_applied: list[dict[str, float]] = []
        self._refusals = self.timing.refusals
        self._refusal_rng = {r.index: np.random.default_rng([seed, 0x7E58, r.index]) for r in self._refusals}
        self.refused: dict[str, int] = {}  # frames the host's bus refused, by mode (bus_off, raise, ...)
        self._t_now = 0.0  # the world's instant while it runs (deliveries happen inside _run)
        self.host_frames = 0  # frames the host handed to the bus
        self.late_host_frames = 0  # frames handed in before the wire's time (never expected)
        self.frames_to_host = 0  # frames the wire delivered to the host's side
        self.mocap_frames = 0
        self.pose_overflow = 0

    # -- the host's side ------------------------------------------------------------------------------
    def from_host(self, msg: can.Message) -> None:
        """A frame the host sent at the loop's current time: onto the wire after the transmit delay."""
        if self._now_ns != self._send_at_ns:  # a new send instant (a cycle): draw its delay
            self._send_at_ns = self._now_ns
            tm = self.timing
            jitter = self._rng.uniform(-tm.tx_jitter_s, tm.tx_jitter_s) if tm.tx_jitter_s > 0 else 0.0
            self._send_t = self._now_ns * 1e-9 + max(tm.tx_delay_s + jitter, 0.0)
        t = self._send_t
        if t < self.arm.now:
            self.late_host_frames += 1
            t = self.arm.now
        self.host_frames += 1
        self.arm.from_host(msg, t)

    def refuse_or_pass(self, msg: can.Message) -> None:
        """Raise as a real interface would where a host_tx_failure or host_bus_off refuses ``msg`` now."""
        t = self._now_ns * 1e-9
        for r in self._refusals:
            if not r.active(t):
                continue
            kind = "bus_off" if r.bus_off else r.mode
            rng = self._refusal_rng[r.index]
            if not r.bus_off and r.probability < 1.0 and rng.random() >= r.probability:
                continue
            self.refused[kind] = self.refused.get(kind, 0) + 1
            text = {"bus_off": "controller is bus-off (ENETDOWN)",
                    "queue_full": "transmit queue full (ENOBUFS)"}.get(kind, "transmit failed")
            raise can.CanOperationError(f"0x{msg.arbitration_id:03X}: {text}")

    def host_bus_off(self) -> bool:
        """The host's controller is bus-off at the world's current instant: nothing reaches it."""
        t = self._t_now
        return any(r.bus_off and r.active(t) for r in self._refusals)

    def stop_delivering(self) -> None:
        """The host has stopped: what the wire delivers from now on is dropped (counted)."""
        self.bus.accepting = False

    # -- the world for the virtual-time loop ------------------------------------------------------------
    def advance(self, now_ns: int, limit_ns: int | None) -> int:
        self._now_ns = now_ns
        if limit_ns is None:
            limit_ns = now_ns + round(IDLE_LIMIT_S * 1e9)
            reached = self._run(now_ns, limit_ns)
            if reached >= limit_ns:
                raise VirtualTimeError(f"virtual time: the host waited {IDLE_LIMIT_S:g} s with no timer and "
                                       "nothing arrived (a hung host)")
            return self._set(reached)
        while self._stalls and self._stalls[0].start_ns <= limit_ns:
            stall = self._stalls[0]
            if now_ns < stall.start_ns:
                reached = self._run(now_ns, stall.start_ns)
                if reached < stall.start_ns:
                    return self._set(reached)
                now_ns = reached
            # The host is off its core until the stall ends: the world runs on, nothing is handled.
            self._stalls.pop(0)
            end = max(stall.end_ns, now_ns)
            self._run(now_ns, end, stop_on_release=False)
            self.stalls_applied.append({"at_s": now_ns * 1e-9, "duration_s": (end - now_ns) * 1e-9})
            return self._set(end)
        return self._set(self._run(now_ns, limit_ns))

    def run_for(self, seconds: float) -> None:
        """Advance the world with no host (after it stopped: what the nodes do on their own)."""
        self._set(self._run(self._now_ns, self._now_ns + round(seconds * 1e9), stop_on_release=False))

    def _set(self, t_ns: int) -> int:
        self._now_ns = t_ns
        return t_ns

    def _run(self, now_ns: int, limit_ns: int, stop_on_release: bool = True) -> int:
        """Step the arm event by event to ``limit_ns``; with ``stop_on_release`` stop at the first instant
        that released something to the host (returned, in ns)."""
        arm = self.arm
        t_lim = limit_ns * 1e-9
        while True:
            stop = min(arm.next_event(), t_lim)
            arm.advance_to(stop)
            self._t_now = stop
            released = self._release()
            if stop >= t_lim:
                return limit_ns
            if released and stop_on_release:
                return max(round(stop * 1e9), now_ns)

    def _release(self) -> int:
        n = 0
        for msg in self.arm.take_to_host():
            self.bus.deliver(msg)
            n += 1
        self.frames_to_host += n
        frames = self.arm.take_mocap()
        for frame in frames if self.bus.accepting else ():  # a host that stopped has closed its socket
            try:
                self._pose_tx.send(encode(frame))
            except BlockingIOError:  # the host's pose buffer is full (a long stall): lost, as UDP would
                self.pose_overflow += 1
        self.mocap_frames += len(frames)
        return n + len(frames)

    # -- reports ----------------------------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        return {"host_frames": self.host_frames, "late_host_frames": self.late_host_frames,
                "frames_to_host": self.frames_to_host, "dropped_after_host_stop": self.bus.dropped_after_stop,
                "dropped_host_bus_off": self.bus.dropped_bus_off, "host_frames_refused": dict(self.refused),
                "host_bus_off": [[r.start_s, r.start_s + r.duration_s] for r in self._refusals if r.bus_off],
                "undelivered_at_end": self.bus.pending, "mocap_frames": self.mocap_frames,
                "pose_overflow": self.pose_overflow, "stalls": list(self.stalls_applied),
                "tx_delay_s": self.timing.tx_delay_s, "tx_jitter_s": self.timing.tx_jitter_s}

    def close(self) -> None:
        self.bus.shutdown()
        self.pose.close()
        self._pose_tx.close()
