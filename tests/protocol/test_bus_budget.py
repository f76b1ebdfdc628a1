"""Bus budget: frame lengths, the Davis et al. 2007 analysis, and the bus-report command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dbc.frame_length import frame_bits
from tools.bus_budget import Frame, analyse, highest_feasible_rate
from tools.cli import main


def test_worst_case_frame_bits() -> None:
    assert frame_bits(8) == 135  # DESIGN.md
    assert frame_bits(4) == 95 and frame_bits(3) == 85 and frame_bits(2) == 75
    assert frame_bits(0) == 55
    assert frame_bits(8, extended=True) == 160
    with pytest.raises(ValueError, match=r"0\.\.8"):
        frame_bits(9)


def test_davis_2007_refuted_example() -> None:
    """Section 3.3 of the paper: C = 1 ms each, T = 2.5/3.5/3.5 ms. The original analysis gives message C
    3.0 ms from its first instance; the second instance in the busy period is the worst at 3.5 ms."""
    frames = [Frame("A", 1, 8, 2.5e-3), Frame("B", 2, 8, 3.5e-3), Frame("C", 3, 8, 3.5e-3)]
    res = analyse(frames, bitrate=135_000)  # 135 bits = 1 ms
    assert [r.wcrt_s * 1e3 for r in res.results] == pytest.approx([2.0, 3.0, 3.5], abs=1e-9)
    assert res.deadlines_met


def test_blocking_by_a_lower_priority_frame() -> None:
    alone = analyse([Frame("hi", 1, 0, 1e-2)], 1e6).results[0].wcrt_s
    blocked = analyse([Frame("hi", 1, 0, 1e-2), Frame("lo", 2, 8, 1e-2)], 1e6).results[0].wcrt_s
    assert alone == pytest.approx(55e-6) and blocked == pytest.approx((55 + 135) * 1e-6)


def test_overload_is_infinite_not_a_hang() -> None:
    res = analyse([Frame("a", 1, 8, 100e-6), Frame("b", 2, 8, 100e-6)], 1e6)
    assert res.results[1].wcrt_s == float("inf") and not res.deadlines_met


def test_highest_feasible_rate_is_a_boundary() -> None:
    def frames(rate: float) -> list[Frame]:
        return [Frame(f"m{i}", i, 8, 1 / rate) for i in range(10)]  # 1350 bits per cycle

    best = highest_feasible_rate(frames, 1e6)
    assert 600 < best < 1e6 / 1350
    assert analyse(frames(best), 1e6).deadlines_met
    assert not analyse(frames(best + 1.0), 1e6).deadlines_met


def _report(capsys, *args: str) -> tuple[int, dict]:
    rc = main(["bus-report", "--json", *args])
    return rc, json.loads(capsys.readouterr().out)


def test_bus_report_at_150_hz_and_1_mbit(capsys) -> None:
    rc, rep = _report(capsys, "--rate-hz", "150", "--bitrate", "1000000")
    assert rc == 0
    assert list(rep) == ["bitrate", "rate_hz", "total_load", "deadlines_met", "messages"]
    assert rep["total_load"] <= 0.5 and rep["deadlines_met"] is True
    assert len(rep["messages"]) == 105
    for m in rep["messages"]:
        assert list(m) == ["name", "frame_id", "dlc", "period_ms", "frame_bits", "load", "wcrt_ms"]
        assert m["wcrt_ms"] <= m["period_ms"]
    by_name = {m["name"]: m for m in rep["messages"]}
    assert by_name["NODE_STATUS_01"]["frame_bits"] == 95
    assert by_name["HOST_SYNC"]["period_ms"] == pytest.approx(1000 / 150)
    assert by_name["HOST_ESTOP"]["period_ms"] == 20.0  # sporadic: minimum inter-arrival time
    assert by_name["NODE_IDENTITY_24"]["period_ms"] == by_name["HOST_IDENTIFY"]["period_ms"] == 2000.0
    # The per-cycle part is the CONVENTIONS.md figure: 24x95 + 5x135 + 135 = 3090 bits -> 46.35 %.
    cyc = sum(m["load"] for m in rep["messages"] if m["period_ms"] == pytest.approx(1000 / 150))
    assert cyc == pytest.approx(3090 * 150 / 1e6)
    assert rep["total_load"] == pytest.approx(sum(m["load"] for m in rep["messages"]))


def test_bus_report_high_rate_misses_deadlines(capsys) -> None:
    rc, rep = _report(capsys, "--rate-hz", "400")
    assert rc == 1 and rep["deadlines_met"] is False
    assert any(m["wcrt_ms"] is None or m["wcrt_ms"] > m["period_ms"] for m in rep["messages"])


def test_bus_report_table_shows_the_highest_rate(capsys) -> None:
    assert main(["bus-report"]) == 0
    out = capsys.readouterr().out
    assert "NODE_STATUS_24" in out and "deadlines met: yes" in out
    line = next(x for x in out.splitlines() if x.startswith("highest control rate"))
    best = float(line.split(":")[1].split()[0])
    assert 150 < best < 1e6 / 3090
    rc, _ = _report(capsys, "--rate-hz", str(best))
    assert rc == 0
    rc, _ = _report(capsys, "--rate-hz", str(best + 1))
    assert rc == 1


def test_bus_report_rejects_bad_arguments(capsys, tmp_path: Path, dbc_text: str) -> None:
    assert main(["bus-report", "--rate-hz", "0"]) == 2
    assert "argument --rate-hz: expected a number > 0, got '0'" in capsys.readouterr().err
    edited = tmp_path / "no_gap.dbc"
    edited.write_text(dbc_text.replace('BA_ "GenMsgDelayTime" BO_ 0 20;', ""), encoding="ascii")
    assert main(["bus-report", "--dbc", str(edited)]) == 2
    err = capsys.readouterr().err
    assert "no_gap.dbc" in err and "HOST_ESTOP" in err and "GenMsgDelayTime" in err


def test_a_five_byte_status_breaks_the_budget(capsys, tmp_path: Path, dbc_text: str) -> None:
    """Why CONVENTIONS.md fixes a 4-byte status: one more byte on 24 frames per cycle exceeds 50 %."""
    wider = dbc_text
    for nn in range(1, 25):
        wider = wider.replace(f"NODE_STATUS_{nn:02d}: 4 ", f"NODE_STATUS_{nn:02d}: 5 ")
    path = tmp_path / "status5.dbc"
    path.write_text(wider, encoding="ascii")
    _rc, rep = _report(capsys, "--dbc", str(path))
    assert rep["total_load"] > 0.5
    assert {m["frame_bits"] for m in rep["messages"] if m["name"].startswith("NODE_STATUS")} == {105}
