"""The controller closed on the model in lock-step, no bus: a quasi-static model plant whose pressures
follow the targets with a first-order lag and whose posture is the model's static equilibrium.

The plant uses the same model as the controller, so these tests check the control law (convergence,
tracking, bounds, null-space energy), not model fidelity; the HIL suite covers the MuJoCo plant.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host import lockstep
from host.controller import Controller, ControllerConfig, ControllerFaultError, Measurement, compliance_error
from host.controller.ic import IcConfig, ic_step
from host.controller.reference_model import evaluate_reference
from host.model.arm import load_arm
from host.tasks import parse_task

ARM = load_arm("baseline")
RATE = 150.0
DT = 1.0 / RATE


def run_task(task_table: dict, seconds: float, cfg: ControllerConfig | None = None):
    task = parse_task(task_table, "test-task")
    res = lockstep.run_quasi_static(
        ARM, task, seconds, cfg or ControllerConfig(measured_compliance_every=0), RATE
    )
    ctl = res.controller
    for out in res.log:  # never a target outside the limits, in any cycle
        assert np.all(out.p_cmd >= ctl.p_lo) and np.all(out.p_cmd <= ctl.p_hi)
    return ctl, res.log, res.plant.q, res.plant.p


STATIC = {
    "trajectory": {
        "kind": "point_to_point",
        "hold_s": 3.0,
        "waypoints": [{"at_s": 2.0, "position_m": [0.04, -0.03, 0.01]}],
    },
    "compliance": {"schedule": [{"at_s": 0.0, "profile": "x-soft/y-stiff"}]},
}


def test_converges_on_static_position_and_compliance() -> None:
    _ctl, log, q, p = run_task(STATIC, 5.0)
    out = log[-1]
    tip = ARM.tip_position(q)
    assert np.linalg.norm(tip - out.x_d) < 1e-3  # metres
    C = ARM.task_compliance(q, p)
    err = compliance_error(C, out.C_d, out.weights)
    assert err < 0.10  # the paper's iterative solver: 6.54 % mean over 200 static transitions
    # the requested direction really is softer: x compliance well above y
    assert C[0, 0] > 1.3 * C[1, 1]
    # and it had to move to get there (from the isotropic hanging start, error 0.2)
    assert compliance_error(ARM.task_compliance(*ARM.default_state()), out.C_d, out.weights) > 0.15


def test_null_space_step_lowers_energy_without_changing_compliance() -> None:
    """At a state that already has the target compliance the primary step is zero, so the whole IC step
    is the null-space secondary: first-order compliance change zero, stored energy down."""
    rng = np.random.default_rng(7)
    q = rng.uniform(-0.15, 0.15, 12)
    u = rng.uniform(150e3, 250e3, 12)
    ref = evaluate_reference(ARM, q, u)
    w = np.array([1.0, 1.0, 0.0, 1.0, 0.0, 0.0])
    args = (ref, ref.c_vec, w, ARM.p_min, ARM.p_max)
    du = ic_step(*args, IcConfig(energy_gain=0.02, max_step=1.0)).du
    du0 = ic_step(*args, IcConfig(energy_gain=0.0, max_step=1.0)).du  # barrier part only
    grad_e = ref.volumes[0::2] + ref.T_pairs.T @ ref.volumes[1::2]
    assert grad_e @ du < -1e-3 * np.linalg.norm(grad_e) * np.linalg.norm(du)  # energy descends
    assert grad_e @ du < grad_e @ du0
    Jw = w[:, None] * ref.J_c
    d_energy = du - du0  # the energy descent's share of the step lies in the null space of J_c
    assert np.linalg.norm(Jw @ d_energy) < 1e-3 * np.linalg.norm(Jw, 2) * np.linalg.norm(d_energy)
    # and the next reference really has (nearly) the same compliance but less stored energy
    nxt = evaluate_reference(ARM, q, u + du)
    assert (nxt.p @ nxt.volumes) < (ref.p @ ref.volumes)
    assert compliance_error(nxt.C_x, ref.C_x, w) < 5e-3  # second order only, after a 3 kPa step


FIG8 = {
    "trajectory": {
        "kind": "figure8",
        "amplitude_m": [0.08, 0.05],
        "period_s": 6.0,
        "cycles": 1,
        "settle_s": 1.0,
        "lead_in_s": 1.5,
    },
    "compliance": {
        "sequence": ["x-soft/y-stiff", "x-stiff/y-soft"],
        "start_s": 2.5,
        "switch_every_s": 3.0,
        "blend_s": 0.3,
    },
}


def test_follows_a_figure8_with_compliance_switching() -> None:
    _ctl, log, _, _ = run_task(FIG8, 8.5, ControllerConfig(measured_compliance_every=5))
    moving = [o for o in log if o.t > 2.5]
    err = np.array([np.linalg.norm(o.x - o.x_d) for o in moving])
    rmse = float(np.sqrt(np.mean(err**2)))
    assert rmse < 0.010  # the paper reports 70.5 mm on its (dynamic) simulator without feedforward
    path = np.array([o.x_d for o in moving])
    assert np.ptp(path[:, 0]) > 0.15  # it really went around the figure-8
    assert {o.profile for o in moving} == {"x-soft/y-stiff", "x-stiff/y-soft"}
    # compliance follows the switching profile: x is softer than y under x-soft/y-stiff and vice versa
    late = [o for o in moving if o.C_meas is not None and o.t > 3.5]
    for name, sign in (("x-soft/y-stiff", 1), ("x-stiff/y-soft", -1)):
        cx = np.array([o.C_meas[0, 0] - o.C_meas[1, 1] for o in late if o.profile == name])
        assert np.mean(sign * cx) > 0


def test_reference_model_matches_arm_model() -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.3, 0.3, 12)
    u = rng.uniform(100e3, 300e3, 12)
    ref = evaluate_reference(ARM, q, u)
    p = ARM.trailing_pressures(q, u)
    st = ARM.evaluate(q, p)
    np.testing.assert_allclose(ref.p, p, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(ref.tip, st.tip, atol=1e-12)
    np.testing.assert_allclose(ref.C_x, st.C_x, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(ref.J_c, st.J_c, rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(ref.joint_energy, st.joint_energy_J, rtol=1e-12)


def test_non_finite_measurement_is_a_fault() -> None:
    task = parse_task(STATIC, "t")
    ctl = Controller(ARM, task, ControllerConfig(), RATE)
    q, p = ARM.default_state()
    ctl.step(Measurement(q, p), 0.0)
    bad = q.copy()
    bad[3] = np.nan
    with pytest.raises(ControllerFaultError, match="non-finite"):
        ctl.step(Measurement(bad, p), DT)


@settings(max_examples=25, deadline=None)
@given(
    q=st.lists(st.floats(-0.69, 0.69), min_size=12, max_size=12),
    p=st.lists(st.floats(0.0, 511e3), min_size=24, max_size=24),
    t=st.floats(0.0, 30.0),
)
def test_never_commands_outside_limits(q: list[float], p: list[float], t: float) -> None:
    """Whatever the (finite) measurement, every target is inside the configured pressure limits."""
    cfg = ControllerConfig(p_min_kpa=20.0, p_max_kpa=350.0, ramp_s=0.0)
    ctl = Controller(ARM, parse_task(FIG8, "t"), cfg, RATE)
    for k in range(3):
        out = ctl.step(Measurement(np.array(q), np.array(p)), t + k * DT)
        assert np.all(out.p_cmd >= 20e3 - 1e-6) and np.all(out.p_cmd <= 350e3 + 1e-6)
