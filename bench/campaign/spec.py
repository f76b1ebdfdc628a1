"""The campaign file: which scenario points to run and what to make of them (TOML, validated at load).

Layout (docs/hil.md, "Campaigns")::

    [campaign]
    name = "node loss"
    scenarios = ["../scenarios/hil/node_dropout.toml"]   # relative to this file; several = an axis
    repeat = ["seed"]           # axes that repeat a cell (default: seed); every other axis makes cells

    [grid]                      # every combination of these (a dotted path into the scenario document)
    "faults[0].nodes" = "each"  # nodes 1..24, one at a time
    "faults[0].probability" = [0.005, 0.01, 0.02, 0.05]
    "hil.host.supervision.policy" = ["go-safe", "hold-others"]
    seed = { count = 50 }       # seeds 0..49 (start = 0); seed is short for scenario.seed
    "hil.duration_s" = 3.0      # a single value: set on every point

    [sample]                    # optional: random points (drawn once, from sample.seed), x the grid
    count = 20
    seed = 1
    "faults[0].bias_kpa" = { uniform = [-60.0, 60.0] }   # or log_uniform, integers = [lo, hi], choice

    [pass]                      # the per-run criteria, the [expect] layout of bench.hil_case (replaces
    exit_code = 3               # the scenarios' own [expect]; absent: theirs)

    [metrics]
    collect = ["stopped", "detect_ms", "max_chamber_kpa_max"]   # summarised per cell (default: METRICS)

    [[plots]]                   # optional (default: each collected metric against each varied axis)
    kind = "vs"                 # or "hist"
    x = "faults[0].probability"
    y = "stopped"
    by = "hil.host.supervision.policy"

Why every point is parsed at load: a campaign of 1,200 runs that fails at point 700 on a typo wastes an
hour; here a bad path or value fails in a second, naming the campaign file, the point and the field.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbc.names import N_NODES
from umarm_config import Fields, read_toml
from umarm_errors import ConfigError

# Derived per-run metrics (bench.campaign.point.derived) and the scalar figures of `umarm hil --json`.
DERIVED = ("stopped", "detect_ms", "detect_cycles", "max_chamber_kpa_max", "fault_chamber_kpa_max",
           "residual_found", "residual_detect_cycles", "lost_count")
FIGURES = ("exit_code", "cycles", "deadline_misses", "limit_violations", "frames_unaccounted", "tip_rmse_mm",
           "sim_time_s", "supervision_lost_after_cycles", "loop_rate_hz")
METRICS = ("stopped", "detect_ms", "detect_cycles", "max_chamber_kpa_max", "tip_rmse_mm", "limit_violations",
           "frames_unaccounted", "deadline_misses", "residual_found", "residual_detect_cycles", "lost_count")
SAMPLERS = ("uniform", "log_uniform", "integers", "choice")
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_-]*)(?:\[(\d+)\])?$")
MAX_POINTS = 100_000


@dataclass(frozen=True)
class Axis:
    """One varied (or fixed) field: its dotted path and the values a point takes."""

    name: str  # as written in the campaign file (the result column)
    path: tuple[tuple[str, int | None], ...]  # (key, index) segments into the scenario document
    values: tuple[Any, ...]  # the column values; ``each`` on nodes: node numbers
    nodes_each: bool = False  # the column value n is set as [n]


@dataclass(frozen=True)
class Point:
    """One run: a base scenario's document with the axes' values set (the worker parses it again)."""

    index: int
    key: str  # a digest of the inputs: names the run folder, and a resumed campaign skips keys it has
    scenario_path: str
    params: dict[str, Any]  # column -> value, in the campaign's axis order
    cell: str  # the non-repeat params, as text: the summary's group
    document: dict[str, Any]  # the scenario TOML document with the values set
    detect_fault: int = 0


@dataclass(frozen=True)
class PlotSpec:
    kind: str  # "vs" or "hist"
    y: str
    x: str | None = None
    by: str | None = None


@dataclass(frozen=True)
class Campaign:
    name: str
    path: Path
    points: tuple[Point, ...]
    axes: tuple[str, ...]  # parameter columns, in order (``scenario`` first when there are several)
    repeat: tuple[str, ...]
    metrics: tuple[str, ...]
    plots: tuple[PlotSpec, ...] = ()
    description: str = ""
    has_pass: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


def parse_path(name: str, where: Fields) -> tuple[tuple[str, int | None], ...]:
    """``faults[0].probability`` -> (("faults", 0), ("probability", None)); ``seed`` is scenario.seed."""
    if name == "seed":
        return (("scenario", None), ("seed", None))
    out = []
    for seg in name.split("."):
        m = _SEGMENT.match(seg)
        if m is None:
            raise ConfigError(f"{where.source}: {where.prefix}.{name!r}: expected a dotted path into the "
                              "scenario file, like \"faults[0].probability\" or \"hil.duration_s\"")
        out.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return tuple(out)


def _grid_axis(name: str, value: Any, f: Fields) -> Axis:
    path = parse_path(name, f)
    where = f'{f.prefix}."{name}"'
    if isinstance(value, str) and value == "each":
        if path[-1][0] != "nodes" or path[-1][1] is not None:
            raise ConfigError(f"{f.source}: {where} = 'each': expected a nodes field (\"faults[k].nodes\")")
        return Axis(name, path, tuple(range(1, N_NODES + 1)), nodes_each=True)
    if isinstance(value, dict):
        sub = Fields(value, f.source, where)
        sub.reject_unknown(["count", "start"])
        count = sub.integer("count", lo=1, hi=MAX_POINTS)
        start = sub.integer("start", default=0, lo=0)
        return Axis(name, path, tuple(range(start, start + count)))
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"{f.source}: {where} = []: expected at least one value")
        return Axis(name, path, tuple(value))
    return Axis(name, path, (value,))


def _sample_axis(name: str, value: Any, f: Fields, count: int, rng: Any) -> Axis:
    path = parse_path(name, f)
    where = f'{f.prefix}."{name}"'
    if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in SAMPLERS:
        raise ConfigError(f"{f.source}: {where} = {value!r}: expected one of "
                          f"{', '.join('{' + s + ' = ...}' for s in SAMPLERS)}")
    kind, arg = next(iter(value.items()))
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise ConfigError(f"{f.source}: {where}.choice = {arg!r}: expected a non-empty list of values")
        return Axis(name, path, tuple(arg[int(i)] for i in rng.integers(0, len(arg), count)))
    ok = (isinstance(arg, list) and len(arg) == 2
          and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in arg)
          and arg[0] < arg[1])
    if not ok or (kind == "log_uniform" and arg[0] <= 0) or (
            kind == "integers" and not all(isinstance(v, int) for v in arg)):
        what = {"integers": "two integers lo < hi", "log_uniform": "two numbers 0 < lo < hi"}.get(
            kind, "two finite numbers lo < hi")
        raise ConfigError(f"{f.source}: {where}.{kind} = {arg!r}: expected {what}")
    lo, hi = arg
    if kind == "uniform":
        vals: list[Any] = [float(v) for v in rng.uniform(lo, hi, count)]
    elif kind == "log_uniform":
        vals = [float(math.exp(v)) for v in rng.uniform(math.log(lo), math.log(hi), count)]
    else:
        vals = [int(v) for v in rng.integers(lo, hi + 1, count)]
    return Axis(name, path, tuple(vals))


def set_field(doc: dict[str, Any], axis: Axis, value: Any, source: str) -> None:
    """Set ``value`` at the axis's path in ``doc``: tables are created as needed, array items must exist."""
    node: Any = doc
    walked = []
    for depth, (key, index) in enumerate(axis.path):
        last = depth == len(axis.path) - 1
        walked.append(key if index is None else f"{key}[{index}]")
        if not isinstance(node, dict):
            raise ConfigError(f"{source}: {'.'.join(walked[:-1])} is not a table in the scenario")
        if index is None:
            if last:
                node[key] = [value] if axis.nodes_each else value
                return
            node = node.setdefault(key, {})
            continue
        items = node.get(key)
        if not isinstance(items, list) or index >= len(items):
            have = len(items) if isinstance(items, list) else 0
            raise ConfigError(f"{source}: {'.'.join(walked)}: the scenario has {have} item(s) of {key!r}")
        if last:
            items[index] = value
            return
        node = items[index]


