"""The campaign's result files: ``rows.jsonl`` (one line per finished point, appended and flushed at once:
the record a resumed campaign reads) and, from it, ``results.csv`` and ``results.parquet`` (when pyarrow
is importable; rerun-sdk already brings it in). I/O only.

Why JSON lines first: a row's columns depend on its scenario (the number of faults, the figures present),
so a CSV header is only known at the end; one appended line per point survives an interrupt whole.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

ROWS, CSV, PARQUET = "rows.jsonl", "results.csv", "results.parquet"
LEAD = ("index", "point", "cell", "status", "passed", "failed", "error")


class ResultStore:
    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.path = self.out / ROWS

    def done(self) -> dict[str, dict[str, Any]]:
        """Rows already recorded, by point key (a torn last line, from a kill mid-write, is dropped)."""
        rows: dict[str, dict[str, Any]] = {}
        if not self.path.exists():
            return rows
        text = self.path.read_text(encoding="utf-8")
        if text and not text.endswith("\n"):  # the torn line stays; the next row starts on its own line
            with self.path.open("a", encoding="utf-8") as fh:
                fh.write("\n")
        for line in text.splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and "point" in row:
                rows[row["point"]] = row
        return rows

    def append(self, row: dict[str, Any]) -> None:
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(row, default=str) + "\n")
            fh.flush()


def columns(rows: list[dict[str, Any]], params: tuple[str, ...]) -> list[str]:
    """The lead columns, the campaign's parameters and seed, then every other column in first-seen order."""
    cols = list(LEAD) + [p for p in params if p not in LEAD]
    if "seed" not in cols:
        cols.append("seed")
    seen = set(cols)
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def _cell(v: Any) -> Any:
    if isinstance(v, list | dict):
        return json.dumps(v)
    return "" if v is None else v


def write_tables(out: Path, rows: list[dict[str, Any]], params: tuple[str, ...]) -> list[Path]:
    """results.csv always, results.parquet when pyarrow is there; rows in point order."""
    rows = sorted(rows, key=lambda r: r["index"])
    cols = columns(rows, params)
    paths = [out / CSV]
    with paths[0].open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return paths
    table = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        vals = [json.dumps(v) if isinstance(v, list | dict) else v for v in vals]
        kinds = {type(v) for v in vals if v is not None}
        if kinds == {int, float}:
            vals = [None if v is None else float(v) for v in vals]
        elif len(kinds) > 1:
            vals = [None if v is None else str(v) for v in vals]
        table[c] = vals
    pq.write_table(pa.table(table), out / PARQUET)
    paths.append(out / PARQUET)
    return paths
