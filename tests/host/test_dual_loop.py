"""The dual-loop PID on one antagonistic pair (axis 0 of the top U-joint), closed on the model.

Plant: the pair's pressures follow the commands with a first-order lag; the joint angle is the model's
static equilibrium of that axis alone (the other axes held at 0), so angle and energy respond to the
pair exactly as the arm model says.
"""

from __future__ import annotations

import numpy as np
import pytest

from host.controller.dual_loop import DualLoop, DualLoopGains
from host.controller.pid import PidGains, VectorPid
from host.model.arm import load_arm

ARM = load_arm("baseline")
RATE = 150.0
DT = 1.0 / RATE
P_MIN = np.array([0.0, 0.0])
P_MAX = np.array([400e3, 400e3])
GAINS = DualLoopGains(
    angle=PidGains(kp=40e3, ki=300e3, kd=0.0, out_limit=150e3, i_limit=100e3),
    energy=PidGains(kp=0.3, ki=2.0, kd=0.0, out_limit=80e3, i_limit=60e3),
)


class PairPlant:
    def __init__(self, p0: float = 200e3) -> None:
        self.full = ARM.p_mid.copy()
        self.pp = np.array([p0, p0])
        self.q0 = 0.0

    def q_vec(self, q0: float) -> np.ndarray:
        q = np.zeros(12)
        q[0] = q0
        return q

    def settle(self) -> None:
        p = self.full.copy()
        p[:2] = self.pp
        for _ in range(30):  # scalar Newton on the axis-0 torque balance
            q = self.q_vec(self.q0)
            r = ARM.torque_residual(q, p)[0]
            k = ARM.stiffness(q, p)[0, 0]
            self.q0 += r / k
            if abs(r) < 1e-10:
                break

    def step(self, cmd: np.ndarray, tau: float = 0.03) -> None:
        self.pp = self.pp + (DT / tau) * (cmd - self.pp)
        self.settle()

    def volumes(self) -> np.ndarray:
        return ARM.muscle_volumes(self.q_vec(self.q0))[:2]

    def energy(self) -> float:
        return float(self.pp @ self.volumes())


def equilibrium_pair(q0: float, p_plus: float) -> np.ndarray:
    """(p+, p-) holding axis 0 at q0: the model's trailing pressure for this leading pressure."""
    q = np.zeros(12)
    q[0] = q0
    u = ARM.p_mid[0::2].copy()
    u[0] = p_plus
    return ARM.trailing_pressures(q, u, gravity=True)[:2]


def run(
    loop: DualLoop,
    plant: PairPlant,
    q_d: float,
    e_d: float,
    ff: np.ndarray,
    seconds: float,
    record: list | None = None,
) -> None:
    for _ in range(int(seconds * RATE)):
        V = plant.volumes()
        cmd = loop.step(
            np.array([q_d]),
            np.array([plant.q0]),
            np.array([e_d]),
            np.array([plant.energy()]),
            np.array([V.sum()]),
            ff[:1],
            ff[1:],
            DT,
        )
        out = np.array([cmd.p_plus[0], cmd.p_minus[0]])
        assert np.all(out >= P_MIN) and np.all(out <= P_MAX)
        if record is not None:
            record.append((plant.q0, plant.energy(), out))
        plant.step(out)


@pytest.mark.parametrize("with_feedforward", [True, False])
def test_pair_tracks_angle_and_energy(with_feedforward: bool) -> None:
    q_d = 0.25
    p_eq = equilibrium_pair(q_d, 260e3)
    plant = PairPlant()
    plant.settle()
    V = ARM.muscle_volumes(plant.q_vec(q_d))[:2]
    e_d = float(p_eq @ V)
    ff = p_eq if with_feedforward else np.array([200e3, 200e3])
    loop = DualLoop(GAINS, 1, P_MIN, P_MAX)
    run(loop, plant, q_d, e_d, ff, 6.0)
    assert plant.q0 == pytest.approx(q_d, abs=2e-3)
    assert plant.energy() == pytest.approx(e_d, rel=0.01)
    # one (q, E) has exactly one pressure pair: the loop found the model's equilibrium pressures
    np.testing.assert_allclose(plant.pp, p_eq, atol=3e3)


