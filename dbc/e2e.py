"""End-to-end protection: CRC-8 SAE J1850 over frame ID + payload, and the alive-counter policy.

The CRC covers the two ID bytes (big-endian) so a frame that arrives under the wrong ID (a corrupted
identifier, a misrouted gateway) fails even if its payload is intact. The ID part is constant per
message, so senders and receivers precompute the CRC register after it (:func:`id_prefix_state`) and
feed only the payload per frame.

The register update is linear over GF(2) (no reflection; init and xor-out are constants), so for
payloads of one length ``crc8_update(s, a ^ b) == crc8_update(s, a) ^ crc8_update(0, b)``. Senders use
this to get the CRC of "the payload as cantools encodes it with crc = 0" from per-signal contributions
(:func:`contribution` of each signal's bit patterns, tabulated once from cantools encodes) and so need
one cantools encode per frame instead of two; the CRC value is the same.
"""

from __future__ import annotations

CRC_POLY = 0x1D
CRC_INIT = 0xFF
CRC_XOR_OUT = 0xFF
ALIVE_MODULO = 16


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ CRC_POLY) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table.append(reg)
    return tuple(table)


_TABLE = _make_table()


def crc8_update(state: int, data: bytes | bytearray) -> int:
    """Feed ``data`` into a CRC-8/SAE-J1850 register (no final xor)."""
    table = _TABLE
    for b in data:
        state = table[state ^ b]
    return state


def crc8(data: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 of ``data`` (check value of b"123456789" is 0x4B)."""
    return crc8_update(CRC_INIT, data) ^ CRC_XOR_OUT


def id_prefix_state(frame_id: int) -> int:
    """CRC register after the two big-endian ID bytes of an 11-bit frame ID."""
    return crc8_update(CRC_INIT, frame_id.to_bytes(2, "big"))


def frame_crc(frame_id: int, payload_crc_zero: bytes | bytearray) -> int:
    """The ``crc`` signal value of a frame whose payload was encoded with crc = 0."""
    return crc8_update(id_prefix_state(frame_id), payload_crc_zero) ^ CRC_XOR_OUT


def contribution(pattern: bytes | bytearray) -> int:
    """The register contribution of one payload bit pattern (register started at 0, no prefix).

    Why: by linearity the CRC register after ``prefix`` and a payload that is the XOR of disjoint
    patterns p_k is ``crc8_update(prefix, zeros) ^ contribution(p_1) ^ contribution(p_2) ^ ...``.
    """
    return crc8_update(0, pattern)


def alive_delta(previous: int, current: int) -> int:
    """Counter steps from ``previous`` to ``current`` modulo 16 (1 = the next frame, 0 = a repeat)."""
    return (current - previous) % ALIVE_MODULO
