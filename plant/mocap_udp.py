"""Mocap datagrams over UDP on the loopback interface: the emulator's sender.

Only I/O lives here; the layout is ``host.pose_format`` and the sampling/noise is
``plant.mocap_emulation``. The sender refuses any address that is not loopback, so a bench run can never
put datagrams on a real network. The receiving side is the host's own ``host.pose_source.PoseSource``
(the one the real arm uses), so tests exercise that and not a second reader.
"""

from __future__ import annotations

import ipaddress
import socket

from host.pose_format import MocapFrame, encode
from umarm_errors import UmarmError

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
