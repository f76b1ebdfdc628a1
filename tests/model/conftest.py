"""Shared fixtures: each morphology is loaded once per test session (loading validates the file)."""

from __future__ import annotations

import pytest

from host.model import ArmModel, load_arm


@pytest.fixture(scope="session")
def baseline() -> ArmModel:
    return load_arm("baseline")


@pytest.fixture(scope="session")
def s_curve() -> ArmModel:
    return load_arm("s_curve")


@pytest.fixture(scope="session", params=["baseline", "s_curve"])
def arm(request: pytest.FixtureRequest) -> ArmModel:
    return load_arm(request.param)
