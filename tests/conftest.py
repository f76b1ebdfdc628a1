"""Settings of the whole unit-test session: the hypothesis profiles (docs/hil.md, "Fuzzing").

Loaded here, at the root of ``tests/``, because a ``@settings(...)`` decorator copies every value it
does not set from the profile active when the test module is imported; a profile loaded later (from a
deeper conftest) would reach only some of the property tests.

``HYPOTHESIS_PROFILE`` picks one:

``ci`` (the default, what ``python3 -m pytest`` and CI run)
    derandomised: every run draws the same examples, so a red CI run is reproduced by running it
    again, and no example database is written. The fuzz tests in ``tests/fuzz`` size their sessions
    from the profile (``tests.fuzz.common.BUDGET``) so that they stay under a minute on two cores.
``dev``
    random examples and the local example database (``.hypothesis/``): failures found once are
    replayed first next time. For exploring.
``long``
    random and many more examples: the documented long fuzz run (more than 1e5 frames into the host's
    receive path and as many into the node firmware, docs/hil.md).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

PROFILES = ("ci", "dev", "long")

settings.register_profile(
    "ci", derandomize=True, database=None, deadline=None, print_blob=True, max_examples=100,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=100, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", deadline=None, max_examples=1000, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])

_profile = os.environ.setdefault("HYPOTHESIS_PROFILE", "ci")
if _profile not in PROFILES:
    raise pytest.UsageError(f"HYPOTHESIS_PROFILE={_profile!r}: expected one of {', '.join(PROFILES)}")
settings.load_profile(_profile)
