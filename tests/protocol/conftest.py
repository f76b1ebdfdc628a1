"""Shared fixtures: the packaged protocol, loaded once per test session (it is immutable)."""

from __future__ import annotations

import pytest

from dbc.protocol import DEFAULT_DBC, Protocol, load_protocol


@pytest.fixture(scope="session")
def proto() -> Protocol:
    return load_protocol()


@pytest.fixture(scope="session")
def dbc_text() -> str:
    return DEFAULT_DBC.read_text(encoding="ascii")
