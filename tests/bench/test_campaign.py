"""Campaigns (bench.campaign, ``umarm campaign``): real HIL points in virtual time, through the CLI.

One tiny campaign (node 3 or 7 drops out at 0.7 s: 2 points of about 1.6 simulated seconds) runs with 1
worker, again with 2 workers, and on an in-process Dask cluster resuming from one row of the first: every
row (trace digests included) must be the same, whoever ran it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from bench.campaign.point import VOLATILE, run_point
from bench.campaign.results import ResultStore
from bench.campaign.spec import load_campaign
from bench.campaign.stats import summary, wilson
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
NODE_DROPOUT = ROOT / "bench" / "scenarios" / "hil" / "node_dropout.toml"
TINY = f"""
[campaign]
name = "tiny"
scenarios = ["{NODE_DROPOUT}"]

[grid]
"faults[0].nodes" = [3, 7]
"faults[0].start_s" = 0.7
"faults[0].duration_s" = 0.2
"hil.duration_s" = 1.2
"hil.linger_s" = 0.1
seed = {{ count = 1, start = 5 }}

[pass]
exit_code = 3
estop_reason = "COMM_LOSS"
detect_cycles_max = 4.5

[metrics]
collect = ["stopped", "detect_cycles", "max_chamber_kpa_max", "tip_rmse_mm"]
"""


def _rows(out: Path) -> dict[str, dict[str, Any]]:
    rows = ResultStore(out).done()
    return {key: {k: v for k, v in r.items() if k not in VOLATILE} for key, r in rows.items()}


def _campaign(tmp: Path, capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any]]:
    code = main(["campaign", str(tmp / "tiny.toml"), "--json", *args])
    return code, json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("campaign")
    (tmp / "tiny.toml").write_text(TINY, encoding="utf-8")
    return tmp


@pytest.fixture(scope="module")
def one_worker(tiny: Path) -> tuple[int, dict[str, Any], str]:
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["campaign", str(tiny / "tiny.toml"), "--json", "--workers", "1",
                     "--out", str(tiny / "w1")])
    return code, json.loads(buf.getvalue()), str(tiny / "w1")


def test_one_worker_runs_every_point_with_summary_tables_and_plots(one_worker: Any) -> None:
    code, report, out = one_worker
    assert code == 0, report
    counts = (report["points"], report["rows"], report["ran"], report["errors"], report["passed"])
    assert counts == (2, 2, 2, 0, 2)
    rows = _rows(Path(out))
    assert {(r["faults[0].nodes"], r["seed"]) for r in rows.values()} == {(3, 5), (7, 5)}
    for r in rows.values():
        # the deployed 3-cycle rule: node n silent from 0.7 s -> stopped in the third cycle, naming it
        assert r["detect_cycles"] == 3.0 and r["stopped"] and r["passed"]
        assert f"VALVE_{r['faults[0].nodes']:02d}" in r["stop_cause"]
        assert r["limit_violations"] == 0 and r["frames_unaccounted"] == 0
        assert len(r["trace_sha256"]) == 64 and (Path(out) / r["run_dir"] / "hil.json").is_file()
    assert len({r["trace_sha256"] for r in rows.values()}) == 2
    summ = json.loads((Path(out) / "summary.json").read_text())
    assert [c["cell"] for c in summ["cells"]] == ["faults[0].nodes=3", "faults[0].nodes=7"]
    cell = summ["cells"][0]
    assert cell["runs"] == 1 and cell["pass_rate"] == 1.0
    assert cell["pass_ci95"] == pytest.approx(list(wilson(1, 1)), abs=1e-6)
    assert cell["metrics"]["detect_cycles"]["p95"] == 3.0
    header = (Path(out) / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["index", "point", "cell", "status", "passed", "failed", "error"]
    assert header.count("seed") == 1 and "trace_sha256" in header and "faults[0].nodes" in header
    assert report["plots"] and all(Path(p).stat().st_size > 1000 for p in report["plots"])


def test_two_workers_give_the_same_rows(one_worker: Any, tiny: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    _, _, out1 = one_worker
    code, report = _campaign(tiny, capsys, "--workers", "2", "--out", str(tiny / "w2"))
    assert code == 0 and (report["ran"], report["rows"]) == (2, 2)
    assert _rows(tiny / "w2") == _rows(Path(out1))


def test_a_dask_cluster_resumes_and_gives_the_same_row(one_worker: Any, tiny: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    distributed = pytest.importorskip("distributed")
    import psutil
    _, _, out1 = one_worker
    out = tiny / "dask"
    out.mkdir()  # one of the 2 points is there already, then a torn line (as an interrupt leaves it)
    first = (Path(out1) / "rows.jsonl").read_text().splitlines()[0]
    (out / "rows.jsonl").write_text(first + "\n{\"torn line", encoding="utf-8")
    # in this process: the scheduler and one worker thread, on loopback only. The scheduler serves HTTP
    # (health routes) even without a dashboard, on 0.0.0.0:8787 unless told: dashboard_address does.
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        listening = {c.laddr.ip for c in psutil.Process().net_connections("inet") if c.status == "LISTEN"}
        assert listening == {"127.0.0.1"}, listening
        code, report = _campaign(tiny, capsys, "--cluster", cluster.scheduler_address, "--out", str(out))
    assert code == 0 and report["executor"].startswith("Dask scheduler")
    assert (report["ran"], report["resumed_from_earlier"], report["rows"]) == (1, 1, 2)
    assert _rows(out) == _rows(Path(out1))


def test_a_point_that_raises_is_an_error_row(tmp_path: Path) -> None:
    campaign = tmp_path / "c.toml"
    campaign.write_text(TINY.replace('seed = { count = 1, start = 5 }', 'seed = 5\n"hil.arm" = "nosuch"'))
    point = load_campaign(campaign).points[0]
    (tmp_path / "points").mkdir()
    row = run_point(point, str(tmp_path))
    assert row["status"] == "error" and row["passed"] is False and "nosuch" in row["error"]
    assert (tmp_path / row["run_dir"] / "error.txt").is_file()
    s = summary([row], ("stopped",), ("faults[0].nodes",), ("seed",))
    assert (s["overall"]["runs"], s["overall"]["errors"], s["overall"]["pass_rate"]) == (1, 1, 0.0)


@pytest.mark.parametrize(("edit", "message"), [
    (('"faults[0].nodes" = [3, 7]', '"faults[0].nodes" = [3, 77]'), "faults[0].nodes = 77"),
    (('"faults[0].nodes" = [3, 7]', '"faults[2].nodes" = [3]'), "faults[2]: the scenario has 1 item(s)"),
    (('"faults[0].nodes" = [3, 7]', '"faults[0].probability" = "each"'), "expected a nodes field"),
    (("seed = { count = 1, start = 5 }", "seed = { count = 0 }"), "grid.\"seed\".count = 0"),
    (("exit_code = 3", "exit_code = \"3\""), "expect.exit_code"),
    (('collect = ["stopped"', 'collect = ["stoped"'), "metrics.collect = 'stoped'"),
    (('"hil.linger_s" = 0.1', '"hil.linger_s" = 0.2\n"faults[0]..x" = 1'), "expected a dotted path"),
])
def test_a_bad_campaign_is_one_line_naming_file_and_field(edit: tuple[str, str], message: str, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    campaign = tmp_path / "bad.toml"
    assert edit[0] in TINY
    campaign.write_text(TINY.replace(*edit), encoding="utf-8")
    assert main(["campaign", str(campaign), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(campaign) in err[0] and message in err[0], err
    assert not (tmp_path / "o").exists()  # nothing ran


def test_wilson_interval() -> None:
    lo, hi = wilson(0, 50)
    assert lo == 0.0 and hi == pytest.approx(0.0713, abs=1e-4)
    lo, hi = wilson(25, 50)
    assert (lo, hi) == pytest.approx((0.3664, 0.6336), abs=1e-4)


def test_a_bad_cluster_address_is_one_line(tiny: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("distributed")
    assert main(["campaign", str(tiny / "tiny.toml"), "--cluster", "nonsense", "--out", str(tiny / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cluster nonsense: missing port number" in err[0], err
