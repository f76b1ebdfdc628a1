"""Structured fuzzing of every TOML file umarm reads: host configuration, task, scenario (with its HIL
case), arm morphology and node parameters.

Each example starts from a valid document (a shipped file, or for the host configuration one with every
field), applies one to three mutations -- a value of the wrong type, a number out of range or NaN/inf/
huge, a key removed or an unknown one added, a value buried in deep nesting, an empty or very long
string, a date -- and writes it to a file; or it damages the file's text itself (cut short, random
bytes, not UTF-8, a byte-order mark, nesting thousands deep). The reader must either accept the file or
raise ``UmarmError`` (``ConfigError``) with one line naming the file: never another exception.
"""

from __future__ import annotations

import datetime
import json
import math
import re
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from bench.scenario import SCENARIO_DIR, load_scenario
from host.config import load_host_config
from host.controller.ic import IcConfig
from host.controller.ik import IkConfig
from host.model.arm import load_arm
from host.model.morphology_file import ARMS_DIR
from host.tasks.spec import load_task, shipped_tasks
from node_emulator.config import DEFAULT_PATH as NODE_PARAMS
from node_emulator.config import load_config
from tests.fuzz.common import BUDGET, STATS, Stats
from umarm_errors import UmarmError

# -- a minimal TOML writer (inline tables and arrays: every value the fuzz makes has a spelling) --------
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k, ensure_ascii=False)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, datetime.datetime | datetime.date | datetime.time):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dumps(doc: dict[str, Any]) -> str:
    return "".join(f"{_key(k)} = {_value(v)}\n" for k, v in doc.items())


# -- the readers and their valid documents ----------------------------------------------------------
def host_config_doc() -> dict[str, Any]:
    ik, ic = IkConfig(), IcConfig()
    return {
        "controller": {
            "ik": {k: getattr(ik, k) for k in ("gain", "damping", "max_step_rad", "limit_margin_rad",
                                               "barrier_gain", "posture_gain")},
            "ic": {k: getattr(ic, k) for k in ("damping", "barrier_weight", "energy_gain", "max_step",
                                               "boundary_fraction", "margin")},
            "angle_loop": {"kp": 40.0, "ki": 300.0, "kd": 8.0, "out_limit": 150.0, "i_limit": 100.0,
                           "d_cutoff_hz": 3.0},
            "energy_loop": {"kp": 0.3, "ki": 2.0, "kd": 0.0, "out_limit": 80.0, "i_limit": 60.0,
                            "d_cutoff_hz": 15.0},
            "p_min_kpa": 0.0, "p_max_kpa": 400.0, "slew_kpa_per_s": 1500.0, "ramp_s": 2.0, "safe_kpa": 0.0,
            "gravity": True, "feedforward": True, "posture_energy_gain": 1.0, "measured_compliance_every": 1,
        },
        "supervision": {"nodes": [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21,
                                  22, 23, 24],
                        "lost_after_cycles": 3, "policy": "go-safe",
                        "startup_timeout_s": 5.0, "node_vent_s": 0.5, "stop_ramp_s": 0.3,
                        "bus_fault_fraction": 0.5},
        "residuals": {"enabled": True, "policy": "stop", "filter_s": 0.03, "allowance_kpa": 20.0,
                      "decision_kpa_s": 0.2, "onset_s": 1.0},
        "pose": {"timeout_s": 0.25, "startup_timeout_s": 5.0},
        "timing": {"spin_s": 0.001},
        "logging": {"trace_format": "asc", "rrd": True, "rrd_every": 5},
    }


def _parsed(paths: list[Path]) -> list[dict[str, Any]]:
    return [tomllib.loads(p.read_text(encoding="utf-8")) for p in sorted(paths)]


READERS: dict[str, tuple[Callable[[Path], object], Callable[[], list[dict[str, Any]]]]] = {
    "host config": (load_host_config, lambda: [host_config_doc()]),
    "task": (load_task, lambda: _parsed(list(shipped_tasks().values()))),
    "scenario": (load_scenario, lambda: _parsed(list(SCENARIO_DIR.glob("*.toml")))),
    "hil case": (load_scenario, lambda: _parsed(list((SCENARIO_DIR / "hil").glob("*.toml")))),
    "morphology": (load_arm, lambda: _parsed(list(ARMS_DIR.glob("*.toml")))),
    "node config": (load_config, lambda: _parsed([NODE_PARAMS])),
}
_DOCS: dict[str, list[dict[str, Any]]] = {}


