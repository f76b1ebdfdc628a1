"""Bounded-memory statistics (host/streaming.py) against numpy over the same samples."""

from __future__ import annotations

import numpy as np
import pytest

from host.streaming import Moments, Quantiles


def test_short_streams_are_exact() -> None:
    v = np.random.default_rng(3).lognormal(-7.0, 1.0, 4000)
    q = Quantiles(1e-6, 10.0)
    for x in v:
        q.add(float(x))
    for p in (0, 50, 99, 100):
        assert q.percentile(p) == float(np.percentile(v, p))
    assert (q.count, q.max, q.min) == (4000, v.max(), v.min()) and q.mean() == pytest.approx(v.mean())


def test_long_streams_keep_their_percentiles_to_the_resolution_in_fixed_memory() -> None:
    v = np.random.default_rng(4).lognormal(-7.0, 1.0, 60_000)
    q = Quantiles(1e-6, 10.0, rel_res=1e-3, exact_cap=1000)
    for x in v[:5000]:
        q.add(float(x))
    size = q._counts.nbytes  # folded into the histogram once past the cap
    for x in v[5000:]:
        q.add(float(x))
    assert q._exact is None and q._counts.nbytes == size
    for p in (1, 50, 99, 99.9):
        assert q.percentile(p) == pytest.approx(float(np.percentile(v, p)), rel=2e-3)
    assert q.percentile(100) == v.max() and q.percentile(0) == v.min()
    # below lo and above hi: clamped to the seen extremes, never outside them
    q.add(0.0)
    q.add(50.0)
    assert q.percentile(0) == 0.0 and q.percentile(100) == 50.0


def test_moments_match_numpy() -> None:
    v = np.random.default_rng(5).normal(0.01, 0.003, 10_000)
    m = Moments()
    assert (m.mean(), m.rms(), m.peak()) == (None, None, None)
    for x in v:
        m.add(float(x))
    assert m.mean() == pytest.approx(v.mean(), rel=1e-12)
    assert m.rms() == pytest.approx(np.sqrt(np.mean(v * v)), rel=1e-12) and m.peak() == v.max()


def test_bad_ranges_are_refused() -> None:
    with pytest.raises(ValueError, match="lo < hi"):
        Quantiles(1.0, 0.5)
