"""``run_campaign``: every point of a campaign through an executor, each row recorded as it arrives.

The same code runs with local worker processes and on a Dask cluster: the executor only maps
``run_point`` over the points not yet in ``rows.jsonl``. A resumed campaign (the same ``--out``) skips
the points it has; ``summary.json`` and the tables are rebuilt from all rows at the end (and on an
interrupt, from what finished).
"""

from __future__ import annotations

import functools
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.campaign.executors import Executor
from bench.campaign.point import STATUS_ERROR, run_point
from bench.campaign.results import ResultStore, write_tables
from bench.campaign.spec import Campaign
from bench.campaign.stats import summary

SUMMARY = "summary.json"


@dataclass
class CampaignRun:
    campaign: Campaign
    out: Path
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    tables: list[Path]
    ran: int  # points run now (the rest came from an earlier, interrupted run)
    skipped: int
    wall_s: float
    where: str

    def report(self) -> dict[str, Any]:
        """What ``umarm campaign --json`` prints."""
        o = self.summary["overall"]
        return {"campaign": self.campaign.name, "points": len(self.campaign.points), "rows": len(self.rows),
                "ran": self.ran, "resumed_from_earlier": self.skipped, "errors": o["errors"],
                "passed": o["passed"], "pass_rate": o["pass_rate"], "pass_ci95": o["pass_ci95"],
                "cells": len(self.summary["cells"]), "wall_s": round(self.wall_s, 3),
                "runs_per_min": round(self.ran / self.wall_s * 60, 3) if self.wall_s > 0 else None,
                "executor": self.where, "out": str(self.out),
                "results": [str(p) for p in self.tables], "summary": str(self.out / SUMMARY)}


def error_row(point: Any, exc: BaseException) -> dict[str, Any]:
    return {"index": point.index, "point": point.key, "cell": point.cell, **point.params,
            "run_dir": str(Path("points") / point.key), "status": STATUS_ERROR, "passed": False,
            "failed": "", "error": f"{type(exc).__name__}: {exc}"}


def run_campaign(campaign: Campaign, out: Path, executor: Executor,
                 progress: Callable[[float, float], None] | None = None) -> CampaignRun:
    out = Path(out).resolve()
    (out / "points").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(campaign.path, out / "campaign.toml")
    store = ResultStore(out)
    have = store.done()
    rows = {k: v for k, v in have.items() if k in {p.key for p in campaign.points}}
    todo = [p for p in campaign.points if p.key not in rows]
    total = len(campaign.points)
    if progress is not None:
        progress(len(rows), total)
    t0 = time.monotonic()
    ran = 0
    try:
        for point, result in executor.run(functools.partial(run_point, out_root=str(out)), todo):
            row = result if isinstance(result, dict) else error_row(point, result)
            store.append(row)
            rows[point.key] = row
            ran += 1
            if progress is not None:
                progress(len(rows), total)
    finally:
        wall = time.monotonic() - t0
        all_rows = sorted(rows.values(), key=lambda r: r["index"])
        summ = summary(all_rows, campaign.metrics, campaign.axes, campaign.repeat)
        summ.update(campaign=campaign.name, points=total, rows=len(all_rows), wall_s=round(wall, 3),
                    executor=executor.where)
        (out / SUMMARY).write_text(json.dumps(summ, indent=1), encoding="utf-8")
        tables = write_tables(out, all_rows, campaign.axes) if all_rows else []
    return CampaignRun(campaign, out, all_rows, summ, tables, ran, total - len(todo), wall, executor.where)