def docs(reader: str) -> list[dict[str, Any]]:
    if reader not in _DOCS:
        _DOCS[reader] = READERS[reader][1]()
    return _DOCS[reader]


# -- mutations --------------------------------------------------------------------------------------
ODD_NUMBERS = [0, -1, 1, -0.0, 0.5, 1e-300, -1e-300, 1e300, -1e300, 2**63 - 1, -(2**63), 10**30, 10**400,
               -(10**400), math.nan, math.inf, -math.inf, 24, 25, 511.5, 511.6, 1000, 1_000_001, 0.04]
scalars = st.one_of(
    st.booleans(),
    st.sampled_from(ODD_NUMBERS),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.just("x" * 5000),
    st.just(""),
    st.datetimes(timezones=st.none() | st.just(datetime.UTC)),
    st.dates(),
    st.times(),
)
# Keys as a user (or a damaged file) can spell them: line breaks, quotes, dots, spaces, non-ASCII.
keys = st.one_of(st.text(max_size=10), st.sampled_from(["\n", "a\nb", "\r", "\u2028", "x y", "a.b", "\"",
                                                       "ä", "\x7f", "[x]"]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(keys, inner, max_size=3), max_leaves=8)


def _nodes(doc: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _nodes(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _nodes(v, (*path, i))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _copy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


def mutate(draw: st.DrawFn, doc: dict[str, Any]) -> str:
    """Apply one mutation in place; returns what it did (for the failure report)."""
    path = draw(st.sampled_from(_nodes(doc)))
    parent = _get(doc, path[:-1]) if path else None
    target = _get(doc, path)
    op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "unknown_key", "rename", "nest",
                               "empty", "duplicate"]))
    if op == "replace" and path:
        parent[path[-1]] = draw(values)
    elif op == "delete" and path:
        del parent[path[-1]]
    elif op == "unknown_key" and isinstance(target, dict):
        target[draw(keys)] = draw(values)
    elif op == "rename" and path and isinstance(path[-1], str):
        parent[draw(keys)] = parent.pop(path[-1])
    elif op == "nest" and path:
        v = target
        for _ in range(draw(st.integers(1, 40))):
            v = [v] if draw(st.booleans()) else {"a": v}
        parent[path[-1]] = v
    elif op == "empty" and path:
        parent[path[-1]] = type(target)() if isinstance(target, list | dict | str) else []
    elif op == "duplicate" and isinstance(target, list) and target:
        target.append(_copy(target[0]))
    else:
        return "none"
    return f"{op} {'.'.join(map(str, path))}"


def damage(draw: st.DrawFn, text: str) -> bytes:
    """The file's bytes damaged: not TOML, not UTF-8, or nested too deep to parse."""
    raw = text.encode("utf-8")
    how = draw(st.sampled_from(["cut", "bytes", "latin1", "bom", "deep_array", "deep_table", "nul",
                                "empty", "huge_int"]))
    if how == "cut":
        return raw[:draw(st.integers(0, len(raw)))]
    if how == "bytes":
        at = draw(st.integers(0, len(raw)))
        return raw[:at] + draw(st.binary(min_size=1, max_size=8)) + raw[at:]
    if how == "latin1":
        return b"# \xe9t\xe9 \xff\xfe\n" + raw
    if how == "bom":
        return b"\xef\xbb\xbf" + raw
    if how == "deep_array":
        n = draw(st.sampled_from([50, 500, 5000, 50_000]))
        return raw + b"deep = " + b"[" * n + b"]" * n + b"\n"
    if how == "deep_table":
        n = draw(st.sampled_from([50, 500, 5000]))
        return raw + b"deep = " + b"{a = " * n + b"1" + b"}" * n + b"\n"
    if how == "nul":
        return raw + b"\0"
    if how == "huge_int":
        return raw + b"huge = 1" + b"0" * draw(st.sampled_from([20, 400, 5000])) + b"\n"
    return b""


