"""Bad arrays into the model give a UmarmError naming the index, value and limit, not a traceback."""

from __future__ import annotations

import numpy as np
import pytest

from host.model import ArmModel, EquilibriumError, ModelInputError
from umarm_errors import UmarmError


def test_check_q_names_the_axis_and_the_limit(baseline: ArmModel) -> None:
    q = np.zeros(12)
    q[7] = 0.9
    msg = r"q\[7\] = 0\.9 rad: expected within the joint limits \[-0\.7, 0\.7\]"
    with pytest.raises(ModelInputError, match=msg):
        baseline.check_q(q)
    with pytest.raises(ModelInputError, match="expected 12 values"):
        baseline.check_q(np.zeros(11))
    with pytest.raises(ModelInputError, match="finite"):
        baseline.check_q(np.full(12, np.nan))


def test_check_p_names_the_muscle_in_kpa(baseline: ArmModel) -> None:
    p = np.full(24, 2e5)
    p[5] = -1e3
    msg = r"p\[5\] = -1 kPa: expected within the pressure limits \[0, 400\]"
    with pytest.raises(ModelInputError, match=msg):
        baseline.check_p(p)
    assert issubclass(ModelInputError, UmarmError)


def test_equilibrium_that_cannot_converge_says_so(baseline: ArmModel) -> None:
    _, p = baseline.default_state()
    p = p.copy()
    p[0] = 4e5
    with pytest.raises(EquilibriumError, match="did not converge in 1 iterations"):
        baseline.equilibrium_q(p, max_iter=1)
    with pytest.raises(ModelInputError, match="tip_force: expected 3 values"):
        baseline.equilibrium_q(p, tip_force=[1.0, 2.0])
