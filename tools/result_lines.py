"""The result lines of a host run (``umarm host``, ``umarm demo``): read from its summary, never recomputed.

Why here: every figure has one definition (``host.metrics.RunMetrics``, ``HostApp.summary``); the commands
only format it, so stdout, ``summary.json`` and ``umarm compare`` cannot disagree.
"""

from __future__ import annotations

from typing import Any


def verdict(summary: dict[str, Any]) -> str:
    """One line: how the run ended, and "degraded" with what went wrong when it finished anyway."""
    code, faults = summary.get("exit_code"), summary["node_faults"]["degraded"]
    if code == 0:
        return ("task finished, DEGRADED: " + "; ".join(faults)) if faults else "task finished, no node fault"
    return f"stopped (exit {code}): {summary.get('stop_cause')}" + (
        f"; node faults: {'; '.join(faults)}" if faults else "")


def figure_lines(summary: dict[str, Any]) -> list[str]:
    """Tip RMSE, compliance error, loop rate, deadline misses and node faults, one per line."""
    from host.metrics import headline

    m, t = summary["metrics"], summary["timing"]
    figs, scored = headline(m)
    if not m["control_cycles"]:
        over = "no control cycle ran"
    elif scored:
        over = f"t >= {m['scored_from_s']:g} s"
    else:
        over = "the whole run (it stopped before the scored window)"

    def fmt(v: Any, spec: str) -> str:
        return "n/a" if v is None else format(v, spec)

    faults = summary["node_faults"]["degraded"]
    rate = t.get("loop_rate_hz")
    return [
        f"figures over        {over}, {m['control_cycles']} control cycles",
        f"tip RMSE            {fmt(figs['tip_rmse_mm'], '.1f')} mm "
        f"(max {fmt(figs['tip_error_max_mm'], '.1f')} mm)",
        f"compliance error    {fmt(figs['compliance_error_mean'], '.3f')} (mean, a fraction of the target)",
        f"loop rate           {fmt(rate, '.1f')} Hz of {summary['rate_hz']:g}, deadline misses "
        f"{t['deadline_misses']}, skipped cycles {t['skipped_cycles']}",
        f"node faults         {'; '.join(faults) if faults else 'none'}",
    ]
