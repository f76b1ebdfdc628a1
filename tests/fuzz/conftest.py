"""Fuzz fixtures: the packaged protocol, and the figures of every fuzz test printed at the end."""

from __future__ import annotations

import pytest

from dbc.protocol import Protocol, load_protocol
from tests.fuzz.common import BUDGET, PROFILE, STATS


@pytest.fixture(scope="session")
def proto() -> Protocol:
    return load_protocol()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not STATS:
        return
    terminalreporter.section(f"fuzz figures (hypothesis profile {PROFILE!r}, {BUDGET})")
    for name, stats in STATS.items():
        terminalreporter.write_line(stats.line(name) if hasattr(stats, "line") else f"{name}: {stats}")
