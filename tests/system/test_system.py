"""``bench.system.run_system``: the unchanged host against the bench, on its fault paths, in both clocks.

A bench-side fault (node 7 drops out) must be found by the host's own supervision and end in its safe
stop; a task the arm cannot reach must fail at start-up with the host's summary and the bench's report
both written -- in virtual time (lock-step, one process) and in real time (the bench in a child process
on a ``unix:`` bus), which must also leave no child process and no socket directory behind. Virtual time
runs the deployed supervision (3 cycles); the real-time runs use the demo's real-time tolerance (15
cycles) so a process stalled on a shared machine is not mistaken for the fault under test.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import replace
from datetime import datetime
from pathlib import Path

import can
import pytest

from bench.scenario import parse_scenario
from bench.system import realtime_problem, run_system
from dbc.protocol import load_protocol
from host.config import HostConfig
from host.safe_stop import SAFE_ANSWER_S
from host.tasks import parse_task
from tools.cmd_demo import REALTIME_LOST_AFTER_CYCLES
from umarm_errors import ConfigError, UmarmError

BASE = HostConfig()
REALTIME_CFG = replace(BASE, supervision=replace(BASE.supervision,
                                                 lost_after_cycles=REALTIME_LOST_AFTER_CYCLES))


def skip_unless_real_time_held(summary: dict) -> None:
    """A real-time run on a loaded machine may not hold 150 Hz (a lagging bench process then 'loses' a
    healthy node); its behaviour is then the machine's, and the test says so instead of judging it."""
    why = realtime_problem(summary["timing"], summary["system"]["bench_pacing"], summary["rate_hz"],
                           summary["supervision"]["lost_after_cycles"])
    if why:
        pytest.skip(why)


def cfg_for(clock: str) -> HostConfig:
    return BASE if clock == "virtual" else REALTIME_CFG
HOLD = parse_task({"trajectory": {"kind": "hold", "duration_s": 3.0}}, "hold.toml")


def _children() -> set[int]:
    """Live child processes of this process (every thread's list, as /proc keeps them)."""
    kids: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        with open(task / "children") as fh:
            kids.update(int(p) for p in fh.read().split())
    return kids


@pytest.fixture(params=["virtual", "realtime"])
def clock(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """Run the test in both clocks; afterwards no new child process and no socket directory remain."""
    tmp = Path(tempfile.mkdtemp(prefix="umt-", dir="/tmp"))  # short: the bus's socket paths live here
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))  # where run_system makes its unix: bus directory
    before = _children()
    try:
        yield request.param
        assert _children() <= before
        assert list(tmp.iterdir()) == []
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def test_a_node_dropping_out_on_the_bench_ends_in_the_hosts_safe_stop(tmp_path: Path, clock: str) -> None:
    sc = parse_scenario({"scenario": {"name": "node 7 drops out"},
                         "faults": [{"type": "node_dropout", "start_s": 1.0, "nodes": [7]}]}, "<test>")
    try:
        run = run_system("baseline", HOLD, tmp_path / "run", scenario=sc, host_config=cfg_for(clock),
                         linger_s=0.7, clock=clock)
    except UmarmError:  # real time on a loaded machine: node 7 dropped out before the lagging start-up
        if clock == "virtual":
            raise
        s = json.loads((tmp_path / "run" / "summary.json").read_text())
        bench = json.loads((tmp_path / "run" / "bench_report.json").read_text())
        skip_unless_real_time_held({**s, "system": {"bench_pacing": bench["pacing"]}})
        raise
    s = run.summary
    assert s["system"]["clock"] == clock
    if clock == "realtime":
        skip_unless_real_time_held(s)
        healthy_lost = [r["node"] for r in s["nodes"] if r["lost"] and r["node"] != 7]
        if healthy_lost and "VALVE_07" not in (s["stop_cause"] or ""):
            # the direct evidence of a machine that did not hold real time though neither clock's figure
            # crossed its budget (seen under a busy loop: nodes 17..24, the lowest-priority statuses)
            pytest.skip(f"real time not held: healthy nodes {healthy_lost} were lost before node 7's "
                        f"dropout ({s['stop_cause']}; host lateness max "
                        f"{s['timing']['lateness_us_max'] / 1e3:.1f} ms, bench lag "
                        f"{s['system']['bench_pacing'].get('max_lag_ms', 0.0):.1f} ms)")
    assert run.exit_code == 3, s["stop_cause"]
    assert "VALVE_07" in s["stop_cause"] and s["estop_reason"] == "COMM_LOSS"
    # about 1 s of control at 150 Hz before the fault (bench time starts at the host's first frame,
    # start-up takes part of it), never the whole 3 s task
    assert 50 < s["metrics"]["control_cycles"] < 300
    bench = json.loads(run.bench_report.read_text())
    assert bench["scenario"] == "node 7 drops out"
    assert {"t_s": pytest.approx(1.0), "fault": "faults[0] node_dropout", "event": "start"} in \
        bench["faults"]["events"]
    assert bench["frames"]["discarded_silent_nodes"]  # node 7's frames after 1.0 s, counted
    assert bench["node_states"]["07"] == "SAFE"  # by its own watchdog: it never heard the ENTER_SAFE
    assert s["system"]["bus_load"] == bench["wire"]["load"]