# -- the property -----------------------------------------------------------------------------------
def check_reader(reader: str, path: Path, what: str) -> None:
    """The reader accepts the file, or says in one line what is wrong with which file."""
    load = READERS[reader][0]
    stats = STATS.setdefault(f"TOML {reader}", TomlStats())
    try:
        load(path)
    except UmarmError as exc:
        msg = str(exc)
        assert len(msg.splitlines()) == 1, f"{what}: not one line: {msg!r}"
        assert str(path) in msg or path.name in msg, f"{what}: the error does not name the file: {msg!r}"
        stats.rejected += 1
    else:
        stats.accepted += 1
    stats.examples += 1


class TomlStats(Stats):
    def line(self, name: str) -> str:
        return (f"{name}: {self.examples} files, {self.accepted} accepted, {self.rejected} rejected (one "
                "line each)")


@pytest.mark.parametrize("reader", list(READERS))
def test_the_valid_documents_load(reader: str, tmp_path: Path) -> None:
    """The fuzz starts from documents the readers accept (so a mutation is what makes a file bad)."""
    for k, doc in enumerate(docs(reader)):
        path = tmp_path / f"doc{k}.toml"
        path.write_text(dumps(doc), encoding="utf-8")
        READERS[reader][0](path)


@pytest.mark.parametrize("reader", list(READERS))
@settings(max_examples=BUDGET.toml_examples)
@given(data=st.data())
def test_toml_fuzz(reader: str, data: st.DataObject, tmp_path_factory: pytest.TempPathFactory) -> None:
    doc = _copy(data.draw(st.sampled_from(docs(reader)), label="document"))
    done = [mutate(data.draw, doc) for _ in range(data.draw(st.integers(1, 3), label="mutations"))]
    text = dumps(doc)
    raw = damage(data.draw, text) if data.draw(st.integers(0, 4), label="damage") == 0 else text.encode()
    path = tmp_path_factory.mktemp("toml") / "fuzz.toml"
    path.write_bytes(raw)
    check_reader(reader, path, f"{reader} after {done}")


@pytest.mark.parametrize("reader", list(READERS))
@pytest.mark.parametrize("what", ["missing", "directory", "not utf-8", "deep", "huge int", "nan", "date",
                                  "key with a line break", "table as a value", "5000 digits"])
def test_toml_regressions(reader: str, what: str, tmp_path: Path) -> None:
    """The defects the fuzz found, one plain case each (see docs/hil.md, "Fuzzing")."""
    path = tmp_path / "case.toml"
    text = dumps(docs(reader)[0])
    if what == "missing":
        pass
    elif what == "directory":
        path.mkdir()
    elif what == "not utf-8":
        path.write_bytes(b"# \xe9t\xe9\n" + text.encode())
    elif what == "5000 digits":  # tomllib's int() refuses more than 4300 digits with a ValueError
        path.write_bytes(text.encode() + b"long = 1" + b"0" * 5000 + b"\n")
    elif what == "deep":
        path.write_bytes(text.encode() + b"deep = " + b"[" * 5000 + b"]" * 5000 + b"\n")
    elif what == "key with a line break":  # an unknown key, or a name (muscle type, profile) with "\n"
        doc = _copy(docs(reader)[0])
        first = next(k for k, v in doc.items() if isinstance(v, dict))
        doc[first]["bad\nkey"] = {"x": 1}
        doc["bad\nkey"] = 1
        path.write_text(dumps(doc), encoding="utf-8")
    elif what == "table as a value":  # every string of the document replaced by a table
        doc = _copy(docs(reader)[0])
        for p in _nodes(doc):
            if p and isinstance(_get(doc, p), str):
                _get(doc, p[:-1])[p[-1]] = {"a": []}
        path.write_text(dumps(doc), encoding="utf-8")
    else:  # the first number of the document replaced
        doc = _copy(docs(reader)[0])
        p = next(p for p in _nodes(doc) if p and isinstance(_get(doc, p), int | float)
                 and not isinstance(_get(doc, p), bool))
        _get(doc, p[:-1])[p[-1]] = {"huge int": 10**400, "nan": math.nan,
                                    "date": datetime.date(2024, 1, 1)}[what]
        path.write_text(dumps(doc), encoding="utf-8")
    check_reader(reader, path, what)


# A document the readers must accept after the fuzz: the defaults of every field written out.
@example(reader="node config")
@given(reader=st.sampled_from(list(READERS)))
@settings(max_examples=len(READERS))
def test_round_trip_of_the_writer(reader: str) -> None:
    for doc in docs(reader):
        assert tomllib.loads(dumps(doc)) == doc
