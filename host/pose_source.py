"""Joint angles from the motion-capture stream: UDP datagrams on loopback, newest sample wins.

The datagram layout (version 1, little-endian, 32-byte header "UMMC", q[12] float64, tip pose, link
poses) is documented in docs/deploy.md; its single encoder/decoder is ``host/pose_format.py`` (pure,
numpy only), which the plant's mocap emulator imports too. On the real arm a small bridge beside the
mocap SDK emits the same datagrams; the host cannot tell the difference.

No maths here: the socket is drained every cycle, stale or reordered samples (sequence not newer) are
dropped and counted, and the age of the newest sample is what supervision's pose timeout looks at.
"""

from __future__ import annotations

import ipaddress
import socket
import time
from collections.abc import Callable
from urllib.parse import urlparse

import numpy as np

from host.errors import UmarmError
from host.pose_format import MocapFormatError, MocapFrame, decode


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


class PoseSource:
    """Non-blocking UDP receiver of mocap datagrams; :meth:`poll` once per cycle."""

    def __init__(self, url: str, clock: Callable[[], float] = time.monotonic) -> None:
        self.address = parse_pose_url(url)
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(self.address)
        except OSError as exc:
            self.sock.close()
            raise PoseError(
                f"--pose {url}: cannot listen on {self.address[0]}:{self.address[1]}: {exc.strerror or exc}"
            ) from None
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])  # the real port when the URL asked for port 0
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

    def poll(self) -> bool:
        """Read everything queued; True when a newer sample arrived."""
        fresh = False
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            self.datagrams += 1
            try:
                frame = decode(data)
            except MocapFormatError as exc:
                self.bad_datagrams += 1
                self.last_error = str(exc)
                continue
            seq = frame.sequence
            if self.sequence is not None and (seq == self.sequence or (seq - self.sequence) % 2**32 >= 2**31):
                self.stale_datagrams += 1
                continue
            q = np.asarray(frame.q, float)
            if q.shape != (12,):
                self.bad_datagrams += 1
                self.last_error = f"datagram carries {q.size} joint angles, expected 12"
                continue
            if self.sequence is not None:
                self.missing += (seq - self.sequence) % 2**32 - 1
            self.q = q
            self.frame = frame
            self.sequence = seq
            self.timestamp_us = frame.timestamp_us
            self.received_at = self.clock()
            fresh = True
        return fresh

    def age_s(self) -> float:
        return self.clock() - self.received_at

    def close(self) -> None:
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
