"""One campaign point, run in a worker: the HIL case of its scenario document, as one result row.

Why a row is built here and not in the parent: the worker has the figures in memory, and what crosses the
process (or network) boundary is then one small dict of plain values. Everything in a row except
``wall_time_s`` is a function of the point's inputs (virtual time), so 1 and N workers give the same rows.
A point that raises is a row with ``status = "error"`` and the error's text: it never ends the campaign.
"""

from __future__ import annotations

import contextlib
import json
import time
import traceback
from pathlib import Path
from typing import Any

from bench.campaign.spec import Point

VOLATILE = ("wall_time_s", "point_wall_s")  # depend on the machine, not on the inputs
STATUS_OK, STATUS_ERROR = "ok", "error"


def parse_point(point: Point, message_names: tuple[str, ...] | None = None) -> Any:
    """The point's (Scenario, HilCase); ConfigError on a bad value, naming the base scenario and field."""
    from bench.hil_case import parse_case
    from bench.scenario import parse_scenario

    sc = parse_scenario(point.document, point.scenario_path, message_names)
    return sc, parse_case(sc, point.scenario_path)


def derived(figures: dict[str, Any], detect_fault: int) -> dict[str, Any]:
    """The per-run metrics a campaign summarises that ``umarm hil`` gives only as lists."""
    dets = figures.get("detections") or []
    det = dets[detect_fault] if 0 <= detect_fault < len(dets) else {}
    res = figures.get("residuals") or {}
    chamber = figures.get("max_chamber_kpa") or []
    return {
        "stopped": figures.get("exit_code") == 3,
        "detect_ms": det.get("detect_ms"),
        "detect_cycles": det.get("detect_cycles"),
        "max_chamber_kpa_max": max(chamber) if chamber else None,
        # the faulted node(s) of faults[detect_fault]: what a sensor fault does to its own chamber
        "fault_chamber_kpa_max": max((chamber[n - 1] for n in det.get("node") or [] if 0 < n <= len(chamber)),
                                     default=None),
        "residual_found": bool(res.get("faults")),
        "residual_detect_cycles": res.get("detect_cycles"),
        "lost_count": len(figures.get("lost_nodes") or []),
    }


def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """Tables become dotted columns, arrays of tables indexed ones (``detections[0].detect_ms``), other
    arrays one JSON text column (node lists, per-node pressures: their length varies)."""
    out: dict[str, Any] = {}
    if isinstance(value, dict):
        for k, v in value.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        for i, v in enumerate(value):
            out.update(flatten(v, f"{prefix}[{i}]"))
    elif isinstance(value, list):
        out[prefix] = json.dumps(value)
    else:
        out[prefix] = value
    return out


def run_point(point: Point, out_root: str) -> dict[str, Any]:
    """Run ``point`` into ``out_root/points/<key>``; its row (never raises for a failing run)."""
    from bench.hil_case import run_parsed

    t0 = time.monotonic()
    run_dir = Path(out_root) / "points" / point.key
    row: dict[str, Any] = {"index": point.index, "point": point.key, "cell": point.cell, **point.params,
                           "run_dir": str(Path("points") / point.key)}
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "point.json").write_text(json.dumps(
            {"scenario": point.scenario_path, "params": point.params, "document": point.document},
            indent=1, default=str), encoding="utf-8")
        sc, case = parse_point(point)
        row["seed"] = sc.seed
        # the host and the bench print their progress lines; keep them in the point's folder
        with open(run_dir / "console.log", "w", encoding="utf-8") as log, \
                contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            result = run_parsed(sc, case, run_dir, clock="virtual")
        figures = dict(result.figures)
        figures.pop("expectations")
        failed = [e["name"] for e in result.failed]
        figures["run_dir"] = row["run_dir"]
        row.update(status=STATUS_OK, passed=result.ok, failed=",".join(failed), error="")
        row.update(derived(figures, case.detect_fault))
        row.update(flatten(figures))
    except Exception as exc:  # any failure of one point is its row, never the campaign's end
        row.update(status=STATUS_ERROR, passed=False, failed="", error=f"{type(exc).__name__}: {exc}")
        with contextlib.suppress(OSError):
            (run_dir / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
    row["point_wall_s"] = round(time.monotonic() - t0, 3)
    return row
