"""The soak (benchmarks/soak.py) for a few simulated seconds: the same code as the hour, its invariants."""

from __future__ import annotations

import io
import json

from benchmarks.soak import finished, main, memory_figures, missed_goals, run


def test_a_short_soak_keeps_every_frame_and_every_limit(tmp_path) -> None:
    fig = run(0.05, 0.01, 0.5, 1, tmp_path / "soak", log=io.StringIO())
    assert fig["exit_code"] == 0 and fig["frames_unaccounted"] == 0 and finished(fig)
    # 3 simulated seconds give one memory sample: --check says so rather than report a slope of nothing.
    assert missed_goals(fig) == ["1 memory sample(s): a slope needs at least 2 simulated minutes"]
    assert fig["true_limit_violations"] == 0 and fig["deadline_misses"] == 0
    assert fig["frames_lost_by_fault"] > 0  # the 1 % loss acted
    assert fig["samples"] >= 1 and fig["rss_peak_mb"] >= fig["rss_start_mb"] > 0
    assert fig["rss_after_run_mb"] > 0
    assert json.loads((tmp_path / "soak" / "soak.json").read_text())["cycles"] == fig["cycles"]
    # The recording goes out as columns, ROWS_PER_CHUNK samples per chunk (host/runlog/recording.py): one
    # log call per entity and sample grew the host's memory for as long as the recording was open (7.8 MB
    # per simulated minute in the soak). 90-odd samples per entity are one chunk each (a log call per
    # sample made 26..90 here), every sample still there.
    import rerun as rr

    chunks: dict[str, int] = {}
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(fig["run_dir"] + "/run.rrd").stream():
        name = str(chunk.entity_path)
        chunks[name] = chunks.get(name, 0) + 1
        rows[name] = rows.get(name, 0) + chunk.num_rows
    per_cycle = ["/arm/reference", "/arm/tip_target", "/pressure/measured_kpa", "/timing/lateness_us",
                 "/energy/system_j"]
    assert {rows[e] for e in per_cycle} == {rows["/arm/reference"]}
    assert fig["cycles"] // 5 - 2 <= rows["/arm/reference"] <= fig["cycles"] // 5 + 2
    assert max(chunks[e] for e in per_cycle) == 1, chunks


def test_memory_figures_fit_the_slope_after_the_first_minute() -> None:
    f = memory_figures([(0.0, 100.0), (60.0, 200.0), (120.0, 202.0), (180.0, 204.0)])
    assert f["rss_start_mb"] == 200.0 and f["rss_end_mb"] == 204.0 and f["rss_peak_mb"] == 204.0
    assert f["rss_slope_mb_per_min"] == 2.0 and f["rss_growth"] == 0.02


def test_bad_minutes_is_a_one_line_error(capsys) -> None:
    assert main(["--minutes", "0"]) == 2
    assert "--minutes 0: expected a positive number" in capsys.readouterr().err


def test_the_goals_name_what_was_missed() -> None:
    ok = {"exit_code": 0, "stop_cause": "task 'figure8-paper' finished after 300 s", "frames_unaccounted": 0,
          "true_limit_violations": 0, "deadline_misses": 0,
          **memory_figures([(0.0, 300.0), (60.0, 310.0), (300.0, 320.0)])}
    assert missed_goals(ok) == []
    # The hour that was stopped by SIGTERM after 48 simulated seconds exited 0: not a finished soak.
    stopped = {**ok, "stop_cause": "SIGTERM received"}
    assert not finished(stopped)
    assert missed_goals(stopped) == ["the task did not finish: exit 0, stop cause 'SIGTERM received'"]
    grew = {**ok, "frames_unaccounted": 3, **memory_figures([(60.0, 300.0), (300.0, 330.0)])}
    assert missed_goals(grew) == [
        "frames_unaccounted = 3, expected 0",
        "RSS grew +10.0% from 300.0 to 330.0 MB after the first minute, expected within 5%"]
