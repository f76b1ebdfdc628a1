"""The host's CAN side: open any python-can bus, send targets + SYNC, NMT, e-stop; decode and check
everything received and hand it to the supervisor.

No maths and no knowledge of what is on the other end: the same code talks to ``socketcan:can0`` on the
real arm and to the emulated nodes on ``virtual`` or ``udp_multicast``. Every frame goes through
``dbc.protocol`` (cantools + E2E); every frame in both directions goes to the trace writer.
"""

from __future__ import annotations

import asyncio
import errno
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import can

from dbc.names import ESTOP, IDENTIFY, N_TARGET_FRAMES, NMT, SYNC, EstopReason, NmtCommand, targets_name
from dbc.protocol import Protocol
from host.supervision import NodeSupervisor
from umarm_errors import BusError

# Interfaces umarm ships itself, constructed by open_bus directly rather than through python-can's
# ``can.interface`` entry point: that would need a re-install to take effect and would make python-can
# import host code behind the host's back; here the spec parser and the error messages stay in one place.
LOCAL_INTERFACES = ("unix",)


@dataclass(frozen=True)
class BusSpec:
    interface: str
    channel: str | None

    @classmethod
    def parse(cls, text: str) -> BusSpec:
        """``INTERFACE[:CHANNEL]``: ``socketcan:can0``, ``virtual:bench``, ``udp_multicast:239.0.0.1``,
        ``unix:/tmp/umarm-bus`` (``host.unix_bus``: processes of one machine, AF_UNIX only)."""
        iface, sep, channel = text.partition(":")
        if not iface:
            raise BusError(
                f"--bus {text!r}: expected INTERFACE[:CHANNEL], e.g. socketcan:can0 or virtual:bench"
            )
        if iface not in can.interfaces.VALID_INTERFACES and iface not in LOCAL_INTERFACES:
            raise BusError(
                f"--bus {text!r}: unknown python-can interface {iface!r}; expected one of "
                f"{', '.join(sorted(can.interfaces.VALID_INTERFACES | set(LOCAL_INTERFACES)))}"
            )
        if iface in LOCAL_INTERFACES and not channel:
            raise BusError(f"--bus {text!r}: expected {iface}:DIRECTORY, e.g. {iface}:/tmp/umarm-bus")
        return cls(iface, channel if sep else None)

    def __str__(self) -> str:
        return self.interface if self.channel is None else f"{self.interface}:{self.channel}"


def open_bus(text: str, bitrate: int | None = None) -> can.BusABC:
    spec = BusSpec.parse(text)
    kwargs: dict[str, object] = {"interface": spec.interface}
    if spec.channel is not None:
        kwargs["channel"] = spec.channel
    if spec.interface == "udp_multicast":
        kwargs["hop_limit"] = 0  # never leave the host (DESIGN.md: private namespace, hop limit 0)
    if spec.interface == "virtual" and spec.channel is None:
        kwargs["channel"] = "umarm"
    if bitrate is not None and spec.interface not in ("virtual", "udp_multicast", "socketcan"):
        kwargs["bitrate"] = bitrate
    try:
        if spec.interface == "unix":
            from host.unix_bus import UnixDatagramBus

            return UnixDatagramBus(channel=spec.channel)
        return can.Bus(**kwargs)
    except Exception as exc:  # python-can raises many types (OSError, CanError, ImportError, ValueError)
        if spec.interface == "socketcan" and _no_address_family(exc):
            raise BusError(
                f"--bus {spec}: cannot open the bus: this kernel has no SocketCAN (CONFIG_CAN; "
                "socket(AF_CAN) says 'Address family not supported'); use unix:DIR (e.g. "
                "unix:/tmp/umarm-bus) between processes of this machine, virtual[:NAME] inside one "
                "process, or udp_multicast only inside a private network namespace (docs/bench.md)"
            ) from None
        raise BusError(f"--bus {spec}: cannot open the bus: {type(exc).__name__}: {exc}") from None


