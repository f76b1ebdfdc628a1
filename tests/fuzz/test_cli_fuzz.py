"""Argument fuzzing of every ``umarm`` subcommand (``tools.cli.COMMANDS``) through ``tools.cli.main``.

Argument lists are built from each subcommand's own parser (its options, their types and choices):
known options with good or bad values (``0``, ``-1``, ``nan``, ``1e400``, ``x``, empty), ``--opt=value``
spellings, options without their value, unknown options, stray words, paths that do not exist, a
directory where a file is expected, files that are not TOML / JSON / a DBC / a trace, bus specs that
do not parse or cannot open. Every list either ends in ``--help`` (exit 0), or fails with exit code 2
and exactly one line on stderr naming the command -- or gets past every check of the command's input:
the first step that would start real work (open a bus, build the emulated arm, run a system, a
benchmark or a study) is replaced by a stub that stops the test there, so nothing long runs and no
bus is opened. The cheap commands (compliance, compare, dbc-c) run to the end in a scratch folder.
Never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tests.fuzz.common import BUDGET, STATS, Stats
from tools.cli import COMMANDS, _SubcommandParser, main


class ReachedError(Exception):
    """A stubbed step that starts real work was called: the arguments passed every input check."""


# Where real work starts, per module attribute (looked up by the commands when they run).
SINKS = [
    ("host.can_io", "open_bus"), ("host.app", "HostApp"), ("host.pose_source", "PoseSource"),
    ("bench.system", "run_system"), ("bench.runner", "EmulatedArm"), ("bench.runner", "BenchRunner"),
    ("tools.cmd_figure8", "run_figure8"), ("tools.cmd_ic_benchmark", "run_benchmark"),
    ("tools.cmd_reconfig", "isotropy_study"), ("tools.cmd_replay", "run_replay"),
    ("tools.cmd_step_response", "step_response"), ("experiments.compliance_validation", "run_validation"),
    ("host.perf", "measure"), ("host.lockstep", "run_quasi_static"), ("tools.cmd_bus_report", "analyse"),
    ("bench.campaign.runner", "run_campaign"), ("experiments.ic_tradeoff", "run_tradeoff"),
]
# Modules that import a stubbed name themselves (``from bench.runner import EmulatedArm``) are stubbed
# first, so they bind the real one and the stub never outlives this module's tests.
SINKS = [("bench.commission", "commission_bench"), ("host.pose_bridge", "MocapClient"),
         ("host.pose_bridge", "PoseSender"), *SINKS]
RUNS_TO_THE_END = {"compliance", "compare", "dbc-c"}  # fast: exit 0 or 1 is a result, not a failure
NEVER = ("socketcan", "udp_multicast", "multicast")  # buses a test must not open (DESIGN: no traffic)


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A scratch working folder with the files the fuzz points at, and the sinks stubbed."""
    root = tmp_path_factory.mktemp("cli")
    (root / "garbage.toml").write_text("this = [is not toml\n", encoding="utf-8")
    (root / "empty.toml").write_text("", encoding="utf-8")
    (root / "latin1.toml").write_bytes(b"name = \"\xe9\"\n")
    (root / "a_dir.toml").mkdir()
    (root / "folder").mkdir()
    (root / "file.txt").write_text("not a folder\n", encoding="utf-8")
    (root / "bad.dbc").write_text("VERSION \"\"\nBO_ x\n", encoding="utf-8")
    (root / "trace.asc").write_text("date Mon Jan 1\n garbage\n", encoding="utf-8")
    (root / "run_bad").mkdir()
    (root / "run_bad" / "summary.json").write_text("{not json", encoding="utf-8")
    (root / "run_list").mkdir()
    (root / "run_list" / "metrics.json").write_text("[1, 2]", encoding="utf-8")
    (root / "run_ok").mkdir()
    summary = {"exit_code": 0, "metrics": {"tip_rmse_mm": 3.5}}
    (root / "run_ok" / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    mp = pytest.MonkeyPatch()
    mp.chdir(root)
    for module, name in SINKS:
        mod = importlib.import_module(module)

        def stub(*args: object, _where: str = f"{module}.{name}", **kwargs: object) -> None:
            raise ReachedError(_where)

        mp.setattr(mod, name, stub)
    yield root
    mp.undo()


# -- values ---------------------------------------------------------------------------------------
NUMBER_GOOD = ["1", "0.5", "2", "10", "150"]
NUMBER_BAD = ["0", "-1", "-0.5", "nan", "inf", "-inf", "1e400", "x", "", " ", "1,5", "0x10", "1e-400", "--1",
              "1" + "0" * 5000]
JUNK = ["--nope", "-x", "--", "-", "---", "--json=1", "a b", "\n", "x\ny", "--help-me", "ä", "@file", "%s"]
PATHS = ["missing.toml", "no/such/dir/file.toml", "garbage.toml", "empty.toml", "latin1.toml", "a_dir.toml",
         "folder", "file.txt", "", "."]
BY_DEST = {
    "arm": ["baseline", "s_curve", "nosuch", *PATHS],
    "task": ["hold", "figure8", "nosuch", *PATHS],
    "lockstep": ["hold", "nosuch", *PATHS],
    "config": PATHS,
    "scenario": ["bench/scenarios/hil/nominal_hold.toml", *PATHS],
    "dbc": ["bad.dbc", *PATHS],
    "state": PATHS,
    "trace": ["trace.asc", *PATHS],
    "run_a": ["run_ok", "run_bad", "run_list", *PATHS],
    "run_b": ["run_ok", "run_bad", "run_list", *PATHS],
    "out": ["folder/new", "no/such/parent/run", "file.txt", "folder", "file.txt/x"],
    "out_dir": ["folder/c", "file.txt", "file.txt/x", "no/such/parent/c"],
    "plot": ["folder/plots", "file.txt", "x.png", "no/such/parent/p", "file.txt/x"],
    "bus": ["virtual:fuzz", "virtual", "nosuch:x", "unix", "unix:", ":x", "", "unix:/no/such/folder",
            "UNIX:x", "virtual:x:y"],
    "pose": ["udp://127.0.0.1:0", "nonsense", "udp://127.0.0.1:99999", "tcp://1.2.3.4:5", "udp://:x", ""],
    "methods": ["iterative", "global", "iterative,global", "", ",", "nope", "iterative,,x"],
    "nodes": ["1,9", "0", "25", "x", "", ",", "1,,2", "-1", "1.5"],
    "name": ["umarm", "my_db", "1abc", "", "a-b", "x y"],
    "q": ["0", "0.1", "-0.1", "x", "nan", "1e400", "2"],
    "p": ["100", "0", "-5", "600", "x", "inf"],
}


def _actions(command: str) -> list[argparse.Action]:
    module = importlib.import_module(COMMANDS[command][0])
    parser = _SubcommandParser(prog=f"umarm {command}")
    module.add_arguments(parser)
    return [a for a in parser._actions if a.dest != "help"]


def _values(action: argparse.Action) -> st.SearchStrategy[str]:
    if action.choices:
        return st.sampled_from([*action.choices, "nope", "", str(next(iter(action.choices))).upper()])
    if action.dest in BY_DEST:
        return st.sampled_from(BY_DEST[action.dest]) | st.text(max_size=6)
    if action.type is not None and action.type not in (str, Path):
        return st.sampled_from(NUMBER_GOOD + NUMBER_BAD) | st.text(max_size=5)
    return st.sampled_from(PATHS) | st.text(max_size=8)


@st.composite
def arguments(draw: st.DrawFn, command: str) -> list[str]:
    actions = _actions(command)
    options = [a for a in actions if a.option_strings]
    positionals = [a for a in actions if not a.option_strings]
    argv: list[str] = []
    if draw(st.integers(0, 9)) < 7:  # usually the required ones, so parsing gets to the command
        for a in positionals:
            argv.append(draw(_values(a)))
        for a in options:
            if a.required:
                argv += [a.option_strings[0], draw(_values(a))]
    for _ in range(draw(st.integers(0, 5))):
        what = draw(st.sampled_from(["option", "option", "option", "bare", "eq", "junk", "positional"]))
        if what == "junk":
            argv.append(draw(st.sampled_from(JUNK) | st.text(max_size=6)))
        elif what == "positional":
            argv.append(draw(st.sampled_from(PATHS)))
        elif options:
            a = draw(st.sampled_from(options))
            opt = draw(st.sampled_from(a.option_strings))
            if a.nargs == 0 or what == "bare":
                argv.append(opt)
            elif what == "eq":
                argv.append(f"{opt}={draw(_values(a))}")
            elif a.nargs == "+":
                argv += [opt, *draw(st.lists(_values(a), min_size=0, max_size=30))]
            else:
                argv += [opt, draw(_values(a))]
    if draw(st.integers(0, 19)) == 0:
        argv.insert(draw(st.integers(0, len(argv))), draw(st.sampled_from(["--help", "-h"])))
    return argv


# -- the property --------------------------------------------------------------------------------------
class CliStats(Stats):
    exit_2: int = 0
    reached: int = 0
    ran: int = 0
    helped: int = 0

    def line(self, name: str) -> str:
        return (f"{name}: {self.examples} argument lists: {self.exit_2} one-line errors (exit 2), "
                f"{self.reached} passed every input check (stopped at the first real step), "
                f"{self.ran} ran to the end, {self.helped} --help")


def check_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    command = argv[0]
    stats = STATS.setdefault("CLI arguments", CliStats())
    assert not any(n in a for a in argv for n in NEVER)
    stats.examples += 1
    capsys.readouterr()
    try:
        code = main(list(argv))
    except ReachedError:
        stats.reached += 1
        return
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    if code == 2:
        lines = err.splitlines()
        assert len(lines) == 1, f"umarm {argv!r}: exit 2 with {len(lines)} lines on stderr: {err!r}"
        assert lines[0].startswith(f"umarm {command}: error: "), lines
        stats.exit_2 += 1
    elif "--help" in argv or "-h" in argv:
        assert code == 0, (argv, code, err)
        stats.helped += 1
    else:
        assert command in RUNS_TO_THE_END and code in (0, 1), (argv, code, err)
        stats.ran += 1


@pytest.mark.parametrize("command", list(COMMANDS))
@settings(max_examples=BUDGET.cli_examples, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_cli_arguments_fuzz(command: str, data: st.DataObject, sandbox: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    check_cli([command, *data.draw(arguments(command), label="arguments")], capsys)


# Defects the fuzz found (docs/hil.md, "Fuzzing"), each as a plain example.
REGRESSIONS = [
    ["perf", "stray\nword"],  # argparse's "unrecognized arguments" quoted the word raw: two lines
    ["compare", "run_ok", "x\ny"],  # the missing folder's name, raw
    ["host", "--bus", "virtual:fuzz", "--listen-only", "--config", "garbage.toml"],
    ["host", "--bus", "virtual:fuzz", "--listen-only", "--config", "latin1.toml"],
    ["step-response", "--config", "a_dir.toml"],
    ["step-response", "--config", "latin1.toml"],
]


@pytest.mark.parametrize("argv", REGRESSIONS, ids=lambda a: " ".join(a).replace("\n", "\\n"))
def test_cli_regressions(argv: list[str], sandbox: Path, capsys: pytest.CaptureFixture[str]) -> None:
    check_cli(argv, capsys)


@example(argv=["nosuch"])
@given(argv=st.lists(st.sampled_from([*JUNK, "nosuch", "--version"]) | st.text(max_size=6), max_size=3))
@settings(max_examples=BUDGET.cli_examples, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_top_level_fuzz(argv: list[str], sandbox: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``umarm`` itself: help (exit 0 with -h/--help), or one error line and exit 2."""
    capsys.readouterr()
    if argv and argv[0] in COMMANDS:
        return
    code = main(argv)
    err = capsys.readouterr().err
    if argv and argv[0] in ("-h", "--help"):
        assert code == 0
    else:
        assert code == 2 and len(err.splitlines()) <= 1, (argv, err)
