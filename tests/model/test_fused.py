"""The fused per-cycle pass (host/model/fused.py) against the model stated term by term.

The reference below composes the physics modules one quantity at a time, as ArmModel.evaluate did before
the pass was fused for speed (issue 16): Chain.pose, Actuation.terms, the trailing map, the stiffness
blocks, the gravity Hessian, C_x = J K^-1 J^T and the block-sparse compliance Jacobian. The optimised
evaluation must agree with it to 1e-9 relative (each field against its own largest entry) on random
postures and pressures of both morphologies, with and without gravity, by both implementations of the
pass: the compiled one (host/model/kernels.py, numba) and the numpy one it falls back on.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from host.controller.reference_model import evaluate_reference
from host.model import ArmModel, actuation, compliance, fused, jit, mckibben
from host.model.arm import LEADING_MUSCLES, TRAILING_MUSCLES
from host.model.kinematics import tip_jacobian

RTOL = 1e-9
FIELDS = ("tip", "J", "K_q", "C_q", "C_x", "vec_C_x", "J_c", "G_tilde", "principal_compliance",
          "isotropy", "energy_J", "joint_energy_J", "p")


@pytest.fixture(autouse=True, params=["compiled", "numpy"])
def implementation(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test below runs once per implementation of the pass (numba missing: both are numpy)."""
    if request.param == "numpy":
        monkeypatch.setitem(jit._LOADED, "host.model.kernels", None)
        monkeypatch.setitem(jit._LOADED, "host.controller.kernels", None)
    return request.param


def test_the_compiled_pass_is_in_use_where_numba_is_installed(implementation: str) -> None:
    pytest.importorskip("numba")
    assert (fused.compiled_kernels() is not None) is (implementation == "compiled")


def reference_state(arm: ArmModel, q: np.ndarray, p: np.ndarray | None, u: np.ndarray | None,
                    gravity: bool) -> dict[str, np.ndarray]:
    """The straightforward evaluation: one physics module call per quantity."""
    pose = arm.chain.pose(q)
    terms = arm.act.terms(q)
    T, Ainv = actuation.trailing_map(terms)
    tau_g = arm.grav.torque(pose) if gravity else np.zeros(12)
    t_off = -np.einsum("jab,jb->ja", Ainv, tau_g.reshape(6, 2))
    if p is None:
        trail = np.einsum("jab,jb->ja", T, u.reshape(6, 2)) + t_off
        p = arm.assemble_pressures(u, trail.reshape(-1))
    J = tip_jacobian(pose)
    K = arm.block_diagonal(actuation.stiffness_blocks(terms, p))
    if gravity:
        K = K + arm.grav.hessian(pose)
    C_q, JC, C_x = compliance.task_compliance(J, K)
    G_tilde = actuation.reduced_stiffness_map(terms, T)
    w, _V, iso = compliance.principal(C_x)
    vol = mckibben.volume(terms.L, arm.act.B, arm.act.N).reshape(-1)
    pv = p * vol
    return {
        "tip": pose.tip, "J": J, "K_q": K, "C_q": C_q, "C_x": C_x, "vec_C_x": compliance.vec_sym3(C_x),
        "J_c": compliance.compliance_jacobian(JC, G_tilde), "G_tilde": G_tilde, "principal_compliance": w,
        "isotropy": iso, "energy_J": pv.sum(), "joint_energy_J": pv[0::2] + pv[1::2], "p": p,
        "T": T, "t_off": t_off.reshape(-1), "volumes": vol, "link_frames": pose.link_frames,
    }


def close(a: object, b: object, what: str) -> None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, what
    scale = max(float(np.max(np.abs(b))), 1e-300)
    err = float(np.max(np.abs(a - b))) / scale
    assert err <= RTOL, f"{what}: relative error {err:.3g}"


def samples(arm: ArmModel, n: int = 8, seed: int = 16):
    rng = np.random.default_rng(seed)
    yield np.zeros(12), arm.default_state()[1], arm.p_mid[LEADING_MUSCLES]
    for k in range(n):
        reach = 0.97 if k % 2 else 0.4
        q = rng.uniform(reach * arm.q_min, reach * arm.q_max)
        p = rng.uniform(arm.p_min, arm.p_max)
        u = rng.uniform(0.25 * arm.p_max[LEADING_MUSCLES], 0.75 * arm.p_max[LEADING_MUSCLES])
        yield q, p, u


