"""One reader for every TOML file umarm reads: host configuration, task, morphology, scenario (with its HIL
case), node parameters, campaign, calibration.

Why one: each file used to be read and checked its own way (four validators doing the same job four
ways), so a defect fixed in one -- a file that is not UTF-8, nesting thousands deep, an integer of 5000
digits, ``nan`` where a number belongs -- stayed in the others. :func:`read_toml` turns every way a file
can fail to parse into one :class:`~umarm_errors.ConfigError` line naming the file, and :class:`Fields`
gives typed, located access to the parsed tables, so every bad value is one line naming the file, the
field, the value found and what was expected, never a KeyError or a traceback deep inside the code.

A package of its own at the bottom of the import contract (beside the protocol layer ``dbc``, below
``host``, ``node_emulator``, ``plant`` and ``bench``): every reader above may import it, and it imports
nothing of the project but ``umarm_errors``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from umarm_errors import ConfigError

__all__ = ["Fields", "is_finite_number", "read_toml"]


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Load a TOML file; a missing, unreadable or malformed file is one ConfigError line naming it.

    ``what`` says which kind of file it is ("host config", "scenario", ...), for the missing-file line."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: {what} file not found (no such file)") from None
    except UnicodeDecodeError as exc:  # tomllib decodes the bytes itself; TOML is UTF-8
        raise ConfigError(f"{p}: not valid TOML: not UTF-8 ({exc.reason} at byte {exc.start})") from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits (int() refuses it)
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses once per nesting level: [[[[... thousands deep
        raise ConfigError(f"{p}: not valid TOML: nested too deeply to parse") from None
    except OSError as exc:  # a directory, no permission
        raise ConfigError(f"{p}: cannot read the {what} file: {exc.strerror or exc}") from None


def is_finite_number(v: Any) -> bool:
    """An int or float that is finite, and not a bool (TOML's ``true`` is no number).

    TOML integers have any size: one beyond float's range is not a finite number either (math.isfinite
    would raise OverflowError on it)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


class Fields:
    """A TOML table plus where it came from, so every error can say 'file: field = value, expected ...'.

    ``sep`` is what stands between the value and what was expected: ``", expected"`` in the host's files
    (host config, task, campaign, HIL case), ``": expected"`` in the morphology, scenario and calibration
    files, whose messages tests and documents quote that way."""

    def __init__(self, table: dict[str, Any], source: str, prefix: str = "", sep: str = ", expected") -> None:
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {prefix or 'top level'} must be a table, got {table!r}")
        self.table = table
        self.source = source
        self.prefix = prefix
        self.sep = sep

    # -- helpers -------------------------------------------------------------------------------------
    def where(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def fail(self, key: str, value: Any, expected: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self.where(key)} = {value!r}{self.sep} {expected}")

    def default(self, key: str, default: Any) -> Any:
        """The value of an absent ``key``: ``default``, or a missing-field error when it has none."""
        if default is None:
            raise ConfigError(f"{self.source}: missing field {self.where(key)!r}")
        return default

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
            return Fields({}, self.source, self.where(key), self.sep)
        value = self.table[key]
        if not isinstance(value, dict):
            raise self.fail(key, value, "a table")
        return Fields(value, self.source, self.where(key), self.sep)

    def subs(self, key: str) -> list[Fields]:
        """An array of tables ([[key]])."""
        value = self.table.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, value, "an array of tables")
        return [Fields(v, self.source, f"{self.where(key)}[{n}]", self.sep) for n, v in enumerate(value)]

    def string(self, key: str, default: str | None = None, choices: Sequence[str] | None = None) -> str:
        if key not in self.table:
            return self.default(key, default)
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
            return float(self.default(key, default))
        value = self.table[key]
        if not is_finite_number(value):
            raise self.fail(key, value, "a finite number")
        _check_range(self, key, value, lo, hi, lo_open)
        return float(value)

    def integer(
        self, key: str, default: int | None = None, lo: int | None = None, hi: int | None = None
    ) -> int:
        if key not in self.table:
            return int(self.default(key, default))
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

    def integers(self, key: str, default: Sequence[int] | None = None) -> list[int]:
        """An array of integers (node numbers, counts); a bool or a float entry is not one."""
        if key not in self.table:
            return [int(v) for v in self.default(key, default)]
        value = self.table[key]
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        ):
            raise self.fail(key, value, "an array of integers")
        return [int(v) for v in value]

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
            return [float(v) for v in self.default(key, default)]
        value = self.table[key]
        n = "" if length is None else f"{length} "
        if not isinstance(value, list) or (length is not None and len(value) != length):
            raise self.fail(key, value, f"an array of {n}numbers")
        for v in value:
            if not is_finite_number(v):
                raise self.fail(key, value, f"an array of {n}finite numbers")
            _check_range(self, key, v, lo, hi, lo_open, whole=value)
        return [float(v) for v in value]


def _check_range(
    f: Fields, key: str, v: float, lo: float | None, hi: float | None, lo_open: bool, whole: Any = None
) -> None:
    shown = v if whole is None else whole
    if lo is not None and (v < lo or (lo_open and v == lo)):
        rel = ">" if lo_open else ">="
        raise f.fail(key, shown, f"{'every entry ' if whole is not None else ''}{rel} {lo:g}")
    if hi is not None and v > hi:
        raise f.fail(key, shown, f"{'every entry ' if whole is not None else ''}<= {hi:g}")
