"""Static IC benchmark (paper Table I): adapters call the host's steps, both solvers stay feasible,
the iterative one reduces the compliance error; the JSON has the issue's keys."""

from __future__ import annotations

import json

import numpy as np
import pytest

import experiments.ic_solvers as solvers
from experiments.batch_compliance import affine_compliance, relative_errors
from experiments.ic_benchmark import run_benchmark
from experiments.sampling import pressure_band, sample_equilibrium
from host.controller import compliance_error
from host.model import load_arm
from tools import cmd_ic_benchmark
from tools.cli import main
from tools.cmd_ic_benchmark import unmet_goals


@pytest.fixture(scope="module")
def baseline():
    return load_arm("baseline")


@pytest.fixture(scope="module")
def small_run(baseline):
    return run_benchmark(baseline, 3, seed=5)


def test_samples_are_stable_gravity_equilibria_in_the_band(baseline) -> None:
    rng = np.random.default_rng(3)
    lo, hi = pressure_band(baseline, 0.1)
    for _ in range(3):
        s = sample_equilibrium(baseline, rng, 0.1)
        assert np.all(s.p >= lo) and np.all(s.p <= hi)
        assert np.max(np.abs(baseline.torque_residual(s.q, s.p, gravity=True))) < 1e-8
        assert np.linalg.eigvalsh(baseline.stiffness(s.q, s.p, gravity=True))[0] > 0


@pytest.mark.parametrize("name", ["baseline", "s_curve"])
def test_batched_compliance_matches_the_model(name: str) -> None:
    arm = load_arm(name)
    rng = np.random.default_rng(0)
    q = rng.uniform(0.3 * arm.q_min, 0.3 * arm.q_max)
    U = rng.uniform(100e3, 300e3, size=(4, 12))
    aff = affine_compliance(arm, q)
    C = aff.compliance(U)
    C_t = arm.evaluate_leading(q, U[0]).C_x
    for k in range(4):
        st = arm.evaluate_leading(q, U[k])
        assert C[k] == pytest.approx(st.C_x, rel=1e-7, abs=1e-12)
        assert aff.pressures(U[k:k + 1])[0] == pytest.approx(st.p, rel=1e-9)
    assert relative_errors(C, C_t) == pytest.approx([compliance_error(c, C_t, np.ones(6)) for c in C])
    w = np.array([1.0, 1.0, 0.0, 1.0, 0.0, 0.0])  # z left free, as a figure-8 profile does
    assert relative_errors(C, C_t, w) == pytest.approx([compliance_error(c, C_t, w) for c in C])


def test_de_keeps_every_pressure_in_the_box_and_beats_its_start(baseline) -> None:
    rng = np.random.default_rng(4)
    a, b = sample_equilibrium(baseline, rng), sample_equilibrium(baseline, rng)
    C_t = baseline.evaluate(a.q, a.p).C_x
    lo, hi = pressure_band(baseline, 0.1)
    cfg = solvers.SolverConfig(de_maxiter=15, de_popsize=5)
    u, gens = solvers.de_leading_pressures(baseline, b.q, C_t, lo, hi, cfg, seed=0)
    p = baseline.trailing_pressures(b.q, u)
    assert np.all(p >= lo - 1e-6) and np.all(p <= hi + 1e-6) and 0 < gens <= 15
    err = compliance_error(baseline.evaluate(b.q, p).C_x, C_t, np.ones(6))
    assert err < compliance_error(baseline.evaluate(b.q, b.p).C_x, C_t, np.ones(6))


def test_iterative_reduces_error_and_both_stay_within_limits(small_run, baseline) -> None:
    for t in small_run.transitions:
        it, gl = t.iterative_score, t.global_score
        assert it.compliance_error < t.start_error
        assert it.compliance_error < 0.5 * t.start_error or it.compliance_error < 0.02
        for sc in (it, gl):
            assert sc.feasible
            assert np.all(sc.p >= baseline.p_min) and np.all(sc.p <= baseline.p_max)
            assert sc.position_error_m < 1e-4  # both reached x*
            assert np.all(sc.q >= baseline.q_min) and np.all(sc.q <= baseline.q_max)
        # the trace starts at the start state and ends where the score is taken
        assert t.iterative.trace[0, 1] == pytest.approx(t.start_error, rel=1e-6)
        assert t.iterative.trace[-1, 1] == pytest.approx(it.compliance_error, rel=1e-3, abs=1e-4)
        assert len(t.iterative.trace) == t.iterative.steps + 1 <= 251