def discard_queued(bus: can.BusABC, limit: int = 10_000) -> int:
    """Read and drop the frames already waiting on ``bus`` (at most ``limit``); how many.

    Why: ``umarm host`` opens its bus before it builds its controller (seconds on a loaded PC), and
    nodes powered before it keep sending heartbeats meanwhile. The kernel queues them until the socket's
    receive buffer is full and drops the rest, so the host's first read was a stale backlog followed by
    a gap: an alive-counter error on every node and a run reported DEGRADED (seen on udp_multicast:
    7 heartbeats per node lost during a 7 s start-up, hil_tests/test_deploy_path.py). Frames older than
    the first cycle mean nothing to the host; each node's E2E reference starts at its first fresh frame.
    ``limit`` bounds the loop on a bus that a babbling node floods faster than it can be read."""
    n = 0
    while n < limit and bus.recv(timeout=0) is not None:
        n += 1
    return n


def _no_address_family(exc: BaseException | None) -> bool:
    """True if ``exc`` (or what it wraps) is EAFNOSUPPORT: the kernel knows no such socket family."""
    while exc is not None:
        if isinstance(exc, OSError) and exc.errno == errno.EAFNOSUPPORT:
            return True
        exc = exc.__cause__ or exc.__context__
    return False


class TxRx:
    """Bus handle + protocol + supervisor.

    Receive: on the host's event loop (:meth:`attach`) every frame is handled as it arrives, through
    python-can's ``Notifier`` (``loop.add_reader`` on the bus's file descriptor where the interface has
    one, else its reader thread hands frames to the loop); synchronous tools call :meth:`poll` instead.
    Either way a frame is stamped with the host's clock on arrival (``clock``, seconds; the trace and
    the supervisor see that one clock), checked, decoded and handed to the supervisor.
    """

    def __init__(
        self,
        bus: can.BusABC,
        proto: Protocol,
        supervisor: NodeSupervisor,
        trace: Callable[[can.Message], None] | None = None,
        listen_only: bool = False,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.bus = bus
        self.proto = proto
        self.sup = supervisor
        self.trace = trace
        self.listen_only = listen_only
        self.clock: Callable[[], float] = clock or _loop_clock
        self.rx = proto.receiver()
        self.polled = True  # until attach() finds a file descriptor: frames are read by poll()
        self._sync = proto.sender(SYNC)
        self._targets = proto.targets_sender()
        self._nmt = proto.sender(NMT)
        self._estop = proto.sender(ESTOP)
        self._identify = proto.sender(IDENTIFY)
        # Minimum inter-arrival times the DBC declares for these event messages (GenMsgDelayTime).
        self._nmt_min_interval_s = proto.min_interval_s(NMT) or 0.0
        self._estop_min_interval_s = proto.min_interval_s(ESTOP) or 0.0
        self._identify_min_interval_s = proto.min_interval_s(IDENTIFY) or 0.0
        self._last_nmt = -1e9
        self._last_estop = -1e9
        self._last_identify = -1e9
        self._rejected_seen: dict[tuple[str, str], int] = {}
        self._rejected_total = 0
        self._frames_lost = 0  # rx.frames_lost already handed to the supervisor
        self.frames_rx = 0
        self.frames_tx = 0
        self.send_errors = 0  # frames the bus refused (send raised), over the run
        self.last_send_error = ""  # the latest refusal: frame ID and python-can's message
        self._send_errors_taken = 0
        self.foreign_host_frames = 0  # HOST_* frames from another sender: a second host on the bus
        self.own_echoes = 0  # our own frames handed back by the transport (udp_multicast loops them)
        self._recent_tx: deque[tuple[int, bytes]] = deque(maxlen=64)
        host_msgs = [ESTOP, NMT, SYNC, IDENTIFY, *(targets_name(k) for k in range(1, N_TARGET_FRAMES + 1))]
        self._host_ids = frozenset(proto.message(n).frame_id for n in host_msgs)

    # -- receive -----------------------------------------------------------------------------------
    def attach(self, loop: asyncio.AbstractEventLoop) -> can.Notifier | None:
        """Handle every frame on ``loop`` as it arrives; stop the returned notifier when done.

        Only for a bus with a file descriptor (socketcan, udp_multicast, unix, the lock-step runner's):
        the loop watches it itself. A bus without one (python-can's in-process ``virtual``) would need
        python-can's reader thread, a third thread fighting the host and an in-process bench for the
        GIL (the first control cycles then took 20 ms each); such a bus is drained with :meth:`poll` at
        every cycle instead (:meth:`catch_up`), as every frame on it is already in memory.
        """
        try:
            fd = self.bus.fileno()
        except NotImplementedError:
            fd = -1
        self.polled = fd < 0
        if self.polled:
            return None
        return can.Notifier(self.bus, [self.on_message], timeout=0.05, loop=loop)

    def catch_up(self) -> None:
        """Handle what a bus without a file descriptor holds (nothing to do for the others)."""
        if self.polled:
            self.poll()

    def poll(self, max_frames: int = 10_000) -> int:
        """Drain every pending frame without blocking (tools without an event loop); how many arrived."""
        n = 0
        while n < max_frames:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            n += 1
            self.on_message(msg)
        return n

    def on_message(self, msg: can.Message) -> None:
        """One received frame: echo filter, host-clock stamp, trace, checks, supervisor."""
        self.frames_rx += 1
        if msg.arbitration_id in self._host_ids and (msg.arbitration_id, bytes(msg.data)) in self._recent_tx:
            self.own_echoes += 1  # a transport echo of what we sent: already traced as Tx
            return
        msg.timestamp = self.clock()
        if self.trace is not None:
            self.trace(msg)
        rx = self.rx
        frame = rx.receive(msg)
        if rx.rejected_total != self._rejected_total:
            self._attribute_rejections()
        if frame is None:
            return
        if rx.frames_lost != self._frames_lost:  # accepted after a counter gap (E2E OK_SOME_LOST)
            gap, self._frames_lost = rx.frames_lost - self._frames_lost, rx.frames_lost
            if frame.node is not None:
                self.sup.on_frames_lost(frame.node, gap)
        kind, nn, s, sup = frame.kind, frame.node, frame.signals, self.sup
        if kind == "NODE_STATUS":
            sup.on_status(
                nn, float(s["pressure"]) * 1e3, float(s["valve_cmd"]), int(s["state"]), bool(s["fault"])
            )
        elif kind == "NODE_HEARTBEAT":
            sup.on_heartbeat(nn, int(s["state"]), int(s["fault_flags"]))
        elif kind == "NODE_EMCY":
            sup.on_emcy(nn, int(s["error_code"]), int(s["fault_flags"]))
        elif kind == "NODE_IDENTITY":
            sup.on_identity(nn, int(s["protocol"]), int(s["firmware_major"]), int(s["firmware_minor"]))
        else:
            self.foreign_host_frames += 1

    def _attribute_rejections(self) -> None:
        """Turn the receiver's new rejections into per-node E2E events.

        One frame in, at most one rejection: the receiver's ``last_rejection`` names it, so the cost per
        frame does not grow with the number of distinct (message, reason) pairs seen so far (a device
        babbling random IDs once made it 7 ms a frame after 61 000 of them: tests/fuzz)."""
        new = self.rx.rejected_total - self._rejected_total
        self._rejected_total = self.rx.rejected_total
        if new != 1 or self.rx.last_rejection is None:  # not one frame's worth: count them all
            self._attribute_all()
            return
        name, reason = self.rx.last_rejection
        self._rejected_seen[(name, reason)] = self._rejected_seen.get((name, reason), 0) + 1
        self._attribute(name, reason, 1)

    def _attribute_all(self) -> None:
        for key, count in self.rx.rejected.items():
            new = count - self._rejected_seen.get(key, 0)
            if new > 0:
                self._rejected_seen[key] = count
                self._attribute(*key, new)

    def _attribute(self, name: str, reason: str, n: int) -> None:
        msg_kind, nn = self.proto.kind_and_index(name)
        if nn is None or not msg_kind.startswith("NODE_"):
            return
        kind = "crc" if reason == "crc" else "counter"
        for _ in range(n):
            self.sup.on_e2e_error(nn, kind)

    # -- send --------------------------------------------------------------------------------------
    def _send(self, msg: can.Message) -> None:
        if self.listen_only:
            return
        msg.is_rx = False
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            # Counted, not raised: one refused frame is a lost frame; the app decides from how many
            # cycles in a row refuse frames (SupervisionConfig.tx_fail_after_cycles).
            self.send_errors += 1
            self.last_send_error = f"{msg.arbitration_id:#05x}: {type(exc).__name__}: {exc}"
            return
        self.frames_tx += 1
        self._recent_tx.append((msg.arbitration_id, bytes(msg.data)))
        if self.trace is not None:
            msg.timestamp = self.clock()  # after the send: a transport may stamp the frame itself
            self.trace(msg)

    def take_send_errors(self) -> int:
        """Frames the bus refused since the last call."""
        n = self.send_errors - self._send_errors_taken
        self._send_errors_taken = self.send_errors
        return n

    def send_cycle(self, pressures_kpa: object, cycle: int, host_time_us: int) -> None:
        """The 5 HOST_TARGETS frames, then HOST_SYNC (nodes answer SYNC with their status)."""
        for msg in self._targets.encode(pressures_kpa):
            self._send(msg)
        self.send_sync(cycle, host_time_us)

    def send_sync(self, cycle: int, host_time_us: int) -> None:
        self._send(self._sync.encode({"cycle": cycle & 0xFFFF, "host_time_us": host_time_us & 0xFFFFFFFF}))

    def nmt(self, command: NmtCommand, node: int = 0) -> bool:
        """Send HOST_NMT unless one went out less than the DBC's minimum spacing ago (50 ms)."""
        if self.nmt_wait_s() > 0:
            return False
        self._last_nmt = self.clock()
        self._send(self._nmt.encode({"command": int(command), "node_id": int(node)}))
        return True

    def estop(self, reason: EstopReason) -> bool:
        """Send HOST_ESTOP unless one went out less than the DBC's minimum spacing ago (20 ms)."""
        if self.estop_wait_s() > 0:
            return False
        self._last_estop = self.clock()
        self._send(self._estop.encode({"reason": int(reason)}))
        return True

    def identify(self, node: int = 0) -> bool:
        """Send HOST_IDENTIFY (node 0: all) unless one went out less than the DBC's spacing ago (2 s);
        the answers arrive as ``on_identity`` on the supervisor."""
        wait = self._last_identify + self._identify_min_interval_s - self.clock()
        if wait > 0:
            return False
        self._last_identify = self.clock()
        self._send(self._identify.encode({"node_id": int(node)}))
        return True

    async def nmt_spaced(self, command: NmtCommand, node: int = 0) -> None:
        """HOST_NMT after waiting out the spacing (shutdown must not lose ENTER_SAFE)."""
        await asyncio.sleep(self.nmt_wait_s())
        self.nmt(command, node)

    async def estop_spaced(self, reason: EstopReason) -> None:
        await asyncio.sleep(self.estop_wait_s())
        self.estop(reason)

    def nmt_wait_s(self) -> float:
        return max(self._last_nmt + self._nmt_min_interval_s - self.clock(), 0.0)

    def estop_wait_s(self) -> float:
        return max(self._last_estop + self._estop_min_interval_s - self.clock(), 0.0)

    def rejected_by_reason(self) -> dict[str, int]:
        return self.rx.rejected_by_reason()


def _loop_clock() -> float:
    """The running event loop's clock (the host's one clock); tools without a loop pass their own."""
    return asyncio.get_running_loop().time()