def test_energy_loop_changes_cocontraction_not_angle() -> None:
    q_d = 0.1
    plant = PairPlant()
    plant.settle()
    loop = DualLoop(GAINS, 1, P_MIN, P_MAX)
    V = ARM.muscle_volumes(plant.q_vec(q_d))[:2]
    lo, hi = equilibrium_pair(q_d, 120e3), equilibrium_pair(q_d, 170e3)
    run(loop, plant, q_d, float(lo @ V), lo, 4.0)
    assert plant.q0 == pytest.approx(q_d, abs=2e-3)
    p_low = plant.pp.copy()
    # stiffer with the feedforward left at the soft pressures: the energy loop alone raises both
    # pressures (co-contraction) while the angle loop keeps the angle
    run(loop, plant, q_d, float(hi @ V), lo, 6.0)
    assert plant.q0 == pytest.approx(q_d, abs=2e-3)
    assert plant.energy() == pytest.approx(float(hi @ V), rel=0.01)
    assert np.all(plant.pp > p_low + 30e3)


def test_unreachable_energy_saturates_without_windup() -> None:
    q_d = 0.2
    plant = PairPlant()
    plant.settle()
    loop = DualLoop(GAINS, 1, P_MIN, P_MAX)
    V = ARM.muscle_volumes(plant.q_vec(q_d))[:2]
    p_eq = equilibrium_pair(q_d, 200e3)
    rec: list = []
    run(loop, plant, q_d, 10.0 * float(P_MAX @ V), p_eq, 3.0, rec)  # far above anything reachable
    # the energy loop saturates at its authority, the angle loop keeps the angle
    assert float(np.mean(rec[-1][2] - p_eq)) == pytest.approx(GAINS.energy.out_limit, rel=0.05)
    assert plant.q0 == pytest.approx(q_d, abs=5e-3)
    # back to a reachable energy: no wound-up integrator holding the pressures at the bound
    rec.clear()
    run(loop, plant, q_d, float(p_eq @ V), p_eq, 2.0, rec)
    assert plant.energy() == pytest.approx(float(p_eq @ V), rel=0.02)
    assert loop.energy.integral[0] <= GAINS.energy.i_limit


def test_integral_held_when_not_integrating() -> None:
    pid = VectorPid(PidGains(kp=1.0, ki=10.0, kd=0.0, out_limit=100.0, i_limit=50.0), 2)
    e = np.array([1.0, -2.0])
    for _ in range(10):
        pid.step(e, np.zeros(2), 0.01, integrate=False)
    np.testing.assert_array_equal(pid.integral, 0.0)
    out = pid.step(e, np.zeros(2), 0.01)
    np.testing.assert_allclose(pid.integral, [0.1, -0.2])
    np.testing.assert_allclose(out, [1.1, -2.2])


def test_bounds_keep_the_differential() -> None:
    """Asked for more than the box allows, the common mode yields, the differential survives."""
    loop = DualLoop(GAINS, 1, P_MIN, P_MAX)
    cmd = loop.step(
        np.array([0.5]),
        np.array([0.0]),
        np.array([1e3]),
        np.array([0.0]),
        np.array([1e-4]),
        np.array([390e3]),
        np.array([300e3]),
        DT,
    )
    assert cmd.p_plus[0] == pytest.approx(400e3)
    assert cmd.p_plus[0] - cmd.p_minus[0] == pytest.approx(390e3 - 300e3 + 2 * cmd.differential[0])


def test_reset_pairs_clears_only_those_integrators() -> None:
    """A pair held out of the loop (its node lost) must not keep an integral that would kick it when it
    rejoins; the other pairs keep theirs."""
    loop = DualLoop(GAINS, 3, np.zeros(6), np.full(6, 400e3))
    z = np.zeros(3)
    for _ in range(30):
        loop.step(np.full(3, 0.1), z, np.full(3, 10.0), np.full(3, 5.0), np.full(3, 1e-4), np.full(3, 200e3),
                  np.full(3, 200e3), DT)
    assert (np.abs(loop.angle.integral) > 0).all() and (np.abs(loop.energy.integral) > 0).all()
    kept_a, kept_e = loop.angle.integral[[0, 2]].copy(), loop.energy.integral[[0, 2]].copy()
    loop.reset_pairs(np.array([1]))
    assert loop.angle.integral[1] == 0.0 and loop.energy.integral[1] == 0.0
    np.testing.assert_array_equal(loop.angle.integral[[0, 2]], kept_a)
    np.testing.assert_array_equal(loop.energy.integral[[0, 2]], kept_e)
