"""Worst-case length in bits of a classic CAN data frame: a fact of the protocol, below all who count bits.

Why here and not in the bus budget (tools/bus_budget.py, where it was): the bench's wire model
(bench/wire.py) occupies the bus for this many bits per frame and the budget analysis sums the same
numbers, so both read one formula from the protocol layer instead of the bench importing the CLI's tools.
Pure arithmetic, no imports of the project.
"""

from __future__ import annotations


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits of a classic data frame with ``dlc`` bytes, stuffing and 3-bit interframe space.

    Davis et al. 2007 eq. (2)/(3): 8n + 47 + floor((34 + 8n - 1) / 4) for 11-bit IDs (135 for 8 bytes),
    8n + 67 + floor((54 + 8n - 1) / 4) for 29-bit IDs. Only the 34 (54) stuffable header bits and the
    payload can be stuffed, at most one bit per 4 after the first 5.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    if extended:
        return 8 * dlc + 67 + (54 + 8 * dlc - 1) // 4
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4
