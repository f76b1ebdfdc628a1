"""The command lines and sample files the docs show, read out of the Markdown so a test runs exactly them.

Why: a deployment guide whose command line or sample config has drifted from the program teaches the
wrong thing at the worst moment (the first run on the real arm). A fenced block is found by the HTML
comment on the line before it (``<!-- command: deploy-host -->``,
``<!-- toml: host-config deploy-sample -->``), which renders invisibly and survives edits around it;
a marker that is missing or repeated is an error naming the document and the marker.

Only the transport and the paths are substituted (``substitute``), each against the value the doc is
expected to show, so a doc that changes its bus or its config path fails here with that named instead of
being run with something else.
"""

from __future__ import annotations

import re
import shlex
import sys
import time
from collections.abc import Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEPLOY_MD = ROOT / "docs" / "deploy.md"
README_MD = ROOT / "README.md"
_DATE = re.compile(r"\$\(date \+([^)]*)\)")


def marked_block(doc: Path, marker: str) -> str:
    """The body of the one fenced block right after ``<!-- MARKER -->`` in ``doc`` (ValueError if there is
    not exactly one)."""
    text = doc.read_text(encoding="utf-8")
    pattern = re.compile(r"<!--\s*" + re.escape(marker) + r"\s*-->\s*\n```[\w-]*\n(.*?)```", re.S)
    found = pattern.findall(text)
    if len(found) != 1:
        raise ValueError(f"{doc.relative_to(ROOT)}: expected one fenced block marked <!-- {marker} -->, "
                         f"found {len(found)}")
    return found[0]


def command_lines(block: str) -> list[list[str]]:
    """The shell command lines of a block, split as a POSIX shell would: ``\\`` continuations joined,
    ``# comments`` dropped, ``$(date +FMT)`` expanded (the one substitution the docs use)."""
    joined = re.sub(r"\\\n", " ", block)
    out = []
    for line in joined.splitlines():
        line = _DATE.sub(lambda m: time.strftime(m.group(1)), line)
        argv = shlex.split(line, comments=True)
        if argv:
            out.append(argv)
    return out


def umarm_command(doc: Path, marker: str, subcommand: str, *, with_flag: str | None = None,
                  without_flag: str | None = None) -> list[str]:
    """The one ``umarm SUBCOMMAND ...`` line of the marked block (optionally: the one with / without a
    flag, e.g. ``--listen-only``)."""
    lines = [a for a in command_lines(marked_block(doc, marker)) if a[:2] == ["umarm", subcommand]
             and (with_flag is None or with_flag in a) and (without_flag is None or without_flag not in a)]
    if len(lines) != 1:
        raise ValueError(f"{doc.relative_to(ROOT)} <!-- {marker} -->: expected one 'umarm {subcommand}' "
                         f"line{f' with {with_flag}' if with_flag else ''}, found {len(lines)}")
    return lines[0]


def substitute(argv: list[str], replace: Mapping[str, tuple[str | None, str]], *,
               add: Mapping[str, str] | None = None, where: str = "") -> list[str]:
    """``argv`` with the values of some options replaced: ``replace[opt] = (expected, new)``; ``expected``
    None accepts any value, else the doc's value must be exactly it (ValueError naming ``where``). An
    option of ``replace`` the line lacks is an error too; ``add`` appends options the line lacks (e.g.
    a short ``--duration``). ``umarm`` becomes this interpreter's ``umarm`` script."""
    out = list(argv)
    for opt, (expected, new) in replace.items():
        if opt not in out:
            raise ValueError(f"{where}: the documented command has no {opt}: {shlex.join(argv)}")
        i = out.index(opt) + 1
        if expected is not None and out[i] != expected:
            raise ValueError(f"{where}: {opt} {out[i]!r} where the test expects {expected!r} (update both)")
        out[i] = new
    for opt, value in (add or {}).items():
        if opt in out:
            raise ValueError(f"{where}: the documented command already has {opt}: {shlex.join(argv)}")
        out += [opt, value]
    return [*umarm_executable(), *out[1:]] if out[0] == "umarm" else out


def umarm_executable() -> list[str]:
    """The ``umarm`` console script installed beside this interpreter (what a user's shell runs), else
    ``python -m tools.cli`` (a checkout run without ``pip install -e .``)."""
    script = Path(sys.executable).with_name("umarm")
    return [str(script)] if script.exists() else [sys.executable, "-m", "tools.cli"]


def pose_url(port: int) -> str:
    return f"udp://127.0.0.1:{port}"
