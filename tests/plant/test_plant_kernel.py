"""The compiled muscle geometry and torques (plant/kernel.py) against the numpy path they replace.

Two plants of one arm, one on each path, driven through the same valve flows from rest into large joint
angles (slack and taut muscles, chambers above and below atmosphere), must agree to the last bit on the
joint state, the chamber pressures and the tensions: the dynamics feed every difference back, so a wrong
term cannot hide. The built-to-tolerance arm checks per-muscle B, N, L0 and dead volume too.
"""

from __future__ import annotations

import numpy as np
import pytest

from host.model import jit
from plant.arm_plant import ArmPlant
from plant.mismatch import PRESETS, PlantMismatch

KERNEL = "plant.kernel"


@pytest.fixture()
def kernel():
    pytest.importorskip("numba")
    from plant import kernel

    return kernel


def _drive(plant: ArmPlant, kernel: object, monkeypatch: pytest.MonkeyPatch, k: int) -> None:
    monkeypatch.setitem(jit._LOADED, KERNEL, kernel)
    rng = np.random.default_rng(k // 50)  # flows change every 50 steps (0.1 s)
    mdot = rng.uniform(-2e-4, 4e-4, 24)
    plant.step(mdot)


BUILT = PlantMismatch(PRESETS["realistic"], seed=3, preset="realistic")


@pytest.mark.parametrize("mismatch", [None, BUILT], ids=["nominal", "built"])
def test_compiled_plant_steps_match_the_numpy_path_bit_for_bit(kernel, monkeypatch: pytest.MonkeyPatch,
                                                                mismatch: PlantMismatch | None) -> None:
    ref, fast = ArmPlant("baseline", mismatch=mismatch), ArmPlant("baseline", mismatch=mismatch)
    ref.use_valves()
    fast.use_valves()
    slack = 0
    for k in range(600):
        _drive(ref, None, monkeypatch, k)
        _drive(fast, kernel, monkeypatch, k)
        np.testing.assert_array_equal(fast.data.qpos, ref.data.qpos, err_msg=f"q, step {k}")
        np.testing.assert_array_equal(fast.data.qvel, ref.data.qvel, err_msg=f"qvel, step {k}")
        np.testing.assert_array_equal(fast.chamber_gauge_pa, ref.chamber_gauge_pa, err_msg=f"p, step {k}")
        np.testing.assert_array_equal(fast.chamber_volume_m3, ref.chamber_volume_m3)
        np.testing.assert_array_equal(fast.tension, ref.tension, err_msg=f"tension, step {k}")
        np.testing.assert_array_equal(np.signbit(fast.tension), np.signbit(ref.tension))
        slack += int(np.count_nonzero(ref.tension == 0.0))
    # the run moved the arm well away from rest and had slack muscles, so every branch was compared
    assert np.max(np.abs(ref.data.qpos)) > 0.2 and slack > 0
