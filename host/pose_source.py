"""Joint angles from the motion-capture stream: UDP datagrams on loopback, newest sample wins.

The datagram layout (version 1, little-endian, 32-byte header "UMMC", q[12] float64, tip pose, link
poses) is documented in docs/deploy.md; its single encoder/decoder is ``host/pose_format.py`` (pure,
numpy only), which the plant's mocap emulator imports too. On the real arm a small bridge beside the
mocap SDK emits the same datagrams; the host cannot tell the difference.

No maths here: every datagram is parsed as it arrives (an asyncio datagram endpoint on the host's event
loop, :meth:`attach`; synchronous tools call :meth:`poll`), stale or reordered samples (sequence not
newer) are dropped and counted, and the age of the newest sample -- on the host's clock -- is what
supervision's pose timeout looks at.
"""

from __future__ import annotations

import asyncio
import ipaddress
import socket
from collections.abc import Callable
from urllib.parse import urlparse

import numpy as np

from host.pose_format import MocapFormatError, MocapFrame, decode
from umarm_errors import UmarmError


class PoseError(UmarmError):
    """A --pose URL the host cannot use."""


def parse_pose_url(url: str) -> tuple[str, int]:
    """``udp://127.0.0.1:PORT`` -> (address, port); only loopback or private addresses are accepted."""
    u = urlparse(url)
    if u.scheme != "udp" or u.hostname is None or u.port is None:
        raise PoseError(f"--pose {url!r}: expected udp://ADDRESS:PORT, e.g. udp://127.0.0.1:47120")
    try:
        addr = ipaddress.ip_address(u.hostname)
    except ValueError:
        raise PoseError(f"--pose {url!r}: expected a numeric IP address, got {u.hostname!r}") from None
    if not (addr.is_loopback or addr.is_private):
        raise PoseError(f"--pose {url!r}: the pose stream must come from loopback or a private network")
    return str(addr), int(u.port)


class PoseSource(asyncio.DatagramProtocol):
    """Receiver of mocap datagrams on a bound, non-blocking socket: the UDP port of ``url``, or (``sock``)
    a datagram socket someone else feeds -- the lock-step runner's in-process socket pair, so the very
    same reading and parsing path runs in virtual time. ``clock``: seconds; default the event loop's."""

    def __init__(self, url: str | None = None, clock: Callable[[], float] | None = None,
                 sock: socket.socket | None = None) -> None:
        self.clock: Callable[[], float] = clock or _loop_clock
        if sock is not None:
            self.sock = sock
            self.address: tuple[str, int] = ("in-process", 0)
        else:
            self.address = parse_pose_url(url or "")
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self.sock.bind(self.address)
            except OSError as exc:
                self.sock.close()
                raise PoseError(
                    f"--pose {url}: cannot listen on {self.address[0]}:{self.address[1]}: "
                    f"{exc.strerror or exc}"
                ) from None
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1]) if sock is None else 0  # the real port for port 0
        self._transport: asyncio.DatagramTransport | None = None
        self.q: np.ndarray | None = None
        self.frame: MocapFrame | None = None  # the newest whole datagram (tip and link poses too)
        self.sequence: int | None = None
        self.timestamp_us = 0
        self.received_at = -np.inf
        self.datagrams = 0
        self.bad_datagrams = 0
        self.stale_datagrams = 0
        self.missing = 0  # sequence gaps: samples the source numbered but that never arrived
        self.last_error = ""

    # -- receiving -------------------------------------------------------------------------------------
    async def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        """Parse every datagram on ``loop`` as it arrives (until :meth:`detach`)."""
        self._transport, _ = await loop.create_datagram_endpoint(lambda: self, sock=self.sock)

    def detach(self) -> None:
        """Stop receiving on the loop (the socket is closed with the endpoint)."""
        if self._transport is not None:
            self._transport.close()  # it owns the socket now: closing it closes the socket too
            self._transport = None

    def poll(self) -> bool:
        """Read everything queued (tools without an event loop); True when a newer sample arrived."""
        fresh = False
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            fresh = self.take(data) or fresh
        return fresh

    def datagram_received(self, data: bytes, addr: object) -> None:  # asyncio.DatagramProtocol
        self.take(data)

    def error_received(self, exc: Exception) -> None:  # asyncio.DatagramProtocol
        self.last_error = f"receive error: {exc}"

    def take(self, data: bytes) -> bool:
        """One datagram: True when it is a newer sample than the last one."""
        self.datagrams += 1
        try:
            frame = decode(data)
        except MocapFormatError as exc:
            self.bad_datagrams += 1
            self.last_error = str(exc)
            return False
        seq = frame.sequence
        if self.sequence is not None and (seq == self.sequence or (seq - self.sequence) % 2**32 >= 2**31):
            self.stale_datagrams += 1
            return False
        q = np.asarray(frame.q, float)
        if q.shape != (12,):
            self.bad_datagrams += 1
            self.last_error = f"datagram carries {q.size} joint angles, expected 12"
            return False
        if self.sequence is not None:
            self.missing += (seq - self.sequence) % 2**32 - 1
        self.q = q
        self.frame = frame
        self.sequence = seq
        self.timestamp_us = frame.timestamp_us
        self.received_at = self.clock()
        return True

    def age_s(self) -> float:
        return self.clock() - self.received_at

    def describe(self) -> str:
        """Where the pose comes from, for messages."""
        if self.address[0] == "in-process":
            return "the in-process pose stream"
        return f"udp://{self.address[0]}:{self.address[1]}"

    def close(self) -> None:
        self.detach()
        self.sock.close()

    def stats(self) -> dict[str, object]:
        return {
            "datagrams": self.datagrams,
            "bad_datagrams": self.bad_datagrams,
            "stale_datagrams": self.stale_datagrams,
            "missing": self.missing,
            "last_sequence": self.sequence,
            "last_error": self.last_error,
        }


def _loop_clock() -> float:
    return asyncio.get_running_loop().time()
