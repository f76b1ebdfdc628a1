"""Mocap datagrams over UDP on the loopback interface: the emulator's sender and the host's reader.

Only I/O lives here; the layout is ``host.pose_format`` and the sampling/noise is
``plant.mocap_emulation``. The sender refuses any address that is not loopback, so a bench run can never
put datagrams on a real network.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from host.errors import UmarmError
from host.pose_format import MocapFormatError, MocapFrame, decode, encode

DEFAULT_PORT = 47120


def _loopback(host: str) -> str:
    try:
        addr = ipaddress.ip_address(host)
    except ValueError as exc:
        raise UmarmError(f"mocap address {host!r}: expected a numeric loopback address such as 127.0.0.1") \
            from exc
    if not addr.is_loopback:
        raise UmarmError(f"mocap address {host!r}: only loopback (127.0.0.0/8) is allowed on the bench")
    return host


class MocapSender:
    """Sends frames as single datagrams to host:port (loopback only)."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> None:
        self.address = (_loopback(host), int(port))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = 0

    def send(self, frame: MocapFrame) -> None:
        self._sock.sendto(encode(frame), self.address)
        self.sent += 1

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> MocapSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class ReaderStats:
    received: int = 0
    malformed: int = 0
    stale: int = 0  # arrived after a newer sequence number (reordered), discarded
    missing: int = 0  # sequence gaps: frames the source sampled but never delivered


class MocapReader:
    """The host's pose source: bind a loopback port and hand out the newest frame.

    Why "newest" and not a queue: a controller wants the latest pose; older frames that arrive late are
    counted (``stats.stale``) and dropped, gaps in the sequence are counted as ``stats.missing``.
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Room for a few seconds of 120 Hz frames if the host stalls (the kernel default holds ~1 s).
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self._sock.bind((_loopback(host), int(port)))
        except OSError as exc:
            self._sock.close()
            raise UmarmError(f"mocap reader: cannot bind {host}:{port}: {exc.strerror}") from exc
        self._sock.setblocking(False)
        self.port = self._sock.getsockname()[1]
        self.stats = ReaderStats()
        self._last_seq: int | None = None
        self.latest: MocapFrame | None = None

    def _accept(self, data: bytes) -> MocapFrame | None:
        try:
            frame = decode(data)
        except MocapFormatError:
            self.stats.malformed += 1
            return None
        if self._last_seq is not None:
            ahead = (frame.sequence - self._last_seq) & 0xFFFFFFFF
            if ahead == 0 or ahead >= 0x80000000:
                self.stats.stale += 1
                return None
            self.stats.missing += ahead - 1
        self._last_seq = frame.sequence
        self.stats.received += 1
        self.latest = frame
        return frame

    def poll(self) -> MocapFrame | None:
        """Drain the socket without blocking; return the newest frame received now, or None."""
        newest = None
        while True:
            try:
                data = self._sock.recv(65536)
            except BlockingIOError:
                return newest
            frame = self._accept(data)
            if frame is not None:
                newest = frame

    def wait(self, timeout_s: float) -> MocapFrame | None:
        """Block up to timeout_s for the next valid frame (tests, and hosts without their own loop)."""
        self._sock.settimeout(timeout_s)
        try:
            while True:
                try:
                    data = self._sock.recv(65536)
                except TimeoutError:
                    return None
                frame = self._accept(data)
                if frame is not None:
                    return frame
        finally:
            self._sock.setblocking(False)

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> MocapReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