def test_startup_failure_still_writes_the_summary_and_the_bench_report(tmp_path: Path, clock: str) -> None:
    far = parse_task({"trajectory": {"kind": "hold", "duration_s": 2.0, "offset_m": [0.5, 0.0, 0.0]}},
                     "far.toml")
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=r"far\.toml"):
        run_system("baseline", far, out, host_config=cfg_for(clock), clock=clock)
    s = json.loads((out / "summary.json").read_text())
    assert s["exit_code"] == 2 and s["metrics"]["control_cycles"] == 0
    bench = json.loads((out / "bench_report.json").read_text())
    if clock == "realtime":  # a bench behind the wall clock may not have seen ENTER_SAFE when it stopped
        why = realtime_problem(s["timing"], bench["pacing"], s["rate_hz"],
                               s["supervision"]["lost_after_cycles"])
        lag_ms = bench["pacing"]["max_lag_ms"]
        if not why and lag_ms > SAFE_ANSWER_S * 1e3:  # it is stopped when the host returns, which is
            # SAFE_ANSWER_S after ENTER_SAFE: a bench further behind had not stepped to that frame yet
            why = (f"real time not held: the bench lagged {lag_ms:.1f} ms behind the wall clock, more than "
                   f"the host's {SAFE_ANSWER_S * 1e3:g} ms wait for the nodes' answer to ENTER_SAFE")
        if why:
            pytest.skip(why)
    assert bench["frames"]["from_host"] > 0  # the host did talk to the nodes during start-up
    assert set(bench["node_states"].values()) == {"SAFE"}  # and safed them before reporting


def test_bad_inputs_fail_before_anything_runs(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml"):
        run_system(tmp_path / "nope.toml", HOLD, tmp_path / "a")
    with pytest.raises(ConfigError, match=r"nope-task\.toml"):
        run_system("baseline", tmp_path / "nope-task.toml", tmp_path / "b")
    with pytest.raises(UmarmError, match="control rate 0 Hz"):
        run_system("baseline", HOLD, tmp_path / "c", rate_hz=0.0)
    with pytest.raises(UmarmError, match="clock 'wall': expected one of virtual, realtime"):
        run_system("baseline", HOLD, tmp_path / "d", clock="wall")
    assert not any((tmp_path / n).exists() for n in "abcd")


def test_both_traces_read_in_order_on_one_clock(tmp_path: Path, clock: str) -> None:
    """The host's and the bench's CAN traces replay in order (``can.LogReader``, as ``can.player`` reads
    them), each on one clock: timestamps never go backwards, start at the measurement start (the header
    names today, not 1970), and the host's SYNCs lie on its cycle grid. Real time: the host's trace was
    written over a ``unix:`` bus and the bench's by the child process, on two machines' worth of clocks
    had either used a sender's stamp."""
    hold = parse_task({"trajectory": {"kind": "hold", "duration_s": 1.5}}, "hold.toml")
    run = run_system("baseline", hold, tmp_path / "run", host_config=cfg_for(clock), clock=clock,
                     keep_transmissions=clock == "virtual", linger_s=0.2)
    proto = load_protocol()
    sync_id = proto.message("HOST_SYNC").frame_id
    year = str(datetime.now().year)
    spans = {}
    for name, path in (("host", run.trace), ("bench", run.run_dir / "bench_trace.asc")):
        header = path.read_text(encoding="ascii", errors="replace").splitlines()[:3]
        assert any(line.startswith("date ") and year in line for line in header), (name, header)
        frames = list(can.LogReader(str(path)))
        assert len(frames) > 1000, name  # 1.5 s of 150 Hz cycles at 54 frames each, and start-up
        ts = [m.timestamp for m in frames]
        back = [(i, ts[i - 1], ts[i]) for i in range(1, len(ts)) if ts[i] < ts[i - 1]]
        assert not back, f"{name}: {len(back)} steps back in time, first {back[0]}"
        for m in frames:  # every frame is the DBC's
            if not m.is_error_frame:
                proto.db.get_message_by_frame_id(m.arbitration_id).decode(m.data)
        # from the first frame the host sent (the bench's boot-up heartbeats may precede it) to the end
        first_host = next(m.timestamp for m in frames if m.is_rx == (name == "bench"))
        spans[name] = ts[-1] - first_host
        # the control loop's SYNCs: after the start-up's own (counted on no grid) and before the stop
        rate = run.summary["rate_hz"]
        # (the stop sends its safe targets at once, numbered with the next cycle: not on the grid)
        t0 = ts[0] + run.summary["startup_s"] + 0.5 / rate
        t1 = ts[0] + run.summary["stop_at_s"] - 0.5 / rate
        syncs = [m for m in frames if m.arbitration_id == sync_id and t0 <= m.timestamp <= t1]
        cycles = [int(proto.db.decode_message(sync_id, m.data)["cycle"]) for m in syncs]
        if clock == "virtual":
            assert len(syncs) >= 200  # 1.5 s at 150 Hz
        if name == "host" and len(syncs) >= 2:  # a real-time run on a loaded machine may stop early
            # one clock: the time between two SYNCs is their cycle difference on the 150 Hz grid, give or
            # take how late the host woke plus the cycle's work before the SYNC went out -- the trace
            # stamps every frame after its send, and SYNC is the cycle's last (read-to-send, compute_us;
            # 0 in virtual time). A fresh clone's loaded .ci/run saw 6.6 ms off the grid with the wake
            # 3.4 ms late and a 6.2 ms read-to-send.
            timing = run.summary["timing"]
            late_s = (timing["lateness_us_max"] + timing["compute_us_max"]) / 1e6
            grid_s = (cycles[-1] - cycles[0]) / rate
            assert abs((syncs[-1].timestamp - syncs[0].timestamp) - grid_s) <= late_s + 2e-3
    # both traces cover the same run, not two clocks' worth of time apart: the host's from its first
    # frame to the end of its stop sequence, the bench's the same plus its linger (and, in real time,
    # however far it lagged)
    stop = run.summary["stop_at_s"]
    assert stop < spans["host"] < stop + 2.0
    assert abs(spans["bench"] - spans["host"]) < 1.0
