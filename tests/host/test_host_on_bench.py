"""The whole host program (HostApp) against the emulated arm (MuJoCo plant, 24 node firmwares, wire model,
mocap) in lock-step virtual time: start-up, a silent node under both policies, SIGTERM, a lost pose
stream, the balanced stop, a bus fault. Faults are injected on the bench side only (scenario faults).

Virtual time (``bench.cosim``) makes each of these a deterministic run of the deployed host: 150 Hz, a node
lost after 3 silent cycles. So the liveness rule is checked exactly -- the stop comes in the third cycle
that ends without the node's status, neither earlier nor later -- rather than within a window.
"""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.scenario import parse_scenario
from bench.system import SystemRun, run_system
from bench.traces import TraceFrame, read_trace
from dbc.names import EstopReason, NmtCommand
from host.config import HostConfig
from host.supervision import SupervisionConfig
from host.tasks import parse_task

RATE = 150.0
EPS = 2e-6  # ASC traces keep microseconds: host times compared with a trace's are equal within this
TASK = parse_task(
    {"trajectory": {"kind": "point_to_point", "hold_s": 2.0,
                    "waypoints": [{"at_s": 1.0, "position_m": [0.02, 0.0, 0.02]}]}},
    "bench-task",
)
HOLD_OTHERS = HostConfig(supervision=SupervisionConfig(policy="hold-others"))


def silent(nodes: list[int], start_s: float) -> dict[str, Any]:
    """Every frame these nodes send is lost from ``start_s`` (a broken transmit wire; they still hear)."""
    return {"type": "frame_loss", "start_s": start_s, "direction": "nodes_to_host", "nodes": nodes}


def run(tmp_path: Path, faults: list[dict[str, Any]] | None = None, cfg: HostConfig | None = None,
        duration_s: float = 3.0, progress: Any = None, linger_s: float = 0.6) -> tuple[SystemRun, list]:
    sc = parse_scenario({"scenario": {"name": "host on bench", "seed": 5}, "faults": faults or []}, "<test>")
    res = run_system("baseline", TASK, tmp_path / "run", scenario=sc, host_config=cfg, duration_s=duration_s,
                     progress=progress, linger_s=linger_s, clock="virtual", keep_transmissions=True)
    return res, read_trace(res.trace)


def sent(frames: list[TraceFrame], name: str) -> list[dict[str, Any]]:
    return [f.signals for f in frames if not f.rx and f.name == name]


def final_states(res: SystemRun) -> dict[str, str]:
    import json

    return json.loads(res.bench_report.read_text())["node_states"]


def detection_cycle(s: dict[str, Any], frames: list[TraceFrame], node: int) -> int:
    """The run-phase cycle in which the host had to find ``node`` lost: three cycles after the one that
    counted its last accepted status (deadlines at startup_s + k / RATE, host time)."""
    t_last = max(f.t for f in frames if f.rx and f.kind == "NODE_STATUS" and f.node == node and f.accepted
                 and f.t <= s["stop_at_s"] + EPS)
    counted_in = math.ceil(round((t_last - s["startup_s"]) * RATE, 3))
    return counted_in + 3


def targets_by_cycle(frames: list[TraceFrame]) -> tuple[np.ndarray, np.ndarray]:
    """(SYNC times, 24 targets kPa as of each SYNC) from the host trace (5 HOST_TARGETS then SYNC)."""
    from dbc.names import slot_muscle

    cur = np.full(24, np.nan)
    ts, rows = [], []
    for f in frames:
        if f.rx or f.signals is None:
            continue
        if f.kind == "HOST_TARGETS":
            for key, v in f.signals.items():
                i = slot_muscle(f.name, key) if key.startswith("target_") else None
                if i is not None:
                    cur[i] = float(v)
        elif f.name == "HOST_SYNC":
            ts.append(f.t)
            rows.append(cur.copy())
    return np.asarray(ts), np.asarray(rows)


def test_silent_node_go_safe(tmp_path: Path) -> None:
    res, frames = run(tmp_path, [silent([5], 1.2)])
    s = res.summary
    assert res.exit_code == 3, s["stop_cause"]
    assert "VALVE_05" in s["stop_cause"] and s["estop_reason"] == "COMM_LOSS"
    assert [n["node"] for n in s["nodes"] if n["lost"]] == [5]
    assert s["stop_cycle"] == detection_cycle(s, frames, 5)  # the third silent cycle, exactly
    assert s["stop_at_s"] == pytest.approx(s["startup_s"] + s["stop_cycle"] / RATE, abs=1e-9)
    assert [e["reason"] for e in sent(frames, "HOST_ESTOP")] == [EstopReason.COMM_LOSS]
    assert any(f["command"] == NmtCommand.ENTER_SAFE and f["node_id"] == 0 for f in sent(frames, "HOST_NMT"))
    assert set(final_states(res).values()) == {"SAFE"}  # node 5 only lost its transmit side
    assert sent(frames, "HOST_TARGETS_1")[-1]["target_a"] == pytest.approx(0.0)  # last targets: safe


