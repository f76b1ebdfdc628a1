"""Table I as curves (experiments.ic_tradeoff): every point of a front solves the same transitions, and
more effort never costs accuracy along a front."""

from __future__ import annotations

import json

import pytest

from experiments.ic_solvers import SolverConfig
from experiments.ic_tradeoff import run_tradeoff
from host.model import load_arm
from tools.cli import main


@pytest.fixture(scope="module")
def tradeoff():
    return run_tradeoff(load_arm("baseline"), transitions=2, seed=3, spreads=(0.2, 0.4),
                        tolerances=(0.05, SolverConfig.tol_c, 1e-3), de_iterations=(3, 30))


def test_a_front_point_solves_the_same_transitions_as_the_spread_curve(tradeoff) -> None:
    at_default = next(p for p in tradeoff.front["iterative"] if p.setting == SolverConfig.tol_c)
    on_curve = next(p for p in tradeoff.spread["iterative"] if p.setting == tradeoff.front_spread)
    assert at_default.compliance_error == pytest.approx(on_curve.compliance_error, rel=1e-12)


def test_more_effort_never_costs_accuracy_along_a_front(tradeoff) -> None:
    it = [p.compliance_error for p in tradeoff.front["iterative"]]  # loosest tolerance first
    de = [p.compliance_error for p in tradeoff.front["global"]]  # fewest generations first
    assert it[-1] <= it[0] + 1e-12 and de[-1] <= de[0] + 1e-12
    assert [p.setting for p in tradeoff.front["global"]] == [3.0, 30.0]


def test_the_json_carries_both_curves_and_the_papers_point(tradeoff) -> None:
    out = json.loads(json.dumps(tradeoff.to_dict()))
    assert [p["posture_spread"] for p in out["against_spread"]["global"]] == [0.2, 0.4]
    assert out["paper"]["global"]["solve_time_ms"] == 301.1
    assert {"tol_c", "compliance_error_mean", "solve_time_ms"} <= set(out["front"]["iterative"][0])


def test_bad_transitions_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ic-tradeoff", "--transitions", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--transitions" in err and "\n" not in err
