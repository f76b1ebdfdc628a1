"""Bit-level length of a classic CAN data frame: the actual stuffed length of the bits on the wire.

Why both this and the worst-case formula (``dbc.frame_length.frame_bits``): the budget must hold for any
payload, so it assumes every stuffable bit pattern is the worst; a real bus carries the actual pattern,
which is usually 5-15 % shorter. The wire model can use either (``stuffing = "worst" | "actual"``);
measured load with ``actual`` is what a bus analyser would show, ``worst`` is the bound.

Frame layout (ISO 11898-1, base format data frame): SOF, 11-bit ID, RTR, IDE, r0, 4-bit DLC, data, CRC-15
-- these 34 + 8n bits are stuffed (a complement bit after 5 equal bits, the stuff bit counting toward the
next run) -- then CRC delimiter, ACK slot, ACK delimiter, 7-bit EOF and the 3-bit interframe space
(13 bits, never stuffed). Pure functions, no I/O; this reads the bits of an already encoded frame, it
never builds a payload.
"""

from __future__ import annotations

from functools import lru_cache

CRC15_POLY = 0x4599
UNSTUFFED_TAIL_BITS = 13  # CRC delimiter 1 + ACK slot 1 + ACK delimiter 1 + EOF 7 + IFS 3


def _bits_msb_first(value: int, width: int) -> list[int]:
    return [(value >> k) & 1 for k in range(width - 1, -1, -1)]


def crc15(bits: list[int]) -> int:
    """CAN CRC-15 (poly 0x4599, init 0) of a bit sequence (check value of b"123456789" is 0x059E)."""
    crc = 0
    for bit in bits:
        nxt = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= CRC15_POLY
    return crc


def stuff_bit_count(bits: list[int]) -> int:
    """Number of stuff bits a transmitter inserts into ``bits`` (after every run of 5 equal bits)."""
    if not bits:
        return 0
    count, run, prev = 0, 1, bits[0]
    for bit in bits[1:]:
        if bit == prev:
            run += 1
        else:
            run, prev = 1, bit
        if run == 5:
            count += 1
            prev, run = 1 - prev, 1  # the stuff bit starts the next run
    return count


def stuffable_bits(frame_id: int, data: bytes) -> list[int]:
    """SOF .. CRC of a base-format data frame with identifier ``frame_id`` and payload ``data``."""
    if not 0 <= frame_id < 0x800:
        raise ValueError(f"11-bit CAN ID expected, got 0x{frame_id:X}")
    if len(data) > 8:
        raise ValueError(f"classic CAN payload is at most 8 bytes, got {len(data)}")
    head = [0, *_bits_msb_first(frame_id, 11), 0, 0, 0, *_bits_msb_first(len(data), 4)]
    for byte in data:
        head += _bits_msb_first(byte, 8)
    return head + _bits_msb_first(crc15(head), 15)


@lru_cache(maxsize=8192)
def actual_frame_bits(frame_id: int, data: bytes) -> int:
    """Bits the frame occupies on the bus: stuffed SOF..CRC plus the 13 fixed tail bits (IFS included).

    Cached: periodic frames repeat their payloads (a held pressure encodes the same bytes except the
    counter and CRC), so most lookups are hits.
    """
    bits = stuffable_bits(frame_id, bytes(data))
    return len(bits) + stuff_bit_count(bits) + UNSTUFFED_TAIL_BITS
