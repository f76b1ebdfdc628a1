"""``--plot`` means one thing for every command that has it: a folder (created if missing) the command
writes its PNG into, checked before the computation -- a bad path fails in a second with one line and
exit code 2, not after minutes of simulation."""

from __future__ import annotations

import argparse
import importlib
import os
from pathlib import Path

import pytest

from tools.cli import COMMANDS, main
from tools.plotting import DPI, plot_folder

# command -> (extra arguments, module attribute that starts the computation, the PNG it writes)
PLOTTING = {
    "figure8": ([], "tools.cmd_figure8", "run_figure8", "figure8.png"),
    "ic-benchmark": (["--transitions", "1"], "tools.cmd_ic_benchmark", "run_benchmark", "ic_benchmark.png"),
    "ic-tradeoff": (["--transitions", "1"], "experiments.ic_tradeoff", "run_tradeoff", "ic_tradeoff.png"),
    "reconfig": ([], "tools.cmd_reconfig", "isotropy_study", "reconfig.png"),
    "replay": (["some_run"], "tools.cmd_replay", "run_replay", "replay.png"),
    "validate-compliance": (["--source", "ideal"], "experiments.compliance_validation", "run_validation",
                            "compliance_validation.png"),
}


class ComputationReachedError(Exception):
    """Raised by the patched computation: reaching it means every input check passed."""


def _forbid_computation(monkeypatch: pytest.MonkeyPatch, command: str) -> list[bool]:
    _argv, module, attr, _png = PLOTTING[command]
    calls: list[bool] = []

    def computation(*_a: object, **_k: object) -> None:
        calls.append(True)
        raise ComputationReachedError

    monkeypatch.setattr(importlib.import_module(module), attr, computation)
    return calls


def _argv(command: str, plot: Path, tmp_path: Path) -> list[str]:
    extra, *_ = PLOTTING[command]
    out = ["--out", str(tmp_path / "run")] if command in ("figure8", "replay") else []
    return [command, *extra, "--plot", str(plot), *out]


def _plot_action(command: str) -> argparse.Action | None:
    parser = argparse.ArgumentParser()
    importlib.import_module(COMMANDS[command][0]).add_arguments(parser)
    return next((a for a in parser._actions if "--plot" in a.option_strings), None)


def test_every_plot_option_is_a_folder_with_the_same_help() -> None:
    having = {name for name in COMMANDS if _plot_action(name) is not None}
    assert having == set(PLOTTING)
    for name, (_argv, _module, _attr, png) in PLOTTING.items():
        action = _plot_action(name)
        assert action is not None and action.metavar == "DIR"
        assert action.help.startswith(f"write {png} (")
        assert action.help.endswith("into this folder (created if missing; checked before the computation "
                                    "starts)")


@pytest.mark.parametrize("command", sorted(PLOTTING))
@pytest.mark.parametrize("bad", ["a_file", "fig.png", "a_file/sub"])
def test_a_bad_plot_path_fails_before_the_computation(command: str, bad: str, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    calls = _forbid_computation(monkeypatch, command)
    (tmp_path / "a_file").write_text("not a folder")
    assert main(_argv(command, tmp_path / bad, tmp_path)) == 2
    err = capsys.readouterr().err
    assert not calls, "the computation ran before --plot was checked"
    assert err.count("\n") == 1 and "--plot" in err and "Traceback" not in err, err
    assert not (tmp_path / "run").exists()  # nor a run folder made for nothing
    assert not (tmp_path / "fig.png").exists()


@pytest.mark.parametrize("command", sorted(PLOTTING))
def test_a_good_plot_folder_is_created_before_the_computation(command: str, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _forbid_computation(monkeypatch, command)
    folder = tmp_path / "new" / "plots"
    with pytest.raises(ComputationReachedError):
        main(_argv(command, folder, tmp_path))
    assert calls == [True] and folder.is_dir()


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_an_unwritable_folder_is_refused(tmp_path: Path) -> None:
    from umarm_errors import UmarmError

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(UmarmError, match="not writable"):
            plot_folder(ro)
    finally:
        ro.chmod(0o700)


def test_figures_are_saved_at_report_resolution() -> None:
    assert DPI >= 150
