"""Small dense linear algebra for the per-cycle path: numpy's LAPACK gufuncs without the wrapper cost.

Why: at the sizes the host uses every cycle (12x12 inverse, 3x3 and 6x6 solves, 3x3 eigh) the public
``np.linalg`` functions spend most of their time in Python-side checks and ``errstate`` bookkeeping
(about 10 us each, against 2-4 us for the LAPACK call itself). The gufuncs in
``numpy.linalg._umath_linalg`` are what ``np.linalg`` calls underneath, so the numbers are identical;
where they flag a failure (a singular matrix, a non-finite result) the public function is called
again, so a failure raises exactly the ``LinAlgError`` (or returns exactly the values) it always did;
such a failure may also print numpy's RuntimeWarning from the first attempt (no ``np.errstate`` around
the call: entering one costs as much as the call it would guard, on every cycle, for a path that only
an already broken state takes).
If a numpy without that module is installed, the public functions are used as they are.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numpy >= 1.26 (the project's floor) and 2.x ship it under this name
    from numpy.linalg import _umath_linalg as _gu
except ImportError:  # pragma: no cover - a future numpy that moved it: correct, just slower
    _gu = None


def _finite(a: np.ndarray) -> bool:
    """All entries finite, in one reduction (a NaN or inf anywhere makes the sum non-finite)."""
    return math.isfinite(a.sum())


if _gu is not None:

    def inv(a: np.ndarray) -> np.ndarray:
        """``np.linalg.inv`` of one square float matrix."""
        out = _gu.inv(a, signature="d->d")
        return out if _finite(out) else np.linalg.inv(a)

    def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``np.linalg.solve(a, b)`` for one square float ``a`` and a vector or matrix ``b``."""
        out = _gu.solve1(a, b, signature="dd->d") if b.ndim == 1 else _gu.solve(a, b, signature="dd->d")
        return out if _finite(out) else np.linalg.solve(a, b)

    def eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``np.linalg.eigh(a)`` (lower triangle, as numpy's default) of one symmetric float matrix."""
        w, v = _gu.eigh_lo(a, signature="d->dd")
        if _finite(w) and _finite(v):
            return w, v
        w, v = np.linalg.eigh(a)
        return w, v

else:  # pragma: no cover
    inv = np.linalg.inv
    solve = np.linalg.solve

    def eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w, v = np.linalg.eigh(a)
        return w, v
