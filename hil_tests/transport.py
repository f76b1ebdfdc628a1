"""The cross-process transport of the real-time harness, picked automatically: SocketCAN ``vcan0`` where the
kernel has it, else python-can's ``udp_multicast`` in a private network namespace, else the ``unix:`` bus.

Why an automatic pick: the design card runs the bench "over vcan", and most Linux machines have SocketCAN,
but some kernels (this project's CI machines among them) are built without ``CONFIG_CAN``; there
``ip link add dev vcan0 type vcan`` fails with "Unknown device type" (DESIGN.md, "Transports on machines
without SocketCAN"). A test asks for "the bus between two processes" and gets the most realistic one
this machine offers, with the reason printed, instead of each test hard-wiring one transport.

The order, and what each step needs:

1. ``socketcan:vcan0`` -- the kernel's SocketCAN (``socket(AF_CAN)`` works). First a ``vcan0`` created
   inside a private network namespace of its own (no privilege beyond a user namespace, and no other
   process of the machine shares that bus, so parallel runs cannot hear each other), else the default
   namespace's ``vcan0``: used if it is up, brought up or created with ``ip link add dev vcan0 type vcan &&
   ip link set vcan0 up`` where we are permitted (root / CAP_NET_ADMIN; it is left in place, as the
   README's set-up would leave it). A SocketCAN bus is machine-local: nothing leaves on it.
2. ``udp_multicast`` inside a private user + network namespace (``hil_tests.netns``): loopback only,
   group 239.x, hop limit 0. Never in the default namespace.
3. ``unix:DIR`` (``host/unix_bus.py``): AF_UNIX datagram sockets in a fresh directory; needs nothing.

``Transport`` runs processes where the bus reaches them (``popen``/``run``/``command``, as
``PrivateNetwork`` does) and chooses the pose port: the documented 47120 inside a private namespace,
a free loopback port in the default one (another engineer's run may hold 47120 there).
"""

from __future__ import annotations

import errno
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil_tests.netns import (
    GROUP,
    NetnsUnavailableError,
    PrivateNetwork,
    child_env,
    default_sigint,
    end_processes,
    unavailable_reason,
)

KINDS = ("socketcan", "udp_multicast", "unix")
ENV = "UMARM_HIL_TRANSPORT"  # overrides the order, e.g. "unix" or "udp_multicast,unix"
VCAN = "vcan0"
VCAN_SETUP = f"ip link add dev {VCAN} type vcan && ip link set {VCAN} up"


def socketcan_kernel_reason() -> str | None:
    """None when this kernel has SocketCAN (an AF_CAN raw socket opens), else why not, in one line.

    Why a socket rather than /proc: the socket is what python-can's ``socketcan`` interface opens, so
    its answer is the one that decides; EAFNOSUPPORT is the kernel built without CONFIG_CAN (or the
    can module not loadable)."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (not Linux?)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return ("the kernel has no SocketCAN (CONFIG_CAN unset: socket(AF_CAN) says 'Address family "
                    "not supported'), so vcan0 cannot be created")
        return f"socket(AF_CAN) failed: {exc}"
    s.close()
    return None


def _iface_up(name: str) -> bool:
    """True when interface ``name`` of this namespace exists and is administratively up (IFF_UP)."""
    try:
        flags = int((Path("/sys/class/net") / name / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)


def _free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now (the kernel's pick; released before it is used)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Transport:
    """One picked transport: the ``--bus`` text, why it was picked, and where its processes run.

    ``net``: the private namespace the processes must run in (None: the default namespace). ``close``
    ends what the pick started (the namespace holder, its children) and removes a ``unix:`` directory."""

    kind: str
    bus: str
    why: str
    net: PrivateNetwork | None = None
    bus_dir: Path | None = None
    _children: list[subprocess.Popen] = field(default_factory=list, repr=False)

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` prefixed so that it runs where this bus reaches (inside the namespace, if any)."""
        return self.net.command(argv) if self.net is not None else list(argv)

    def popen(self, argv: Sequence[str], **kwargs: Any) -> subprocess.Popen:
        if self.net is not None:
            return self.net.popen(argv, **kwargs)
        kwargs.setdefault("env", child_env())
        kwargs.setdefault("preexec_fn", default_sigint)
        proc = subprocess.Popen(list(argv), **kwargs)
        self._children.append(proc)
        return proc

    def run(self, argv: Sequence[str], timeout: float = 60.0, **kwargs: Any) -> subprocess.CompletedProcess:
        if self.net is not None:
            return self.net.run(argv, timeout=timeout, **kwargs)
        kwargs.setdefault("capture_output", True)
        kwargs.setdefault("text", True)
        kwargs.setdefault("env", child_env())
        return subprocess.run(list(argv), timeout=timeout, check=False, **kwargs)

    def pose_port(self, documented: int = 47120) -> int:
        """The documented port inside a private namespace (nobody else there), a free one outside."""
        return documented if self.net is not None else _free_udp_port()

    def close(self) -> None:
        end_processes(self._children)
        if self.net is not None:
            self.net.close()
            self.net = None
        if self.bus_dir is not None:
            shutil.rmtree(self.bus_dir, ignore_errors=True)
            self.bus_dir = None