def check_against_reference(st, ref: dict, gravity: bool) -> None:
    """Every field of the fused evaluation against the term-by-term model, the principal directions as
    projectors w w^T (eigenvectors are defined up to sign)."""
    for f in FIELDS:
        close(getattr(st, f), ref[f], f)
    V = st.principal_directions
    w_ref, V_ref = np.linalg.eigh(ref["C_x"])
    if np.min(np.diff(w_ref)) > 1e-9 * abs(w_ref[-1]):
        for i in range(3):
            close(np.outer(V[:, i], V[:, i]), np.outer(V_ref[:, i], V_ref[:, i]), "principal_directions")
    assert st.gravity is gravity


@pytest.mark.parametrize("gravity", [True, False])
def test_evaluate_equals_the_term_by_term_model(arm: ArmModel, gravity: bool) -> None:
    for q, p, _u in samples(arm):
        st = arm.evaluate(q, p, gravity)
        check_against_reference(st, reference_state(arm, q, p, None, gravity), gravity)


@pytest.mark.parametrize("gravity", [True, False])
def test_evaluate_leading_equals_the_term_by_term_model(arm: ArmModel, gravity: bool) -> None:
    for q, _p, u in samples(arm):
        st = arm.evaluate_leading(q, u, gravity)
        check_against_reference(st, reference_state(arm, q, None, u, gravity), gravity)
        close(st.p[LEADING_MUSCLES], u, "leading pressures")
        close(st.p, arm.trailing_pressures(q, u, gravity), "trailing_pressures")


@pytest.mark.parametrize("gravity", [True, False])
def test_reference_state_equals_the_term_by_term_model(arm: ArmModel, gravity: bool) -> None:
    for q, _p, u in samples(arm):
        ref = reference_state(arm, q, None, u, gravity)
        got = evaluate_reference(arm, q, u, gravity)
        for name, f in (("p", "p"), ("tip", "tip"), ("J", "J"), ("C_x", "C_x"), ("c_vec", "vec_C_x"),
                        ("J_c", "J_c"), ("volumes", "volumes"), ("t_offset", "t_off"),
                        ("link_frames", "link_frames")):
            close(getattr(got, name), ref[f], name)
        close(got.T_pairs, arm.block_diagonal(ref["T"]), "T_pairs")
        close(got.T_pairs @ u + got.t_offset, got.p[TRAILING_MUSCLES], "trailing map")
        close(got.joint_energy, (ref["p"] * ref["volumes"]).reshape(12, 2).sum(axis=1), "joint_energy")
        close(got.u, u, "u")
        close(got.q, q, "q")


@pytest.mark.parametrize("gravity", [True, False])
def test_measured_state_diagnostics_equal_the_term_by_term_model(arm: ArmModel, gravity: bool) -> None:
    for q, p, _u in samples(arm):
        ref = reference_state(arm, q, p, None, gravity)
        close(arm.task_compliance(q, p, gravity), ref["C_x"], "task_compliance")
        tip, C_x = arm.tip_and_compliance(q, p, gravity)
        close(tip, ref["tip"], "tip")
        close(C_x, ref["C_x"], "C_x")
        tip_only, none = arm.tip_and_compliance(q, None, gravity)
        close(tip_only, ref["tip"], "tip only")
        assert none is None


def test_volumes_equal_the_muscle_volumes(arm: ArmModel) -> None:
    for q, _p, _u in samples(arm):
        close(arm.fused.volumes(q), arm.muscle_volumes(q), "volumes")


def test_a_singular_stiffness_fails_as_before(baseline: ArmModel) -> None:
    """Zero pressures without gravity leave K_q singular: the compiled pass hands over to numpy, which
    raises numpy's LinAlgError as the model always did (after the gufunc's own RuntimeWarning)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(np.linalg.LinAlgError):
            baseline.evaluate(np.zeros(12), np.zeros(24), gravity=False)


def test_calls_leave_no_state_behind(baseline: ArmModel) -> None:
    """The pass keeps only constants: interleaved calls give the same numbers as fresh ones."""
    (q1, p1, _u1), (q2, _p2, u2) = list(samples(baseline, 2))[1:]
    a = baseline.evaluate(q1, p1)
    baseline.evaluate_leading(q2, u2)
    evaluate_reference(baseline, q2, u2)
    b = baseline.evaluate(q1, p1)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