def test_silent_node_hold_others(tmp_path: Path) -> None:
    res, _frames = run(tmp_path, [silent([5], 1.2)], cfg=HOLD_OTHERS, duration_s=2.0)
    s = res.summary
    assert res.exit_code == 0, s["stop_cause"]
    assert "finished" in s["stop_cause"] and s["estop_reason"] is None
    assert [n["node"] for n in s["nodes"] if n["lost"]] == [5]
    assert any("lost" in e and "VALVE_05" in e for e in s["events"])
    assert s["metrics"]["control_cycles"] == 2.0 * RATE  # kept controlling the other 23 to the end


def test_sigterm_stops_safely_and_flushes_logs(tmp_path: Path) -> None:
    import can

    from dbc.protocol import load_protocol

    def progress(done: float, _total: float) -> None:
        if round(done * RATE) == 30:
            os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)  # pytest plugins (hil_tests/conftest.py) may install one
    res, frames = run(tmp_path, progress=progress)
    s = res.summary
    assert res.exit_code == 0, s["stop_cause"]
    assert s["stop_cause"] == "SIGTERM received" and s["estop_reason"] is None
    assert sent(frames, "HOST_ESTOP") == []  # an orderly stop, not an e-stop
    assert s["metrics"]["control_cycles"] == 30  # the signal is handled before the next cycle's step
    assert set(final_states(res).values()) == {"SAFE"}
    assert signal.getsignal(signal.SIGTERM) is before  # the host restored the handler it found
    # logs: every control cycle in the state log, the trace readable and decodable with the DBC
    rows = res.state_log.read_text().splitlines()
    assert len(rows) - 1 == s["metrics"]["control_cycles"]
    trace = list(can.LogReader(str(res.trace)))
    assert len(trace) == s["can"]["frames_rx"] + s["can"]["frames_tx"]
    proto = load_protocol()
    names = {proto.db.get_message_by_frame_id(m.arbitration_id).name for m in trace}
    assert {"HOST_SYNC", "HOST_TARGETS_5", "NODE_STATUS_24", "NODE_HEARTBEAT_01", "HOST_NMT"} <= names
    assert res.rrd is not None and res.rrd.stat().st_size > 0
    m = s["metrics"]
    assert m["p_cmd_min_kpa"] >= 0.0 and m["p_cmd_max_kpa"] <= 400.0
    assert m["tip_error_max_mm"] < 20.0


def test_lost_pose_stream_is_a_safe_stop(tmp_path: Path) -> None:
    res, _frames = run(tmp_path, [{"type": "mocap_dropout", "start_s": 1.0}])
    s = res.summary
    assert res.exit_code == 3, s["stop_cause"]
    assert s["stop_cause"].startswith("pose stream lost") and s["estop_reason"] == "COMM_LOSS"
    # the newest sample is older than the 0.25 s timeout at the first cycle after it expired, no later
    age = float(s["stop_cause"].split("no sample for ")[1].split(" s")[0])
    assert 0.25 < age <= 0.25 + 1.0 / RATE + 1e-3
    assert set(final_states(res).values()) == {"SAFE"}


def test_startup_times_out_naming_the_missing_nodes(tmp_path: Path) -> None:
    from host.startup import StartupError

    cfg = HostConfig(supervision=SupervisionConfig(startup_timeout_s=1.0))
    with pytest.raises(StartupError, match="VALVE_03=never heard, VALVE_17=never heard"):
        run(tmp_path, [silent([3, 17], 0.0)], cfg=cfg)
    import json

    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["exit_code"] == 2
    assert s["startup_s"] == 0.0 and s["stop_at_s"] == pytest.approx(1.0, abs=2.0 / RATE)


def test_unreachable_task_fails_at_startup_with_exit_2(tmp_path: Path) -> None:
    import json

    from umarm_errors import ConfigError

    far = parse_task({"trajectory": {"kind": "hold", "duration_s": 2.0, "offset_m": [0.5, 0.0, 0.0]}},
                     "far.toml")
    sc = parse_scenario({"scenario": {"name": "none"}}, "<test>")
    with pytest.raises(ConfigError, match=r"far\.toml"):
        run_system("baseline", far, tmp_path / "run", scenario=sc, clock="virtual")
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["exit_code"] == 2 and s["metrics"]["control_cycles"] == 0
    assert not sent(read_trace(tmp_path / "run" / "can_trace.asc"), "HOST_ESTOP")


