"""The PNG plots of a campaign (``umarm campaign``): a metric against a parameter, and histograms.

- ``vs``: per value of the x axis (and per group of ``by``), a yes/no metric's rate with its 95 % Wilson
  interval, or a number's mean with its p5..p95 band and its max -- false-stop rate vs loss rate, highest
  chamber pressure vs bias, tip RMSE vs anything;
- ``hist``: the metric's distribution over every run (per group of ``by``), e.g. detection times.

Without ``[[plots]]`` in the campaign file: each collected metric that varies against each axis that
varies (the repeat axes, seeds, excluded). Drawing only: the numbers come from ``bench.campaign.stats``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from bench.campaign.spec import Campaign, PlotSpec
from bench.campaign.stats import wilson
from tools.plotting import save_figure

MAX_DEFAULT_PLOTS = 24


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        return None
    return float(v)


def _varies(rows: list[dict[str, Any]], col: str) -> bool:
    return len({repr(r.get(col)) for r in rows}) > 1


def default_plots(campaign: Campaign, rows: list[dict[str, Any]]) -> list[PlotSpec]:
    xs = [a for a in campaign.axes if a not in campaign.repeat and _varies(rows, a)]
    ys = [m for m in campaign.metrics if _varies(rows, m)]
    out = [PlotSpec("vs", y, x) for x in xs for y in ys]
    if not xs:
        out = [PlotSpec("hist", y) for y in ys]
    return out[:MAX_DEFAULT_PLOTS]


def _file_name(spec: PlotSpec) -> str:
    parts = [spec.kind, spec.y]
    parts += [f"vs-{spec.x}"] if spec.x else []
    parts += [f"by-{spec.by}"] if spec.by else []
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", "-".join(parts)).strip("_") + ".png"


def _groups(rows: list[dict[str, Any]], by: str | None) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault("all" if by is None else f"{by} = {r.get(by)}", []).append(r)
    return out


def _plot_vs(ax: Any, spec: PlotSpec, rows: list[dict[str, Any]]) -> None:
    assert spec.x is not None
    values = list(dict.fromkeys(r.get(spec.x) for r in rows))
    numeric = all(_num(v) is not None for v in values)
    pos = {v: (float(v) if numeric else i) for i, v in enumerate(values)}
    for label, group in _groups(rows, spec.by).items():
        xs, mid, lo, hi, top = [], [], [], [], []
        for v in values:
            ys = [r.get(spec.y) for r in group if r.get(spec.x) == v and r.get(spec.y) not in (None, "")]
            if not ys:
                continue
            xs.append(pos[v])
            if all(isinstance(y, bool) for y in ys):
                k = sum(ys)
                a, b = wilson(k, len(ys))
                mid.append(k / len(ys))
                lo.append(a)
                hi.append(b)
                top.append(math.nan)
            else:
                arr = np.array([y for y in (_num(y) for y in ys) if y is not None])
                if arr.size == 0:
                    xs.pop()
                    continue
                mid.append(float(arr.mean()))
                lo.append(float(np.percentile(arr, 5)))
                hi.append(float(np.percentile(arr, 95)))
                top.append(float(arr.max()))
        if not xs:
            continue
        line = ax.plot(xs, mid, "o-", label=label if spec.by else None)[0]
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
        if not all(math.isnan(t) for t in top):
            ax.plot(xs, top, "v", color=line.get_color(), ms=4)
    if not numeric:
        ax.set_xticks(range(len(values)), [str(v) for v in values], rotation=30 if len(values) > 6 else 0)
    boolean = any(isinstance(r.get(spec.y), bool) for r in rows)
    ax.set_ylabel(f"{spec.y} rate (95 % Wilson interval)" if boolean else f"{spec.y} (mean, p5..p95, max v)")
    ax.set_xlabel(spec.x)
    if spec.by:
        ax.legend(fontsize=8)


def _plot_hist(ax: Any, spec: PlotSpec, rows: list[dict[str, Any]]) -> None:
    groups = _groups(rows, spec.by)
    data = {k: [y for y in (_num(r.get(spec.y)) for r in g) if y is not None] for k, g in groups.items()}
    allv = [v for vs in data.values() for v in vs]
    if not allv:
        ax.text(0.5, 0.5, f"no {spec.y} in any run", ha="center", transform=ax.transAxes)
        return
    lo, hi = min(allv), max(allv)
    bins = np.linspace(lo - 0.5, hi + 0.5, 2) if lo == hi else np.linspace(lo, hi, 21)
    for label, vs in data.items():
        ax.hist(vs, bins=bins, alpha=0.6, label=f"{label} ({len(vs)} runs)")
    missing = sum(1 for r in rows if _num(r.get(spec.y)) is None)
    ax.set_xlabel(spec.y + (f"  ({missing} run(s) without a value)" if missing else ""))
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)


def write_plots(campaign: Campaign, rows: list[dict[str, Any]], folder: Path) -> list[Path]:
    """Every plot of the campaign (its [[plots]], else the defaults) as PNGs in ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for spec in campaign.plots or default_plots(campaign, ok):
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        (_plot_vs if spec.kind == "vs" else _plot_hist)(ax, spec, ok)
        ax.set_title(f"{campaign.name}\n{len(ok)} runs", fontsize=9)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        out.append(save_figure(fig, folder / _file_name(spec)))
    return out