def test_summary_means_are_the_per_transition_means(small_run) -> None:
    s = small_run.summary()
    errs = [t.iterative_score.compliance_error for t in small_run.transitions]
    assert s["iterative"]["compliance_error_mean"] == pytest.approx(np.mean(errs))  # a fraction
    ratio = s["iterative"]["solve_time_ms"] / s["global"]["solve_time_ms"]
    assert s["time_ratio"] == pytest.approx(ratio)


def test_iterative_solver_calls_the_host_controller_steps(monkeypatch, baseline) -> None:
    calls = {"ik": 0, "ic": 0}
    real_ik, real_ic = solvers.ik_step, solvers.ic_step

    def ik(*a, **k):
        calls["ik"] += 1
        return real_ik(*a, **k)

    def ic(*a, **k):
        calls["ic"] += 1
        return real_ic(*a, **k)

    monkeypatch.setattr(solvers, "ik_step", ik)
    monkeypatch.setattr(solvers, "ic_step", ic)
    rng = np.random.default_rng(2)
    a, b = sample_equilibrium(baseline, rng), sample_equilibrium(baseline, rng)
    st = baseline.evaluate(a.q, a.p)
    sol = solvers.iterative_solve(baseline, b.q, baseline.leading(b.p), solvers.Target(st.tip, st.C_x),
                                  solvers.SolverConfig())
    assert 0 < calls["ik"] == calls["ic"] <= sol.steps  # one IK + one IC step per (accepted) iteration


def test_cli_json_keys_and_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["ic-benchmark", "--transitions", "2", "--json", "--de-maxiter", "10"])
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    # the solve-time goal is this machine's speed: met or not, the exit code says which
    assert code == (0 if out["goals"]["met"] else 1)
    assert out["goals"]["met"] == (not out["goals"]["unmet"])
    assert out["transitions"] == 2
    for side in ("iterative", "global"):
        for key in ("compliance_error_mean", "solve_time_ms", "energy_J", "position_error_mm"):
            assert np.isfinite(out[side][key])
    assert out["time_ratio"] > 0
    assert "transition 2/2" in cap.err  # progress counter on stderr
    assert main(["ic-benchmark", "--posture-spread", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--posture-spread" in err and "\n" not in err
    assert main(["ic-benchmark", "--seed", "-3"]) == 2
    assert "--seed" in capsys.readouterr().err


def test_unmet_goals_are_named_with_figure_and_threshold() -> None:
    it = {"compliance_error_mean": 0.075, "solve_time_ms": 2.0, "energy_J": 300.0}
    assert unmet_goals({"iterative": it, "global": {"energy_J": 400.0}}) == [
        "compliance error 7.50 % > 6.54 %"]
    it = {"compliance_error_mean": float("nan"), "solve_time_ms": 12.25, "energy_J": 410.0}
    assert unmet_goals({"iterative": it, "global": {"energy_J": 400.0}}) == [
        "compliance error nan % > 6.54 %", "solve time 12.2 ms > 5 ms",
        "energy 410.0 J >= global (DE) 400.0 J"]
    it = {"compliance_error_mean": 0.0654, "solve_time_ms": 5.0, "energy_J": 399.0}
    assert unmet_goals({"iterative": it, "global": {"energy_J": 400.0}}) == []


def test_cli_exits_1_naming_the_unmet_goal(monkeypatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(cmd_ic_benchmark.GOALS, "iterative_solve_time_ms_max", 1e-6)  # never met
    assert main(["ic-benchmark", "--transitions", "1", "--de-maxiter", "5"]) == 1
    line = capsys.readouterr().out.splitlines()[-1]
    assert line.startswith("goals ") and "NOT met: solve time " in line and "> 1e-06 ms" in line
    monkeypatch.setattr(cmd_ic_benchmark, "unmet_goals", lambda out: [])  # every goal met
    assert main(["ic-benchmark", "--transitions", "1", "--de-maxiter", "5"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].endswith(": met")
