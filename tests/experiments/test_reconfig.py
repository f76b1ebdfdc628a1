"""Reconfiguration study (paper Fig. 8): the straight stack is singular at rest, the S-curve is not."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.reconfig import SWEEP_RAD, isotropy_study, sample_workspace
from host.model import load_arm
from tools.cli import main


@pytest.fixture(scope="module")
def cli_json() -> dict:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["reconfig", "--json"]) == 0
    return json.loads(buf.getvalue())


def test_json_has_every_arm_with_the_issue_keys(cli_json: dict) -> None:
    for name in ("baseline", "s_curve", "s_curve_tuned"):
        rep = cli_json[name]
        assert len(rep["principal_stiffness_N_per_m"]) == 3
        assert len(rep["pressures_kPa"]) == 24
        assert 0.0 <= rep["isotropy"] <= 1.0
    assert cli_json["goals"]["met"] is True


def test_baseline_is_singular_and_s_curve_near_isotropic(cli_json: dict) -> None:
    base, s = cli_json["baseline"], cli_json["s_curve"]
    assert base["isotropy"] < 0.05
    assert base["principal_stiffness_N_per_m"][0] is None  # zero compliance along the arm axis
    assert s["isotropy"] >= 0.85
    k = np.array(s["principal_stiffness_N_per_m"], float)
    assert np.all(np.isfinite(k)) and np.all(k > 0)
    # stiffness = 1 / compliance, stiffest first
    c = np.array(s["principal_compliance_m_per_N"])
    assert k == pytest.approx(1.0 / c)
    assert list(k) == sorted(k, reverse=True)


def test_the_paper_reading_is_near_the_papers_isotropy_and_the_tuned_variant_a_sphere(cli_json: dict) -> None:
    paper = cli_json["paper"]["s_curve"]["isotropy"]
    assert cli_json["s_curve"]["isotropy"] == pytest.approx(paper, abs=0.05)
    assert cli_json["s_curve_tuned"]["isotropy"] > 0.99


@pytest.mark.parametrize("name", ["s_curve", "s_curve_tuned"])
def test_the_stiffness_level_is_the_pressure_level(cli_json: dict, name: str) -> None:
    """Scaling the isotropic pressures to the paper's stiffest 12.8 N/m keeps the isotropy: the level of
    the paper's 12 N/m is a pressure level, the geometry sets the isotropy."""
    rep = cli_json[name]
    level = rep["at_paper_stiffness"]
    assert level["principal_stiffness_N_per_m"][0] == pytest.approx(12.8, rel=1e-9)
    assert level["isotropy"] == pytest.approx(rep["isotropy"], rel=1e-9)
    assert level["pressure_scale"] < 1 and level["within_limits"]
    assert cli_json["baseline"]["at_paper_stiffness"] is None  # singular: no stiffest direction to scale


@pytest.mark.parametrize("name", ["baseline", "s_curve"])
def test_pressures_hold_q0_without_gravity_and_respect_limits(name: str) -> None:
    arm = load_arm(name)
    st = isotropy_study(arm)
    assert np.all(st.p >= arm.p_min - 1e-6) and np.all(st.p <= arm.p_max + 1e-6)
    # independent check through the model: q = 0 is a gravity-free equilibrium at these pressures
    assert np.max(np.abs(arm.torque_residual(np.zeros(12), st.p, gravity=False))) < 1e-8
    # and the reported isotropy is the actuator-only compliance's
    w = np.linalg.eigvalsh(arm.task_compliance(np.zeros(12), st.p, gravity=False))
    assert st.isotropy == pytest.approx(max(w[0], 0.0) / w[-1], abs=1e-9)


def test_workspace_samples_stay_in_the_sweep_and_sections_are_slabs() -> None:
    arm = load_arm("baseline")
    ws = sample_workspace(arm, 400, np.random.default_rng(1), half_width_m=0.05)
    reach = np.linalg.norm(ws.tips - arm.morph.base_position_m, axis=1)
    assert reach.max() <= 1.0 + 1e-9  # never longer than the straight arm
    xz = ws.section("xz")
    near = np.abs(ws.tips[:, 1] - ws.center[1]) <= 0.05
    assert len(xz) == int(near.sum()) > 0
    assert pytest.approx(np.deg2rad(40.0)) == SWEEP_RAD


def test_plot_writes_png(tmp_path, capsys: pytest.CaptureFixture[str], monkeypatch) -> None:
    """Inspected before saving: units on every axis (3-D too), the ellipsoid colours named; 150 dpi."""
    import tools.cmd_reconfig as cmd
    import tools.plotting

    seen = {}

    def keep(fig, path):
        seen["labels"] = [(ax.get_xlabel(), ax.get_ylabel(), getattr(ax, "get_zlabel", lambda: None)())
                          for ax in fig.get_axes()]
        seen["legends"] = [[t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []
                           for ax in fig.get_axes()]
        return tools.plotting.save_figure(fig, path)

    monkeypatch.setattr(cmd, "save_figure", keep)
    assert main(["reconfig", "--plot", str(tmp_path), "--samples", "200"]) == 0
    assert (tmp_path / "reconfig.png").stat().st_size > 10_000
    assert "isotropy" in capsys.readouterr().out
    labels, legends = seen["labels"], seen["legends"]
    assert len(labels) == 12
    for row in (0, 4, 8):  # per arm: skeleton (m), ellipsoid (mm/N), two sections (m)
        assert labels[row] == ("x [m]", "y [m]", "z [m]")
        assert labels[row + 1] == ("x [mm/N]", "y [mm/N]", "z [mm/N]")
        assert labels[row + 2][:2] == ("x [m]", "z [m]") and labels[row + 3][:2] == ("y [m]", "z [m]")
        ellipsoid = legends[row + 1]
        assert [t.split(" axis:")[0] for t in ellipsoid[1:]] == ["stiffest", "middle", "softest"]
        assert all(t.endswith("N/m") or "singular" in t for t in ellipsoid[1:])
    assert "stiffest axis: singular, drawn thin" in legends[1]  # the straight stack at rest
    from PIL import Image

    with Image.open(tmp_path / "reconfig.png") as im:
        assert round(im.info["dpi"][0]) >= 150


def test_bad_samples_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reconfig", "--samples", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--samples" in err and "\n" not in err
    assert main(["reconfig", "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err