def test_unreachable_node_go_safe_keeps_its_pair_balanced(tmp_path: Path) -> None:
    """Node 05 off the bus both ways: it holds its last target until its own watchdog vents it (0.5 s),
    so the host holds its antagonist (node 06) at the last command for node_vent_s, ramps every other
    pair down at once and the held pair after, and sends the e-stop only then."""
    res, frames = run(tmp_path, [{"type": "node_dropout", "start_s": 1.2, "nodes": [5]}], linger_s=1.0)
    s = res.summary
    assert res.exit_code == 3 and s["estop_reason"] == "COMM_LOSS" and "VALVE_05" in s["stop_cause"]
    seq = s["stop_sequence"]
    assert seq["lost_nodes"] == [5] and seq["held_pairs"] == [2]
    assert s["stop_cycle"] == detection_cycle(s, frames, 5)
    ts, p = targets_by_cycle(frames)
    i0 = int(np.flatnonzero(ts >= s["stop_at_s"] - EPS)[0])  # the deciding cycle sends the first stop frames
    t0 = ts[i0]
    last_ctl = p[i0 - 1]
    assert (p >= 0.0).all() and (p <= 400.0).all()
    # the lost pair: both muscles at their last commands for the vent time, on every cycle of it ...
    held = np.flatnonzero((ts >= t0) & (ts < t0 + 0.5 - 1e-9))
    assert len(held) == round(0.5 * RATE)
    np.testing.assert_allclose(p[held][:, 4:6], np.broadcast_to(last_ctl[4:6], (len(held), 2)), atol=0.5)
    # ... while every other pair went down together, its pressure difference never growing
    others = np.r_[0:4, 6:24]
    assert (p[held[-1], others] <= 0.5).all()
    diff = np.abs(p[i0 - 1:, 0::2] - p[i0 - 1:, 1::2])
    assert (np.diff(diff, axis=0) <= 0.5 + 1e-9).all()  # 0.5 kPa: the DBC's resolution
    # then the held pair too; the e-stop (which vents every node that hears it) only after the ramp
    assert (p[-1] == 0.0).all()
    t_estop = min(f.t for f in frames if not f.rx and f.name == "HOST_ESTOP")
    assert t_estop - t0 == pytest.approx(0.5 + 0.3, abs=1.0 / RATE)
    assert set(final_states(res).values()) == {"SAFE"}


def test_most_nodes_silent_at_once_is_an_immediate_estop(tmp_path: Path) -> None:
    """14 of 24 nodes silent together (the bus, not a node): no balanced stop -- HOST_ESTOP, the frame
    that wins arbitration against a babbling node, goes out in the cycle that found them lost."""
    res, frames = run(tmp_path, [silent(list(range(1, 15)), 1.2)])
    s = res.summary
    assert res.exit_code == 3 and s["estop_reason"] == "COMM_LOSS", s["stop_cause"]
    assert s["stop_cause"].startswith("bus fault: 14 of 24")  # all 14 found silent in the same cycle
    assert s["stop_sequence"] is None and any("e-stop at once" in e for e in s["events"])
    t_estop = min(f.t for f in frames if not f.rx and f.name == "HOST_ESTOP")
    assert t_estop == pytest.approx(s["stop_at_s"], abs=EPS)  # in the deciding cycle itself
    assert s["stop_cycle"] == detection_cycle(s, frames, 1)
    assert set(final_states(res).values()) == {"SAFE"}


def test_unreachable_node_hold_others_isolates_its_pair(tmp_path: Path) -> None:
    """hold-others: the lost node's pair leaves the loop held at its last commands for node_vent_s, then
    both ramp to the safe pressure; the other 11 pairs stay under control."""
    res, frames = run(tmp_path, [{"type": "node_dropout", "start_s": 1.0, "nodes": [5]}], cfg=HOLD_OTHERS,
                      duration_s=2.5)
    s = res.summary
    assert res.exit_code == 0, s["stop_cause"]
    assert any("isolate   pair 2" in e for e in s["events"])
    ts, p = targets_by_cycle(frames)
    t_stop = s["stop_at_s"]
    end = int(np.flatnonzero(ts < t_stop - EPS)[-1])  # the last control cycle before the orderly stop
    assert (p[end, 4:6] == 0.0).all()  # vented by the end (vent 0.5 s + ramp 0.3 s after the loss)
    assert (p[:, 4:6] <= 400.0).all()
    k0 = int(np.flatnonzero(ts >= 1.0)[0])
    assert np.abs(p[k0:end, 4] - p[k0:end, 5]).max() <= np.abs(p[k0, 4] - p[k0, 5]) + 30.0
    assert p[end, np.r_[0:4, 6:24]].max() > 20.0  # the others are still pressurised and controlled
