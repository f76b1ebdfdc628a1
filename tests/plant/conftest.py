"""Shared fixtures: the model and one plant per module (building the MJCF costs a few ms, stepping more)."""

import pytest

from host.model import ArmModel, load_arm


@pytest.fixture(scope="session")
def arm() -> ArmModel:
    return load_arm("baseline")
