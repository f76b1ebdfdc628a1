"""The motion-capture datagram: a versioned binary layout, pure encode/decode (no sockets here).

Why a fixed binary layout: the host reads poses from this format whether they come from the plant's
emulator or from a small bridge beside the real mocap SDK, so the layout is the contract and is documented
in docs/plant.md. Everything is little-endian, floats are IEEE-754 float64 (no precision loss between the
simulation and the host), poses are position (m, world frame, z up) + unit quaternion (w, x, y, z).

Version 1 layout (header 32 bytes, then the body):

    offset size type      field
    0      4    4s        magic b"UMMC"
    4      2    u16       version (1)
    6      2    u16       flags (bit 0: q present, bit 1: tip present, bit 2: links present)
    8      4    u32       sequence (+1 per mocap sample, dropped samples included, wraps at 2**32)
    12     8    u64       timestamp_us (time the sample was taken, microseconds of the source's clock)
    20     2    u16       n_q (12)
    22     2    u16       n_links (7: base link 0 .. tip link 6)
    24     8    8x        reserved (zero)
    32     8*n_q          q[n_q] (rad)
    ..     56             tip pose: x, y, z, qw, qx, qy, qz
    ..     56*n_links     link poses, same 7 doubles each, link 0 first

Absent parts (flags bit clear) are still sent as NaN, so the size depends only on n_q and n_links.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from umarm_errors import UmarmError

MAGIC = b"UMMC"
VERSION = 1
FLAG_Q = 1
FLAG_TIP = 2
FLAG_LINKS = 4
HEADER = struct.Struct("<4sHHIQHH8x")
HEADER_SIZE = HEADER.size  # 32


class MocapFormatError(UmarmError):
    """A datagram that is not a valid umarm mocap frame (wrong magic, version, or size)."""


@dataclass(frozen=True)
class MocapFrame:
    """One mocap sample. Why timestamps are integers: microseconds survive any clock round trip exactly."""

    sequence: int
    timestamp_us: int
    q: np.ndarray  # (n_q,) rad
    tip_pose: np.ndarray  # (7,) x y z qw qx qy qz
    link_poses: np.ndarray  # (n_links, 7)
    flags: int = FLAG_Q | FLAG_TIP | FLAG_LINKS

    @property
    def timestamp_s(self) -> float:
        return self.timestamp_us * 1e-6


def datagram_size(n_q: int = 12, n_links: int = 7) -> int:
    return HEADER_SIZE + 8 * (n_q + 7 + 7 * n_links)


def encode(frame: MocapFrame) -> bytes:
    q = np.asarray(frame.q, dtype="<f8").ravel()
    tip = np.asarray(frame.tip_pose, dtype="<f8").ravel()
    links = np.asarray(frame.link_poses, dtype="<f8").reshape(-1, 7)
    if tip.size != 7:
        raise MocapFormatError(f"mocap tip_pose: expected 7 numbers (x y z qw qx qy qz), got {tip.size}")
    header = HEADER.pack(MAGIC, VERSION, frame.flags & 0xFFFF, frame.sequence & 0xFFFFFFFF,
                         int(frame.timestamp_us) & 0xFFFFFFFFFFFFFFFF, q.size, links.shape[0])
    return header + q.tobytes() + tip.tobytes() + links.tobytes()


def decode(datagram: bytes) -> MocapFrame:
    if len(datagram) < HEADER_SIZE:
        raise MocapFormatError(f"mocap datagram: {len(datagram)} bytes, shorter than the "
                               f"{HEADER_SIZE}-byte header")
    magic, version, flags, seq, ts, n_q, n_links = HEADER.unpack_from(datagram)
    if magic != MAGIC:
        raise MocapFormatError(f"mocap datagram: magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise MocapFormatError(f"mocap datagram: version {version}, this reader understands {VERSION}")
    expected = datagram_size(n_q, n_links)
    if len(datagram) != expected:
        raise MocapFormatError(f"mocap datagram: {len(datagram)} bytes, expected {expected} for "
                               f"n_q={n_q}, n_links={n_links}")
    body = np.frombuffer(datagram, dtype="<f8", offset=HEADER_SIZE).astype(float)
    q = body[:n_q]
    tip = body[n_q:n_q + 7]
    links = body[n_q + 7:].reshape(n_links, 7)
    return MocapFrame(sequence=seq, timestamp_us=ts, q=q, tip_pose=tip, link_poses=links, flags=flags)