def _cell_text(params: dict[str, Any], repeat: tuple[str, ...]) -> str:
    parts = [f"{k}={json.dumps(v)}" for k, v in params.items() if k not in repeat]
    return ", ".join(parts) or "all"


def point_key(scenario_path: str, params: dict[str, Any], task: Any) -> str:
    blob = json.dumps({"scenario": scenario_path, "params": params, "task": task}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def load_campaign(path: str | Path, count: int | None = None, validate: bool = True) -> Campaign:
    """Read and validate a campaign file into its points. ``count`` replaces the count of every
    ``{count = N}`` axis (a smaller run of the same campaign: ``umarm campaign --count``)."""
    import numpy as np

    p = Path(path)
    data = read_toml(p, "campaign")
    src = str(p)
    top = Fields(data, src)
    top.reject_unknown(["campaign", "grid", "sample", "pass", "metrics", "plots"])
    head = top.sub("campaign", required=True)
    head.reject_unknown(["name", "description", "scenarios", "repeat", "task"])
    name = head.string("name", default=p.stem)
    description = head.string("description", default="")
    scen = head.table.get("scenarios")
    if isinstance(scen, str):
        scen = [scen]
    if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
        raise head.fail("scenarios", scen, "a list of scenario files (relative to the campaign file)")
    bases = []
    for s in scen:
        sp = (p.parent / s) if not Path(s).is_absolute() else Path(s)
        if not sp.is_file():
            raise head.fail("scenarios", s, f"a scenario file ({sp} does not exist)")
        bases.append(sp)
    task = head.table.get("task")
    if task is not None and not isinstance(task, str):
        raise head.fail("task", task, "a task name or a TOML path relative to the campaign file")
    if isinstance(task, str) and task.endswith(".toml") and (p.parent / task).is_file():
        task = str((p.parent / task).resolve())
    repeat_raw = head.table.get("repeat", ["seed"])
    if not isinstance(repeat_raw, list) or not all(isinstance(r, str) for r in repeat_raw):
        raise head.fail("repeat", repeat_raw, "a list of axis names")

    grid = top.sub("grid")
    axes: list[Axis] = [_grid_axis(k, v, grid) for k, v in grid.table.items()]
    if count is not None:
        axes = [Axis(a.name, a.path, tuple(range(a.values[0], a.values[0] + count)))
                if isinstance(grid.table[a.name], dict) else a for a in axes]
    sample = top.sub("sample")
    samples: list[Axis] = []
    n_samples = 1
    if sample.table:
        n_samples = sample.integer("count", lo=1, hi=MAX_POINTS)
        rng = np.random.default_rng(sample.integer("seed", default=0, lo=0))
        samples = [_sample_axis(k, v, sample, n_samples, rng)
                   for k, v in sample.table.items() if k not in ("count", "seed")]
    names = [a.name for a in axes + samples]
    dupes = {n for n in names if names.count(n) > 1}
    if dupes:
        raise ConfigError(f"{src}: axis {sorted(dupes)[0]!r} is given in both [grid] and [sample]")
    columns = (["scenario"] if len(bases) > 1 else []) + names
    for r in repeat_raw:
        if r not in columns and r != "seed":
            raise head.fail("repeat", r, f"an axis of this campaign ({', '.join(columns)})")
    repeat = tuple(repeat_raw)
    fixed = tuple(a.name for a in axes if len(a.values) == 1)  # set on every point: no cell of their own

    pass_table = top.table.get("pass")
    if pass_table is not None and not isinstance(pass_table, dict):
        raise top.fail("pass", pass_table, "a table of criteria (the [expect] fields of a HIL case)")
    metrics_f = top.sub("metrics")
    metrics_f.reject_unknown(["collect"])
    collect = metrics_f.table.get("collect", list(METRICS))
    if not isinstance(collect, list) or not all(isinstance(m, str) for m in collect):
        raise metrics_f.fail("collect", collect, "a list of metric names")
    for m in collect:
        if m not in DERIVED + FIGURES:
            raise metrics_f.fail("collect", m, f"one of {', '.join(DERIVED + FIGURES)}")
    plots = []
    for pf in top.subs("plots"):
        pf.reject_unknown(["kind", "x", "y", "by"])
        kind = pf.string("kind", choices=("vs", "hist"))
        y = pf.string("y")
        if y not in collect:
            raise pf.fail("y", y, f"a collected metric ({', '.join(collect)})")
        x = pf.string("x", default="") or None
        by = pf.string("by", default="") or None
        if kind == "vs" and x is None:
            raise ConfigError(f"{src}: missing field {pf.where('x')!r} (the axis a 'vs' plot runs along)")
        for k, v in (("x", x), ("by", by)):
            if v is not None and v not in columns:
                raise pf.fail(k, v, f"an axis of this campaign ({', '.join(columns)})")
        plots.append(PlotSpec(kind, y, x, by))

    combos = list(itertools.product(*(a.values for a in axes)))
    total = len(bases) * len(combos) * n_samples
    if total > MAX_POINTS:
        raise ConfigError(f"{src}: {total} points: expected at most {MAX_POINTS}")
    points = []
    base_docs = {b: read_toml(b, "scenario") for b in bases}
    for base in bases:
        rel = _rel(base, p)
        for combo in combos:
            for s in range(n_samples):
                doc = copy.deepcopy(base_docs[base])
                if pass_table is not None:
                    doc["expect"] = copy.deepcopy(pass_table)
                if task is not None:
                    doc.setdefault("hil", {})["task"] = task
                params: dict[str, Any] = {"scenario": base.stem} if len(bases) > 1 else {}
                values = list(zip(axes, combo, strict=True)) + [(a, a.values[s]) for a in samples]
                where = f"{src}: point {len(points)} on {rel}"
                for axis, value in values:
                    set_field(doc, axis, value, where)
                    params[axis.name] = value
                key = point_key(rel, params, task)
                detect = doc.get("expect", {}).get("detect_fault", 0)
                cell = _cell_text(params, repeat + fixed)
                points.append(Point(len(points), key, str(base), params, cell, doc,
                                    detect if isinstance(detect, int) else 0))
    if validate:
        _validate(points, src)
    return Campaign(name, p, tuple(points), tuple(columns), repeat, tuple(collect), tuple(plots),
                    description, pass_table is not None)


def _rel(path: Path, campaign: Path) -> str:
    """The scenario as the campaign file names it (relative to its folder): a point's key does not depend
    on the folder the command runs from."""
    return os.path.relpath(path.resolve(), campaign.resolve().parent)


def _validate(points: list[Point], src: str) -> None:
    """Parse every point's scenario and HIL case (the worker does it again: a point is its document)."""
    from bench.campaign.point import parse_point
    from dbc.protocol import load_protocol

    names = tuple(m.name for m in load_protocol().messages)
    seen: set[str] = set()
    for pt in points:
        if pt.key in seen:
            raise ConfigError(f"{src}: point {pt.index} ({pt.cell}) appears twice: every point must differ")
        seen.add(pt.key)
        try:
            parse_point(pt, names)
        except ConfigError as exc:
            params = ", ".join(f"{k}={v!r}" for k, v in pt.params.items())
            raise ConfigError(f"{src}: point {pt.index} ({params}): {exc}") from None