def _try_socketcan() -> tuple[Transport | None, str]:
    """vcan0 in a private namespace, else the default namespace's (existing, or created if permitted)."""
    reason = socketcan_kernel_reason()
    if reason:
        return None, reason
    tried = []
    ns_reason = unavailable_reason()
    if ns_reason is None:
        net = PrivateNetwork()
        try:
            net.__enter__()
            res = net.run(["sh", "-c", VCAN_SETUP], timeout=10)
            if res.returncode == 0:
                return Transport("socketcan", f"socketcan:{VCAN}", f"{VCAN} created in a private network "
                                 "namespace (nothing else on this machine shares that bus)", net=net), ""
            tried.append(f"{VCAN} in a private namespace: {res.stderr.strip()[:160] or 'ip link add failed'}")
        except NetnsUnavailableError as exc:
            tried.append(f"private namespace: {exc}")
        net.close()
    else:
        tried.append(f"no private namespace: {ns_reason}")
    if _iface_up(VCAN):
        return Transport("socketcan", f"socketcan:{VCAN}", f"the machine's {VCAN} is up (shared by every "
                         f"process of this machine; {'; '.join(tried)})"), ""
    setup = f"ip link set {VCAN} up" if Path(f"/sys/class/net/{VCAN}").exists() else VCAN_SETUP
    res = subprocess.run(["sh", "-c", setup], capture_output=True, text=True, timeout=10, check=False)
    if res.returncode == 0 and _iface_up(VCAN):
        return Transport("socketcan", f"socketcan:{VCAN}", f"set up the machine's {VCAN} ({setup}; "
                         f"left in place; {'; '.join(tried)})"), ""
    tried.append(f"{setup}: {res.stderr.strip()[:160] or f'exit {res.returncode}'}")
    return None, "SocketCAN present but no vcan0 usable: " + "; ".join(tried)


def _try_udp_multicast() -> tuple[Transport | None, str]:
    reason = unavailable_reason()
    if reason:
        return None, f"no private network namespace for udp_multicast: {reason}"
    net = PrivateNetwork()
    try:
        net.__enter__()
    except NetnsUnavailableError as exc:
        net.close()
        return None, f"no private network namespace for udp_multicast: {exc}"
    return Transport("udp_multicast", f"udp_multicast:{GROUP}", "udp_multicast on a private network "
                     "namespace's loopback (hop limit 0, nothing leaves it)", net=net), ""


def _try_unix() -> tuple[Transport | None, str]:
    # Short base: AF_UNIX socket paths are limited to 107 bytes (host/unix_bus.py).
    base = "/tmp" if os.path.isdir("/tmp") else tempfile.gettempdir()
    bus_dir = Path(tempfile.mkdtemp(prefix="umarm-bus-", dir=base))
    return Transport("unix", f"unix:{bus_dir}", "AF_UNIX datagram sockets in a fresh directory "
                     "(host/unix_bus.py)", bus_dir=bus_dir), ""


_TRY = {"socketcan": _try_socketcan, "udp_multicast": _try_udp_multicast, "unix": _try_unix}


