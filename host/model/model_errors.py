"""Errors the model raises for inputs a user (or the controller above it) can correct."""

from umarm_errors import UmarmError


class ModelInputError(UmarmError):
    """A q, pressure or force array of the wrong shape, non-finite, or outside the morphology's limits."""


class EquilibriumError(UmarmError):
    """The static equilibrium solve did not converge (e.g. pressures that cannot hold the arm up)."""
