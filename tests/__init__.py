"""A package, so that pytest names tests/host as ``tests.host`` and not ``host`` (which would shadow the
real ``host`` package when one test file runs on its own)."""