def harness_order() -> tuple[str, ...]:
    """The harness's order: ``$UMARM_HIL_TRANSPORT`` (kinds, comma-separated, e.g. ``unix`` to compare a
    run on the ``unix:`` bus with one on udp_multicast) or all of ``KINDS``."""
    env = os.environ.get(ENV, "").strip()
    return tuple(k.strip() for k in env.split(",") if k.strip()) if env else KINDS


def pick_transport(order: Sequence[str] | None = None) -> Transport:
    """The first transport of ``order`` (default ``harness_order()``) this machine can give, its ``why``
    naming the reason each earlier one was passed over (``"udp_multicast:239.74.163.2: ...; not
    socketcan: the kernel has no ..."``).

    ``order`` lets a test ask for a later fallback on purpose. Raises RuntimeError when none of
    ``order`` works (only possible without ``unix``), ValueError on an unknown kind."""
    from_env = order is None and bool(os.environ.get(ENV, "").strip())
    order = harness_order() if order is None else tuple(order)
    unknown = [k for k in order if k not in _TRY]
    if unknown or not order:
        raise ValueError(f"transport kinds {list(order)} (${ENV} or order): expected some of {KINDS}")
    passed = []
    for kind in order:
        transport, reason = _TRY[kind]()
        if transport is not None:
            notes = "; ".join([f"not {k}: {r}" for k, r in passed]
                              + ([f"order {','.join(order)} from ${ENV}"] if from_env else []))
            transport.why = f"{transport.bus}: {transport.why}" + (f"; {notes}" if notes else "")
            return transport
        passed.append((kind, reason))
    raise RuntimeError("no cross-process transport: " + "; ".join(f"{k}: {r}" for k, r in passed))


def probe_receive(bus: str, expected: int, timeout_s: float = 30.0) -> dict[str, Any]:
    """Receive DBC frames on ``bus`` until ``expected`` arrived (or 2 s without one); run in a process of
    its own by ``netns_call.py``. Counts what the protocol's checking receiver accepted."""
    from dbc.protocol import load_protocol
    from host.can_io import open_bus

    proto = load_protocol()
    rx = proto.receiver()
    can_bus = open_bus(bus, proto.bitrate)
    print("READY", flush=True)
    n = 0
    try:
        deadline = time.monotonic() + timeout_s
        while n < expected and time.monotonic() < deadline:
            msg = can_bus.recv(timeout=2.0 if n else timeout_s)
            if msg is None:
                break
            n += 1
            rx.receive(msg)
    finally:
        can_bus.shutdown()
    return {"received": n, "accepted": rx.accepted, "rejected": rx.rejected_by_reason()}


def probe_send(bus: str, cycles: int, period_s: float = 1.0 / 150.0) -> dict[str, Any]:
    """Send the 24 status frames every ``period_s`` for ``cycles`` cycles on ``bus`` (a node side's load)."""
    from dbc.names import status_name
    from dbc.protocol import load_protocol
    from host.can_io import open_bus

    proto = load_protocol()
    senders = [proto.sender(status_name(nn)) for nn in range(1, 25)]
    can_bus = open_bus(bus, proto.bitrate)
    wait_for_peers = getattr(can_bus, "wait_for_peers", None)
    if wait_for_peers is not None and not wait_for_peers(1, 10.0):  # unix: frames before a peer's
        raise RuntimeError(f"{bus}: no receiver joined within 10 s")  # inbox exists are not delivered
    sent = 0
    t0 = time.monotonic()
    try:
        for k in range(cycles):
            for s in senders:
                can_bus.send(s.encode({"pressure": 100.0, "valve_cmd": 0.0, "state": 2, "fault": 0}))
                sent += 1
            time.sleep(max(0.0, t0 + (k + 1) * period_s - time.monotonic()))
    finally:
        can_bus.shutdown()
    return {"sent": sent}


def describe(transport: Transport) -> str:
    """The line the tests print and log: which transport and why."""
    return f"transport {transport.kind}: {transport.why}"


if __name__ == "__main__":  # python -m hil_tests.transport: what the harness would pick here
    with pick_transport() as t:
        print(describe(t))
    sys.exit(0)
