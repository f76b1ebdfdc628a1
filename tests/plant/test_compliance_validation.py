"""The simulated compliance validation: the goal on a small case count, the JSON contract, the CLI."""

import json

import numpy as np
import pytest

from experiments.compliance_validation import (
    ValidationConfig,
    force_directions,
    random_feasible_target,
    run_validation,
)
from host.model import ArmModel
from tools.cli import main
from umarm_errors import UmarmError


def test_random_targets_are_feasible_and_hold_their_posture(arm: ArmModel) -> None:
    rng = np.random.default_rng(0)
    cfg = ValidationConfig()
    for _ in range(5):
        q, p = random_feasible_target(arm, rng, cfg)
        assert np.all(p >= arm.p_min) and np.all(p <= arm.p_max)
        assert np.max(np.abs(arm.torque_residual(q, p))) < 1e-9
        assert np.linalg.eigvalsh(arm.stiffness(q, p))[0] > 0


def test_force_directions_span_the_two_most_compliant_axes() -> None:
    C = np.diag([0.2, 0.1, 0.001])
    f, plane = force_directions(C, 8, 0.003)
    assert f.shape == (8, 3)
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 0.003 / 0.2)
    np.testing.assert_allclose(np.abs(f[:, 2]), 0.0, atol=1e-15)  # never along the stiff axis
    assert np.max(np.linalg.norm(f @ C, axis=1)) == pytest.approx(0.003)
    np.testing.assert_allclose(np.abs(plane), [[1, 0, 0], [0, 1, 0]], atol=1e-15)


def test_ideal_sources_meet_the_goal(arm: ArmModel) -> None:
    result = run_validation(arm, ValidationConfig(cases=2, directions=3, seed=1))
    assert len(result.cases) == 2 and all(len(c.directions) == 3 for c in result.cases)
    assert result.mean_relative_error <= 0.05
    assert result.passed
    for case in result.cases:
        # The unloaded rest posture is the model's equilibrium at the target pressures.
        assert np.max(np.abs(np.array(case.q) - np.array(case.q_target))) < 1e-3
        for d in case.directions:
            assert np.linalg.norm(d.dx_model_m) == pytest.approx(np.linalg.norm(d.dx_sim_m), rel=0.05)


def test_regulated_pressures_meet_the_goal(arm: ArmModel) -> None:
    """The nodes' firmware and regulators (over DBC frames) hold the pressures instead of ideal sources."""
    cfg = ValidationConfig.for_source("regulators", cases=1, directions=2, seed=2)
    result = run_validation(arm, cfg)
    assert result.mean_relative_error <= 0.05


def test_cli_json_has_the_documented_keys(tmp_path, capsys) -> None:
    png = tmp_path / "plots" / "compliance_validation.png"  # --plot DIR, as for every command
    code = main(["validate-compliance", "--source", "ideal", "--cases", "1", "--directions", "2",
                 "--seed", "3", "--json", "--plot", str(tmp_path / "plots")])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"cases", "mean_relative_error"}
    case = out["cases"][0]
    assert len(case["pressures_kPa"]) == 24 and len(case["q"]) == 12
    for d in case["directions"]:
        assert set(d) >= {"force_N", "dx_sim_m", "dx_model_m", "relative_error"}
    errors = [d["relative_error"] for d in case["directions"]]
    assert out["mean_relative_error"] == pytest.approx(np.mean(errors))
    assert png.stat().st_size > 10_000
    from PIL import Image

    with Image.open(png) as im:
        assert round(im.info["dpi"][0]) >= 150


def test_plot_names_e1_e2_and_the_force(tmp_path, monkeypatch) -> None:
    """The figure is inspected before saving: each panel says what e1, e2 are and how large the force is."""
    import tools.cmd_validate_compliance as cmd
    from experiments.compliance_validation import CaseResult, DirectionResult, ValidationResult

    plane = [[0.6, 0.8, 0.0], [-0.8, 0.6, 0.0]]
    c1, c2 = 0.02, 0.01  # m/N along e1, e2
    dirs = []
    for ang in np.linspace(0, 2 * np.pi, 4, endpoint=False):
        f = 0.5 * (np.cos(ang) * np.array(plane[0]) + np.sin(ang) * np.array(plane[1]))  # |f| = 0.5 N
        dx = c1 * (f @ plane[0]) * np.array(plane[0]) + c2 * (f @ plane[1]) * np.array(plane[1])
        dirs.append(DirectionResult(f.tolist(), (1.01 * dx).tolist(), dx.tolist(), 0.01))
    case = CaseResult([200.0] * 24, [0.0] * 12, [0.0] * 12, [0, 0, -1], [1e-4, c2, c1], plane, 1.0, True,
                      dirs)
    seen = {}
    monkeypatch.setattr(cmd, "save_figure", lambda fig, path: seen.setdefault("fig", fig) and path)
    cmd._plot(ValidationResult("baseline", "ideal", 0, [case, case]), tmp_path)
    fig = seen["fig"]
    axes = [ax for ax in fig.get_axes() if ax.get_visible()]
    assert len(axes) == 2
    for ax in axes:
        assert "|f| = 0.5 N" in ax.get_title()
        assert "e1 = (+0.60, +0.80, +0.00), e2 = (-0.80, +0.60, +0.00)" in ax.get_title()
        assert ax.get_xlabel() == "tip displacement along e1 [mm]"
        assert ax.get_ylabel() == "tip displacement along e2 [mm]"
    assert "e1, e2: the model's two most compliant principal directions" in fig._suptitle.get_text()
    (legend,) = fig.legends
    assert len(legend.get_texts()) == 4
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_cli_reports_bad_input_on_one_line(capsys) -> None:
    assert main(["validate-compliance", "--arm", "/no/such/arm.toml"]) == 2
    err = capsys.readouterr().err
    assert "no such morphology file" in err and "Traceback" not in err
    assert main(["validate-compliance", "--cases", "0"]) == 2
    assert "argument --cases: expected an integer >= 1, got '0'" in capsys.readouterr().err


def test_bad_config_is_rejected() -> None:
    with pytest.raises(UmarmError, match="source"):
        ValidationConfig(source="magic")
