"""Per grid cell: how many runs, how many passed (with a 95 % Wilson score interval), and for each metric
mean / p50 / p95 / max, or for a yes/no metric its rate with the same interval. Pure maths on rows.

Why Wilson: a cell of 50 runs with 0 or 50 passes is common here, and the normal approximation gives a
zero-width interval there; Wilson's stays honest at the edges (0/50 -> [0, 7.1 %]).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials (n = 0: the whole [0, 1])."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (0.0 if k == 0 else max(0.0, mid - half)), (1.0 if k == n else min(1.0, mid + half))


def metric_stats(values: list[Any]) -> dict[str, Any]:
    vals = [v for v in values if v is not None and v != ""]
    if vals and all(isinstance(v, bool) for v in vals):
        k = sum(vals)
        lo, hi = wilson(k, len(vals))
        return {"n": len(vals), "count": k, "rate": k / len(vals), "ci95": [round(lo, 6), round(hi, 6)]}
    nums = np.array([float(v) for v in vals if isinstance(v, int | float) and math.isfinite(float(v))])
    if nums.size == 0:
        return {"n": 0}
    return {"n": int(nums.size), "mean": float(nums.mean()), "p50": float(np.percentile(nums, 50)),
            "p95": float(np.percentile(nums, 95)), "max": float(nums.max())}


def summarise(rows: list[dict[str, Any]], metrics: tuple[str, ...]) -> dict[str, Any]:
    """One block for a group of rows (a cell, or the whole campaign)."""
    ran = [r for r in rows if r.get("status") == "ok"]
    passed = sum(1 for r in ran if r.get("passed"))
    lo, hi = wilson(passed, len(rows))
    return {
        "runs": len(rows), "errors": len(rows) - len(ran), "passed": passed,
        "pass_rate": passed / len(rows) if rows else None, "pass_ci95": [round(lo, 6), round(hi, 6)],
        "metrics": {m: metric_stats([r.get(m) for r in ran]) for m in metrics},
    }


def summary(rows: list[dict[str, Any]], metrics: tuple[str, ...], params: tuple[str, ...],
            repeat: tuple[str, ...]) -> dict[str, Any]:
    """Per cell (rows sharing every non-repeat parameter) and overall; cells in point order."""
    cells: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(rows, key=lambda r: r["index"]):
        cells.setdefault(r["cell"], []).append(r)
    out = []
    for cell, group in cells.items():
        block = {"cell": cell, "params": {p: group[0].get(p) for p in params if p not in repeat}}
        block.update(summarise(group, metrics))
        out.append(block)
    return {"overall": summarise(rows, metrics), "cells": out}
