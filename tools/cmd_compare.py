"""``umarm compare RUN_A RUN_B [--json]``: two run folders' figures side by side, with differences.

    umarm compare runs/demo-20261213-140000 runs/demo-20261213-141500
    umarm compare runs/hil/test_posture_hold-A runs/hil/test_posture_hold-B --json

A run folder is anything that recorded figures: ``metrics.json`` (HIL scenarios, ``hil_tests/harness``)
or ``summary.json`` (``umarm host``, ``umarm demo``). Both are brought to the same sections --
``metrics`` (tip error, compliance error, energy over the scored window, the same over the whole run,
pressures), ``timing`` (cycles, loop rate, deadline misses, compute and lateness percentiles),
``system`` (bus load, bench latency), ``can`` (frame counts), ``node_faults`` (EMCYs and faults per kind
and node, losses, E2E errors) -- so a HIL run and a demo run compare key by key; a HIL scenario's own
figures (detection times, chamber maxima, fault counts) come under ``scenario``. Only numbers are
compared; a key present on one side only shows "-" on the other.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from umarm_errors import UmarmError

SECTIONS = ("result", "metrics", "timing", "system", "can", "node_faults", "scenario")
# metrics.json keys that map to the common sections; every other key is the test's own figure
# (detection times, chamber maxima, flood counts, ...) and lands under ``scenario``
_HIL_COMMON = frozenset({"host_rc", "bench_rc", "host_metrics", "host_timing", "bus_load", "latency",
                         "bench_pacing", "host_can", "host_node_faults"})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_a", metavar="RUN_A", help="first run folder (metrics.json or summary.json)")
    parser.add_argument("run_b", metavar="RUN_B", help="second run folder")
    parser.add_argument("--json", action="store_true", help="print the comparison as one JSON object")


def load_run_metrics(folder: str | Path, label: str = "run") -> tuple[Path, dict[str, float]]:
    """(file read, flat ``section.key -> number``) of one run folder; UmarmError naming what is wrong."""
    root = Path(folder)
    if not root.is_dir():
        raise UmarmError(f"{label} {str(root)!r}: no such folder")
    for name in ("metrics.json", "summary.json"):
        path = root / name
        if path.is_file():
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise UmarmError(f"{label} {path}: not readable JSON: {exc}") from None
            if not isinstance(data, dict):
                raise UmarmError(f"{label} {path}: expected a JSON object, got {type(data).__name__}")
            flat = flatten(canonical(data, name))
            if not flat:
                raise UmarmError(f"{label} {path}: holds no metrics (no numbers in {', '.join(SECTIONS)})")
            return path, flat
    raise UmarmError(f"{label} {str(root)!r}: no metrics.json or summary.json (not a run folder?)")


def canonical(data: dict[str, Any], kind: str) -> dict[str, Any]:
    """The common sections of a ``metrics.json`` (HIL) or a ``summary.json`` (host, demo)."""
    if kind == "metrics.json":
        return {"result": {"exit_code": data.get("host_rc"), "bench_exit_code": data.get("bench_rc")},
                "metrics": data.get("host_metrics"), "timing": data.get("host_timing"),
                "system": {"bus_load": data.get("bus_load"), "bench_pacing": data.get("bench_pacing"),
                           "latency": data.get("latency")},
                "can": data.get("host_can"), "node_faults": data.get("host_node_faults"),
                "scenario": {k: v for k, v in data.items() if k not in _HIL_COMMON}}
    system = dict(data.get("system") or {})
    return {"result": {"exit_code": data.get("exit_code"), "startup_s": data.get("startup_s")},
            "metrics": data.get("metrics"), "timing": data.get("timing"), "system": system,
            "can": data.get("can"), "node_faults": data.get("node_faults")}


def flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, float]:
    """Numeric leaves (not booleans, not lists) under dotted keys."""
    out: dict[str, float] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, int | float) and not isinstance(v, bool):
            out[key] = v
    return out


def compare(a: dict[str, float], b: dict[str, float]) -> dict[str, dict[str, float | None]]:
    """Per key: a, b, b - a and (b - a) / |a| (None where a side is missing or a is 0)."""
    keys = list(a) + [k for k in b if k not in a]
    rows: dict[str, dict[str, float | None]] = {}
    for k in keys:
        va, vb = a.get(k), b.get(k)
        diff = vb - va if va is not None and vb is not None else None
        rel = diff / abs(va) if diff is not None and va not in (None, 0) and math.isfinite(va) else None
        rows[k] = {"a": va, "b": vb, "diff": diff, "rel": rel}
    return rows


def _num(v: float | None) -> str:
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.6g}"


def run(args: argparse.Namespace) -> int:
    path_a, a = load_run_metrics(args.run_a, "RUN_A")
    path_b, b = load_run_metrics(args.run_b, "RUN_B")
    rows = compare(a, b)
    if args.json:
        print(json.dumps({"run_a": str(path_a), "run_b": str(path_b), "metrics": rows}))
        return 0
    w = max(len(k) for k in rows)
    print(f"A = {path_a}\nB = {path_b}")
    print(f"{'metric':{w}s}  {'A':>12s}  {'B':>12s}  {'B - A':>12s}  {'change':>8s}")
    for k, r in rows.items():
        rel = "" if r["rel"] is None else f"{r['rel'] * 100:+.1f} %"
        print(f"{k:{w}s}  {_num(r['a']):>12s}  {_num(r['b']):>12s}  {_num(r['diff']):>12s}  {rel:>8s}")
    return 0
