"""Typed, located access to parsed TOML tables.

Every user-facing file of the host (task, controller configuration) is read through :class:`Fields` so a
bad value produces one message naming the file, the dotted field, the value found and what was expected,
instead of a KeyError or a numpy broadcasting traceback deep inside the controller.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from umarm_errors import ConfigError


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Load a TOML file, turning a missing file or a syntax error into a ConfigError naming it."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{what} file {str(p)!r} does not exist (expected a TOML file)")
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except UnicodeDecodeError as exc:  # tomllib decodes the bytes itself; TOML is UTF-8
        raise ConfigError(f"{what} file {str(p)!r} is not valid TOML: not UTF-8 ({exc.reason} at byte "
                          f"{exc.start})") from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits (int() refuses it)
        raise ConfigError(f"{what} file {str(p)!r} is not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses once per nesting level: [[[[... thousands deep
        raise ConfigError(f"{what} file {str(p)!r} is not valid TOML: nested too deeply to parse") from None
    except OSError as exc:
        raise ConfigError(f"{what} file {str(p)!r} cannot be read: {exc.strerror or exc}") from None


class Fields:
    """A TOML table plus where it came from, so every error can say 'file: field = value, expected ...'."""

    def __init__(self, table: dict[str, Any], source: str, prefix: str = "") -> None:
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {prefix or 'top level'} must be a table, got {table!r}")
        self.table = table
        self.source = source
        self.prefix = prefix

    # -- helpers -------------------------------------------------------------------------------------
    def where(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def fail(self, key: str, value: Any, expected: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self.where(key)} = {value!r}, expected {expected}")

    def has(self, key: str) -> bool:
        return key in self.table

    def keys(self) -> Iterator[str]:
        return iter(self.table)

    def reject_unknown(self, allowed: Sequence[str]) -> None:
        """Typos in a config silently fall back to defaults otherwise; name them instead."""
        for key in self.table:
            if key not in allowed:
                raise ConfigError(
                    f"{self.source}: unknown field {self.where(key)!r}, expected one of {', '.join(allowed)}"
                )

    # -- typed getters -------------------------------------------------------------------------------
    def sub(self, key: str, required: bool = False) -> Fields:
        if key not in self.table:
            if required:
                raise ConfigError(f"{self.source}: missing table [{self.where(key)}]")
            return Fields({}, self.source, self.where(key))
        value = self.table[key]
        if not isinstance(value, dict):
            raise self.fail(key, value, "a table")
        return Fields(value, self.source, self.where(key))

    def subs(self, key: str) -> list[Fields]:
        """An array of tables ([[key]])."""
        value = self.table.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, value, "an array of tables")
        return [Fields(v, self.source, f"{self.where(key)}[{n}]") for n, v in enumerate(value)]

    def string(self, key: str, default: str | None = None, choices: Sequence[str] | None = None) -> str:
        if key not in self.table:
            if default is None:
                raise ConfigError(f"{self.source}: missing field {self.where(key)!r}")
            return default
        value = self.table[key]
        if not isinstance(value, str):
            raise self.fail(key, value, "a string")
        if choices is not None and value not in choices:
            raise self.fail(key, value, f"one of {', '.join(repr(c) for c in choices)}")
        return value

    def number(
        self,
        key: str,
        default: float | None = None,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> float:
        if key not in self.table:
            if default is None:
                raise ConfigError(f"{self.source}: missing field {self.where(key)!r}")
            return float(default)
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not _finite(value):
            raise self.fail(key, value, "a finite number")
        _check_range(self, key, value, lo, hi, lo_open)
        return float(value)

    def integer(
        self, key: str, default: int | None = None, lo: int | None = None, hi: int | None = None
    ) -> int:
        if key not in self.table:
            if default is None:
                raise ConfigError(f"{self.source}: missing field {self.where(key)!r}")
            return int(default)
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, value, "an integer")
        _check_range(self, key, value, lo, hi, False)
        return int(value)

    def boolean(self, key: str, default: bool) -> bool:
        value = self.table.get(key, default)
        if not isinstance(value, bool):
            raise self.fail(key, value, "true or false")
        return value

    def vector(
        self,
        key: str,
        length: int | None,
        default: Sequence[float] | None = None,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> list[float]:
        if key not in self.table:
            if default is None:
                raise ConfigError(f"{self.source}: missing field {self.where(key)!r}")
            return [float(v) for v in default]
        value = self.table[key]
        n = "" if length is None else f"{length} "
        if not isinstance(value, list) or (length is not None and len(value) != length):
            raise self.fail(key, value, f"an array of {n}numbers")
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int | float) or not _finite(v):
                raise self.fail(key, value, f"an array of {n}finite numbers")
            _check_range(self, key, v, lo, hi, lo_open, whole=value)
        return [float(v) for v in value]


def _finite(v: float) -> bool:
    """math.isfinite, with TOML's unbounded integers: one beyond float's range is not a finite number."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _check_range(
    f: Fields, key: str, v: float, lo: float | None, hi: float | None, lo_open: bool, whole: Any = None
) -> None:
    shown = v if whole is None else whole
    if lo is not None and (v < lo or (lo_open and v == lo)):
        rel = ">" if lo_open else ">="
        raise f.fail(key, shown, f"{'every entry ' if whole is not None else ''}{rel} {lo:g}")
    if hi is not None and v > hi:
        raise f.fail(key, shown, f"{'every entry ' if whole is not None else ''}<= {hi:g}")
