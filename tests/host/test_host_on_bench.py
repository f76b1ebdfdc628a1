"""The whole host program (HostApp) against the 24 emulated valve nodes on a python-can virtual bus in
this process, with a quasi-static arm streaming mocap datagrams over loopback UDP: start-up, a silent
node under both policies, SIGTERM, a lost pose stream. Faults are injected on the bench side only."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import sys
import time

import can
import numpy as np
import pytest

from dbc.names import EstopReason, NmtCommand, NodeState
from dbc.protocol import load_protocol
from host.app import HostApp
from host.config import HostConfig
from host.logging.run_folder import RunFolder
from host.model.arm import load_arm
from host.pose_source import PoseSource
from host.supervision import SupervisionConfig
from host.tasks import parse_task
from tests.host.bench import Bench

ARM = load_arm("baseline")
PROTO = load_protocol()
_channel = itertools.count()
TASK = parse_task(
    {
        "trajectory": {
            "kind": "point_to_point",
            "hold_s": 2.0,
            "waypoints": [{"at_s": 1.0, "position_m": [0.02, 0.0, 0.02]}],
        }
    },
    "bench-task",
)


@pytest.fixture(autouse=True)
def _fast_thread_switching():
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # the bench thread and the host share the GIL
    yield
    sys.setswitchinterval(old)


RATE = 75.0  # 3 silent cycles = 40 ms: robust to the bench thread's GIL stalls on a loaded 2-core machine


class Run:
    def __init__(self, tmp_path, cfg: HostConfig | None = None, on_cycle=None, duration_s: float = 3.0,
                 silent: tuple[int, ...] = ()):
        cfg = cfg or HostConfig()
        ch = f"bench-{next(_channel)}"
        self.pose = PoseSource("udp://127.0.0.1:0")
        self.bench = Bench(ch, ARM, self.pose.port)
        for nn in silent:  # before the bench thread starts, so not even a boot-up heartbeat gets out
            self.bench.silence(nn)
        self.bus = can.Bus(interface="virtual", channel=ch)
        self.folder = RunFolder.create(str(tmp_path / "run"))
        self.app = HostApp(
            ARM,
            TASK,
            cfg,
            self.bus,
            PROTO,
            self.pose,
            RATE,
            self.folder,
            duration_s=duration_s,
            on_cycle=on_cycle,
        )

    def __enter__(self) -> Run:
        self.bench.start()
        return self

    def __exit__(self, *exc) -> None:
        self.bench.close()
        self.bus.shutdown()
        self.pose.close()
        assert self.bench.error is None, self.bench.error

    def summary(self) -> dict:
        return json.loads(self.folder.summary.read_text())

    def host_frames(self, name: str) -> list[dict]:
        """Decoded frames of one host message as the bench received them."""
        rx = PROTO.receiver(accept=[name])
        out = []
        for m in self.bench.frames_from_host:
            f = rx.receive(m)
            if f is not None:
                out.append(f.signals)
        return out


def test_silent_node_go_safe(tmp_path) -> None:
    def inject(app: HostApp) -> None:
        if app.run_cycles == 40:
            run.bench.silence(5)

    with Run(tmp_path, on_cycle=inject) as run:
        code = run.app.run()
    s = run.summary()
    assert code == 3, s["stop_cause"]
    assert "VALVE_05" in s["stop_cause"] and s["estop_reason"] == "COMM_LOSS"
    assert s["nodes"][4]["lost"] and not any(n["lost"] for n in s["nodes"] if n["node"] != 5)
    # reacted on the third silent cycle (its last status was read at the start of cycle 40; cycles 41,
    # 42 ran, 43 found it silent for the third time and stopped before stepping), plus bench latency
    assert 40 + 2 <= s["metrics"]["control_cycles"] <= 40 + 6
    estops = run.host_frames("HOST_ESTOP")
    assert [e["reason"] for e in estops] == [EstopReason.COMM_LOSS]
    assert any(
        f["command"] == NmtCommand.ENTER_SAFE and f["node_id"] == 0 for f in run.host_frames("HOST_NMT")
    )
    assert all(st == NodeState.SAFE for st in run.bench.bank.states)  # node 5 only lost its transmit side
    # the last targets the nodes saw are the safe pressures
    last = run.host_frames("HOST_TARGETS_1")[-1]
    assert last["target_a"] == pytest.approx(0.0)


def test_silent_node_hold_others(tmp_path) -> None:
    cfg = HostConfig(supervision=SupervisionConfig(policy="hold-others"))

    def inject(app: HostApp) -> None:
        if app.run_cycles == 40:
            run.bench.silence(5)

    with Run(tmp_path, cfg=cfg, on_cycle=inject, duration_s=1.5) as run:
        code = run.app.run()
    s = run.summary()
    assert code == 0, s["stop_cause"]
    assert "finished" in s["stop_cause"] and s["estop_reason"] is None
    assert s["nodes"][4]["lost"]
    assert any("lost" in e and "VALVE_05" in e for e in s["events"])
    assert s["metrics"]["control_cycles"] >= 100  # kept controlling the other 23


def test_sigterm_stops_safely_and_flushes_logs(tmp_path) -> None:
    def inject(app: HostApp) -> None:
        if app.run_cycles == 30:
            os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)  # pytest plugins (hil_tests/conftest.py) may install one
    with Run(tmp_path, on_cycle=inject) as run:
        code = run.app.run()
    s = run.summary()
    assert code == 0, s["stop_cause"]
    assert s["stop_cause"] == "SIGTERM received" and s["estop_reason"] is None
    assert run.host_frames("HOST_ESTOP") == []  # an orderly stop, not an e-stop
    assert all(st == NodeState.SAFE for st in run.bench.bank.states)
    assert signal.getsignal(signal.SIGTERM) is before  # the host restored the handler it found
    # logs: every control cycle in the state log, the trace readable and decodable with the DBC
    rows = run.folder.state_log.read_text().splitlines()
    assert len(rows) - 1 == s["metrics"]["control_cycles"] >= 30
    trace = list(can.LogReader(str(run.folder.root / "can_trace.asc")))
    assert len(trace) == s["can"]["frames_rx"] + s["can"]["frames_tx"]
    names = {PROTO.db.get_message_by_frame_id(m.arbitration_id).name for m in trace}
    assert {"HOST_SYNC", "HOST_TARGETS_5", "NODE_STATUS_24", "NODE_HEARTBEAT_01", "HOST_NMT"} <= names
    PROTO.db.decode_message(trace[-1].arbitration_id, trace[-1].data)
    assert run.folder.recording.stat().st_size > 0
    # while it ran, the arm was held near its task and no target left the limits
    m = s["metrics"]
    assert m["p_cmd_min_kpa"] >= 0.0 and m["p_cmd_max_kpa"] <= 400.0
    assert m["tip_error_max_mm"] < 20.0


def test_lost_pose_stream_is_a_safe_stop(tmp_path) -> None:
    def inject(app: HostApp) -> None:
        if app.run_cycles == 30:
            run.bench.pose_enabled = False

    with Run(tmp_path, on_cycle=inject) as run:
        code = run.app.run()
    s = run.summary()
    assert code == 3, s["stop_cause"]
    assert s["stop_cause"].startswith("pose stream lost") and s["estop_reason"] == "COMM_LOSS"
    n = s["metrics"]["control_cycles"]
    assert 30 + 5 <= n <= 30 + int(0.25 * RATE) + 6  # skipped cycles under load only make n smaller
    assert all(st == NodeState.SAFE for st in run.bench.bank.states)


def test_startup_times_out_naming_the_missing_nodes(tmp_path) -> None:
    from host.app import StartupError

    cfg = HostConfig(supervision=SupervisionConfig(startup_timeout_s=1.0))
    with Run(tmp_path, cfg=cfg, silent=(3, 17)) as run, pytest.raises(
        StartupError, match="VALVE_03=never heard, VALVE_17=never heard"
    ):
        run.app.run()
    assert run.summary()["exit_code"] == 2
    assert np.isfinite(run.summary()["startup_s"])


def test_unreachable_task_fails_at_startup_with_exit_2(tmp_path) -> None:
    from host.errors import ConfigError

    far = parse_task(
        {"trajectory": {"kind": "hold", "duration_s": 2.0, "offset_m": [0.5, 0.0, 0.0]}}, "far.toml"
    )
    with Run(tmp_path) as run:
        run.app.task = far
        with pytest.raises(ConfigError, match=r"far\.toml"):
            run.app.run()
    s = run.summary()
    assert s["exit_code"] == 2 and s["metrics"]["control_cycles"] == 0
    assert run.host_frames("HOST_ESTOP") == []


def _targets_by_cycle(run: Run) -> tuple[list[float], np.ndarray, list[int], float | None]:
    """(time, 24 targets kPa, SYNC cycle) per host cycle as the bench received them, and the first
    HOST_ESTOP time; a cycle = 5 HOST_TARGETS frames then HOST_SYNC."""
    rx = PROTO.receiver()
    cur = np.full(24, np.nan)
    ts, rows, cycles, t_estop = [], [], [], None
    for m in run.bench.frames_from_host:
        f = rx.receive(m)
        if f is None:
            continue
        if f.name.startswith("HOST_TARGETS_"):
            k = int(f.name[-1]) - 1
            for j, slot in enumerate("abcde"):
                if 5 * k + j < 24:
                    cur[5 * k + j] = f.signals[f"target_{slot}"]
        elif f.name == "HOST_SYNC":
            ts.append(m.timestamp)
            rows.append(cur.copy())
            cycles.append(int(f.signals["cycle"]))
        elif f.name == "HOST_ESTOP" and t_estop is None:
            t_estop = m.timestamp
    return ts, np.asarray(rows), cycles, t_estop


def test_unreachable_node_go_safe_keeps_its_pair_balanced(tmp_path) -> None:
    """Node 05 off the bus both ways: it holds its last target until its own watchdog vents it (0.5 s),
    so the host holds its antagonist (node 06) at the last command for node_vent_s, ramps every other
    pair down at once and the held pair after, and sends the e-stop only then."""

    def inject(app: HostApp) -> None:
        if app.run_cycles == 40:
            run.bench.isolate(5)

    with Run(tmp_path, on_cycle=inject) as run:
        code = run.app.run()
    s = run.summary()
    assert code == 3 and s["estop_reason"] == "COMM_LOSS" and "VALVE_05" in s["stop_cause"]
    seq = s["stop_sequence"]
    assert seq["lost_nodes"] == [5] and seq["held_pairs"] == [2]
    ts, p, cycles, t_estop = _targets_by_cycle(run)
    i0 = cycles.index(seq["first_cycle"])  # the first stop cycle, sent in the cycle that decided it
    t0 = ts[i0]
    last_ctl = p[i0 - 1]
    assert (p >= 0.0).all() and (p <= 400.0).all()
    # the lost pair: both muscles at their last commands for the vent time (0.5 s less one cycle) ...
    held = [i for i in range(i0, len(ts)) if ts[i] - t0 < 0.5 - 1.5 / RATE]
    assert len(held) >= 0.5 * RATE - 3
    np.testing.assert_allclose(p[held][:, 4:6], np.broadcast_to(last_ctl[4:6], (len(held), 2)), atol=0.5)
    # ... while every other pair went down together, its pressure difference never growing
    others = np.r_[0:4, 6:24]
    assert (p[held[-1], others] <= 0.5).all()
    diff = np.abs(p[i0 - 1:, 0::2] - p[i0 - 1:, 1::2])
    assert (np.diff(diff, axis=0) <= 0.5 + 1e-9).all()  # 0.5 kPa: the DBC's resolution
    # then the held pair too; the e-stop (which vents every node that hears it) only after the ramp
    assert (p[-1] == 0.0).all()
    assert t_estop is not None and t_estop - t0 >= 0.5 + 0.3 - 1.5 / RATE
    assert all(st == NodeState.SAFE for st in run.bench.bank.states)


def test_most_nodes_silent_at_once_is_an_immediate_estop(tmp_path) -> None:
    """14 of 24 nodes silent together (the bus, not a node): no balanced stop -- HOST_ESTOP, the frame
    that wins arbitration against a babbling node, goes out in the cycle that found them lost."""

    silenced_at: list[float] = []

    def inject(app: HostApp) -> None:
        if app.run_cycles == 40:
            silenced_at.append(time.time())  # the virtual bus stamps frames with time.time()
            for nn in range(1, 15):
                run.bench.silence(nn)

    with Run(tmp_path, on_cycle=inject) as run:
        code = run.app.run()
    s = run.summary()
    assert code == 3 and s["estop_reason"] == "COMM_LOSS", s["stop_cause"]
    ts, _p, cycles, t_estop = _targets_by_cycle(run)
    if s["stop_sequence"] is None:  # all 14 found silent in the same cycle
        # 14 silenced; more if the bench thread was starved of the GIL meanwhile (a loaded machine)
        m = re.match(r"bus fault: (\d+) of 24", s["stop_cause"])
        assert m and int(m.group(1)) >= 14, s["stop_cause"]
        assert any("e-stop at once" in e for e in s["events"])
    else:  # the first few found lost a cycle before the rest: the balanced stop ends as soon as they are
        assert s["stop_sequence"]["aborted_after_s"] < 0.1
    assert t_estop is not None and t_estop - ts[cycles.index(cycles[-1])] < 0.1
    # 3 silent cycles at 75 Hz = 40 ms; a 0.8 s balanced stop would show here
    assert t_estop - silenced_at[0] < 0.3
    assert all(st == NodeState.SAFE for st in run.bench.bank.states)


def test_unreachable_node_hold_others_isolates_its_pair(tmp_path) -> None:
    """hold-others: the lost node's pair leaves the loop held at its last commands for node_vent_s, then
    both ramp to the safe pressure; the other 11 pairs stay under control."""
    cfg = HostConfig(supervision=SupervisionConfig(policy="hold-others"))

    def inject(app: HostApp) -> None:
        if app.run_cycles == 40:
            run.bench.isolate(5)

    with Run(tmp_path, cfg=cfg, on_cycle=inject, duration_s=2.0) as run:
        code = run.app.run()
    s = run.summary()
    assert code == 0, s["stop_cause"]
    assert any("isolate   pair 2" in e for e in s["events"])
    _ts, p, cycles, _ = _targets_by_cycle(run)
    # the orderly stop's frames all carry the next cycle number: the row before them is the last control
    end = cycles.index(cycles[-1]) - 1
    assert (p[end, 4:6] == 0.0).all()  # vented by the end (isolated ~0.6 s, vent 0.5 s + ramp 0.3 s)
    assert (p[:, 4:6] <= 400.0).all()
    assert np.abs(p[40:end, 4] - p[40:end, 5]).max() <= np.abs(p[40, 4] - p[40, 5]) + 30.0
    assert p[end, np.r_[0:4, 6:24]].max() > 20.0  # the others are still pressurised and controlled
