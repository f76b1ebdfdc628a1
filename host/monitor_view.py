"""The text table of ``umarm monitor``: one row per valve node, built from the supervisor's counters.

Pure formatting plus the frame-rate difference quotient, so the CLI module only reads the bus and
writes the screen.
"""

from __future__ import annotations

from host.supervision import NodeSupervisor

HEADER = (
    f"{'node':8s} {'state':16s} {'p kPa':>7s} {'status/s':>8s} {'hb/s':>5s} {'crc':>5s} {'cnt':>5s} "
    f"{'emcy':>4s} {'flags':>5s}  lost"
)


class RateMeter:
    """Frames per second per node between two refreshes."""

    def __init__(self) -> None:
        self._last: tuple[float, list[int], list[int]] | None = None

    def update(self, t: float, sup: NodeSupervisor) -> tuple[list[float], list[float]]:
        status = [int(v) for v in sup.status_frames]
        hb = [int(v) for v in sup.heartbeats]
        if self._last is None or t <= self._last[0]:
            self._last = (t, status, hb)
            return [0.0] * len(status), [0.0] * len(hb)
        t0, s0, h0 = self._last
        dt = t - t0
        self._last = (t, status, hb)
        per_s = [(a - b) / dt for a, b in zip(status, s0, strict=True)]
        return per_s, [(a - b) / dt for a, b in zip(hb, h0, strict=True)]


def format_table(
    sup: NodeSupervisor,
    status_rate: list[float],
    hb_rate: list[float],
    bus: str,
    frames: int,
    rejected: dict[str, int],
) -> str:
    lines = [
        f"umarm monitor  bus {bus}  frames {frames}  rejected "
        + (", ".join(f"{k} {v}" for k, v in rejected.items() if v) or "none"),
        HEADER,
    ]
    for row, sr, hr in zip(sup.table(), status_rate, hb_rate, strict=True):
        p = "-" if row["pressure_kpa"] is None else f"{row['pressure_kpa']:.1f}"
        lines.append(
            f"VALVE_{row['node']:02d} {row['state']:16s} {p:>7s} {sr:8.1f} {hr:5.1f} {row['crc_errors']:5d} "
            f"{row['counter_errors']:5d} {row['emcy']:4d}  0x{row['fault_flags']:02x}  "
            + ("LOST" if row["lost"] else "")
        )
    return "\n".join(lines)
