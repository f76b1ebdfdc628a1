"""``umarm compliance`` through the real CLI entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from host.model import load_arm
from tools.cli import main


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(["compliance", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_default_json_has_every_key_and_the_model_values(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys)
    for key in ("C_x", "principal_compliance_m_per_N", "isotropy", "energy_J", "tip_m", "J", "K_q", "J_c",
                "pressures_kPa"):
        assert key in out
    assert np.shape(out["C_x"]) == (3, 3) and np.shape(out["J"]) == (3, 12)
    assert np.shape(out["K_q"]) == (12, 12) and np.shape(out["J_c"]) == (6, 12)
    assert len(out["pressures_kPa"]) == 24 and len(out["tip_m"]) == 3
    pc = out["principal_compliance_m_per_N"]
    assert pc == sorted(pc) and out["isotropy"] == pytest.approx(pc[0] / pc[-1])
    arm = load_arm("baseline")
    q0, p0 = arm.default_state()
    st = arm.evaluate(q0, p0)
    np.testing.assert_allclose(out["C_x"], st.C_x)
    np.testing.assert_allclose(out["K_q"], st.K_q)  # gravity term included by default
    np.testing.assert_allclose(out["pressures_kPa"], p0 / 1e3)
    assert out["energy_J"] == pytest.approx(st.energy_J)


def test_explicit_q_and_p_on_the_s_curve(capsys: pytest.CaptureFixture[str]) -> None:
    q = [0.1, -0.05] + [0.0] * 10
    p = [180.0 + k for k in range(24)]
    out = _json(capsys, "--arm", "s_curve", "--q", *map(str, q), "--p", *map(str, p))
    st = load_arm("s_curve").evaluate(np.array(q), np.array(p) * 1e3)
    np.testing.assert_allclose(out["tip_m"], st.tip)
    np.testing.assert_allclose(out["J_c"], st.J_c * 1e3)  # per kPa, as the table
    assert out["pressures_kPa"] == pytest.approx(p)


def test_j_c_has_one_unit_labelled_in_the_table_and_the_json(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys)
    assert out["units"]["J_c"].startswith("m/N per kPa of leading pressure")
    assert main(["compliance"]) == 0
    lines = capsys.readouterr().out.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("J_c ("))
    assert lines[k] == f"J_c ({out['units']['J_c']}):"
    table = np.array([[float(x) for x in ln.split()] for ln in lines[k + 1:k + 7]])
    np.testing.assert_allclose(table, out["J_c"], rtol=5e-3, atol=1e-12)  # the same numbers, same unit


def test_no_gravity_gives_the_block_diagonal_actuator_stiffness(capsys: pytest.CaptureFixture[str]) -> None:
    K = np.array(_json(capsys, "--no-gravity")["K_q"])
    assert K[0, 2] == 0.0 and K[0, 0] > 0


def test_readable_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compliance", "--arm", "s_curve"]) == 0
    text = capsys.readouterr().out
    assert "principal compliances" in text and "isotropy" in text and "C_x (m/N)" in text


@pytest.mark.parametrize(("argv", "needle"), [
    (["--q", "0", "0"], "--q: expected 12 values, got 2"),
    (["--q", *["0"] * 11, "abc"], "--q[11] = 'abc': expected a number"),
    (["--p", *["200"] * 23], "--p: expected 24 values, got 23"),
    (["--p", *["200"] * 23, "450"], "p[23] = 450 kPa: expected within the pressure limits"),
    (["--q", "2.0", *["0"] * 11], "q[0] = 2 rad: expected within the joint limits"),
    (["--arm", "no_such_arm"], "no_such_arm: no such morphology file"),
])
def test_bad_arguments_give_one_line_and_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str],
                                                needle: str) -> None:
    assert main(["compliance", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
