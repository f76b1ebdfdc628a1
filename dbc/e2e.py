"""End-to-end protection: CRC-8 SAE J1850 over frame ID + payload, and the alive-counter policy.

The CRC covers the two ID bytes (big-endian) so a frame that arrives under the wrong ID (a corrupted
identifier, a misrouted gateway) fails even if its payload is intact. The ID part is constant per
message, so senders and receivers precompute the CRC register after it (:func:`id_prefix_state`) and
feed only the payload per frame.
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


def alive_delta(previous: int, current: int) -> int:
    """Counter steps from ``previous`` to ``current`` modulo 16 (1 = the next frame, 0 = a repeat)."""
    return (current - previous) % ALIVE_MODULO
