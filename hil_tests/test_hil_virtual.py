"""The HIL regression suite at the deployed timing: every scenario of ``bench/scenarios/hil/`` as a test
case (its faults, its ``[hil]`` task and its ``[expect]``ations), the real host program against the
emulated arm in lock-step virtual time (``bench.cosim``): 150 Hz, a node lost after 3 silent cycles,
exactly as on the arm, whatever else the machine does.

Every case: its expectations hold (what ``umarm hil`` checks: exit code, stop cause, detection cycles,
no pressure beyond a limit, no frame unaccounted for), the host received exactly what the wire
delivered, and the run is deterministic. Then what each fault family asks, with exact figures where the
system is deterministic (docs/hil.md has the table and the measured values).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from bench.traces import counter_gaps, first_sent
from dbc.frame_length import frame_bits
from dbc.names import EmcyErrorCode, NodeState
from hil_tests.lockstep import (
    EPS,
    LOST_AFTER,
    RATE_HZ,
    SCENARIOS,
    Case,
    CaseRunner,
    check_verdict,
    control_phase_load,
    delay_ms,
    frames_match_the_wire,
    loss_cycle,
    node_states_at_end,
    run_cycle_deadline,
)
from host.model.arm import load_arm
from host.supervision import SupervisionConfig

CASES = sorted(p.stem for p in SCENARIOS.glob("*.toml"))
EMCY_02 = 0x082


@pytest.fixture(scope="session")
def cases(tmp_path_factory: pytest.TempPathFactory) -> Iterator[CaseRunner]:
    yield CaseRunner(tmp_path_factory.mktemp("hil-virtual"))


def count(case: Case, prefix: str) -> int:
    return sum(n for acts in case.figures["faults"].values() for k, n in acts.items() if k.startswith(prefix))


# -- every case ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", CASES)
def test_expectations_hold_at_the_deployed_timing(cases: CaseRunner, name: str) -> None:
    case = cases(name)
    f = case.figures
    assert f["rate_hz"] == RATE_HZ and f["supervision_lost_after_cycles"] == LOST_AFTER
    assert f["clock"] == "virtual"
    assert not case.result.failed, case.describe()
    print(f"{name}: {frames_match_the_wire(case)}")


@pytest.mark.parametrize("name", ["node_dropout", "random_loss"])  # nominal_hold: no seeded fault, 20 s
def test_the_same_case_twice_gives_the_same_bytes(cases: CaseRunner, name: str) -> None:
    a, b = cases(name), cases(name, again=True)
    assert a.figures["trace_sha256"] == b.figures["trace_sha256"]
    sa = Path(a.figures["run_dir"]) / "state.csv"
    sb = Path(b.figures["run_dir"]) / "state.csv"
    assert sa.read_bytes() == sb.read_bytes()
    # and a different seed is a different run (the seed reaches the noise, drift and faults)
    c = cases(name, seed=999)
    assert c.figures["trace_sha256"] != a.figures["trace_sha256"]


def test_the_long_cases_are_valid_test_cases() -> None:
    """``bench/scenarios/hil_long/``: cases too long for every CI run (random_loss_30s: 31 s simulated,
    about a minute of wall time here), run with ``umarm hil``; the suite keeps them loadable."""
    from bench.hil_case import parse_case
    from bench.scenario import load_scenario

    long_cases = sorted((SCENARIOS.parent / "hil_long").glob("*.toml"))
    assert "random_loss_30s" in [p.stem for p in long_cases]
    for path in long_cases:
        case = parse_case(load_scenario(path), str(path))
        assert case.expect  # a case states what must hold


# -- nominal ---------------------------------------------------------------------------------------------
def test_nominal_bus_load_is_the_budgets(cases: CaseRunner) -> None:
    """SYNC + 5 targets + 24 status per cycle plus the 10 Hz heartbeats, worst-case stuffing, at 150 Hz."""
    case = cases("nominal_hold")
    want = (
        (frame_bits(8) + 5 * frame_bits(8) + 24 * frame_bits(4)) * RATE_HZ + 24 * frame_bits(3) * 10.0
    ) / 1e6
    load = control_phase_load(case)
    print(f"bus load over the control phase {load:.4f}, budget {want:.4f}")
    assert abs(load - want) < 0.01 * want  # heartbeats and statuses do not all fall in one window
    assert case.summary["metrics"]["control_cycles"] == 4.0 * RATE_HZ


def test_nominal_step_moves_and_settles(cases: CaseRunner) -> None:
    st = case_state(cases("nominal_step"))
    t = st["t_s"]
    x = np.stack([st["x_x"], st["x_y"], st["x_z"]], 1)
    moved = float(np.linalg.norm(x[-1] - x[0]) * 1e3)
    final = float(np.max(st["tip_err_mm"][t >= t[-1] - 0.5]))
    print(f"step: moved {moved:.1f} mm of 28.3 mm, error over the last 0.5 s <= {final:.1f} mm")
    assert moved > 0.6 * 28.3 and final < 15.0


def test_nominal_compliance_switch_raises_the_pressures(cases: CaseRunner) -> None:
    st = case_state(cases("nominal_compliance_switch"))
    t = st["t_s"]
    p_cmd = np.stack([st[f"p_cmd{i:02d}_kpa"] for i in range(24)], 1)
    before, after = p_cmd[(t > 1.5) & (t < 2.5)].mean(), p_cmd[t > 4.0].mean()
    print(f"compliance switch: {before:.1f} -> {after:.1f} kPa mean command")
    assert after > before + 5.0  # stiffness is linear in pressure (K_q = G p)
    assert {"all-soft", "all-stiff"} <= set(st["profile"])


def case_state(case: Case) -> dict:
    from host.runlog.state_log import read_state_log

    rows = read_state_log(Path(case.figures["run_dir"]) / "state.csv")
    return {
        k: (
            np.asarray([r[k] for r in rows])
            if k == "profile"
            else np.asarray([float(r[k]) if r[k] != "" else np.nan for r in rows])
        )
        for k in rows[0]
    }


# -- node loss -------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, node", [("node_dropout", 7), ("node_reboot", 14), ("bus_off", 21), ("corrupt_persistent", 12)]
)
def test_node_loss_is_found_by_the_rule_in_its_cycle(cases: CaseRunner, name: str, node: int) -> None:
    """Stopped in exactly the third cycle without the node's (accepted) status; a balanced stop whose
    e-stop follows node_vent_s + stop_ramp_s later; every node SAFE at the end (the lost one by its own
    watchdog, a rebooted one possibly still PRE_OPERATIONAL: it never heard ENTER_SAFE unpowered)."""
    case = cases(name)
    s = case.summary
    assert s["stop_cycle"] == loss_cycle(case, node), case.describe()
    seq = s["stop_sequence"]
    assert seq["lost_nodes"] == [node]
    t_estop = first_sent(case.frames, "HOST_ESTOP")
    assert t_estop is not None and abs(t_estop - s["stop_at_s"] - seq["duration_s"]) <= 1.0 / RATE_HZ + EPS
    states = node_states_at_end(case)
    own = states.pop(f"{node:02d}")
    assert set(states.values()) == {"SAFE"}, states
    assert own in (("SAFE", "PRE_OPERATIONAL") if name == "node_reboot" else ("SAFE",)), own
    if name == "bus_off":
        errors = [tx for tx in case.transmissions if tx.msg.is_error_frame]
        assert len(errors) == count(case, "error frames") == 32
        assert s["can"]["rejected"]["frame_type"] == 32  # the host counted every one it heard


def test_node_dropout_hold_others_keeps_the_rest_running(cases: CaseRunner) -> None:
    case = cases("node_dropout_hold_others")
    events = case.summary["events"]
    assert any("lost      VALVE_07" in e for e in events) and any("recovered VALVE_07" in e for e in events)
    assert not any(" lost " in e and "VALVE_07" not in e for e in events)
    runs = check_no_other_node_missed(case, exclude=7)
    print(f"hold-others dropout: node 7 ends {node_states_at_end(case)['07']}; others missed <= {runs}")


def test_node_reboot_hold_others_restarts_the_node(cases: CaseRunner) -> None:
    case = cases("node_reboot_hold_others")
    events = case.summary["events"]
    for what in ("lost      VALVE_14", "recovered VALVE_14", "restart   VALVE_14"):
        assert any(what in e for e in events), f"no {what!r} event; {case.describe()}"
    st14 = [
        (f.t, int(f.signals["state"]))
        for f in case.frames
        if f.rx and f.kind == "NODE_STATUS" and f.node == 14 and f.accepted
    ]
    back = next(t for t, st in st14 if st == NodeState.PRE_OPERATIONAL and t > 1.5)
    running = next(t for t, st in st14 if st == NodeState.OPERATIONAL and t > back)
    print(
        f"reboot: node 14 OPERATIONAL again {(running - back) * 1e3:.1f} ms after its first PRE_OPERATIONAL"
    )
    check_no_other_node_missed(case, exclude=14)


def check_no_other_node_missed(case: Case, exclude: int) -> int:
    from hil_tests.lockstep import missing_runs_until_stop

    worst = max(r for n, r in missing_runs_until_stop(case).items() if n != exclude)
    assert worst <= LOST_AFTER - 1, case.describe()
    return worst


# -- bus flood, loss, corruption -----------------------------------------------------------------------------
def test_babbling_node_is_a_bus_fault_found_in_three_cycles(cases: CaseRunner) -> None:
    """Node 2 floods its EMCY back to back: every status frame starves, all 24 nodes are found lost in
    the same cycle, LOST_AFTER cycles after the flood took the bus, and HOST_ESTOP (ID 0x000, above the
    flood) goes out in that cycle with no balanced stop; ESTOP and NMT reach the nodes."""
    case = cases("babbling")
    s = case.summary
    flood = [tx for tx in case.transmissions if tx.msg.arbitration_id == EMCY_02]
    t_flood = flood[0].start
    assert s["stop_sequence"] is None and s["stop_cause"].startswith("bus fault: 24 of 24")
    # the bus-fault rule fires in the first cycle that finds more than half (13) of the nodes lost, each
    # by its own 3-cycle rule: the 13th earliest of the 24 loss cycles
    assert s["stop_cycle"] == sorted(loss_cycle(case, n) for n in range(1, 25))[12], case.describe()
    assert (
        run_cycle_deadline(case, t_flood) <= s["stop_cycle"] <= run_cycle_deadline(case, t_flood) + LOST_AFTER
    )
    t_estop = first_sent(case.frames, "HOST_ESTOP")
    assert abs(t_estop - s["stop_at_s"]) <= EPS  # in the deciding cycle
    heard = {tx.name for tx in case.transmissions if tx.source == "host" and tx.start > t_flood}
    assert {"HOST_ESTOP", "HOST_NMT"} <= heard
    host_flood = [
        f
        for f in case.frames
        if f.rx and f.frame_id == EMCY_02 and int(f.signals["error_code"]) == EmcyErrorCode.NO_ERROR
    ]
    print(
        f"babbling: {len(flood)} flood frames on the wire, {len(host_flood)} reached the host while it ran; "
        f"stop {(s['stop_at_s'] - t_flood) * 1e3:.1f} ms after the flood took the bus"
    )
    assert count(case, "babbled") >= len(flood) > 100


@pytest.mark.parametrize("name", ["random_loss", "burst_loss"])
def test_frame_loss_is_counted_and_the_verdict_follows(cases: CaseRunner, name: str) -> None:
    """Every lost frame is counted by the fault and, as a counter gap, by the host: a gap within the
    DBC's MaxDeltaCounter as frames lost before an accepted one (E2E OK_SOME_LOST), a longer one as a
    counter skip; the verdict (stop or carry on) follows from the cycles each node missed."""
    case = cases(name)
    lost_node = count(case, "lost NODE_")
    node_rx = [f for f in case.frames if f.rx and f.kind.startswith("NODE_")]
    skips, missing, accepted_gap = counter_gaps(node_rx)
    delivered_nodes = [tx for tx in case.transmissions if tx.source.startswith("node:")]
    assert len(delivered_nodes) >= len(node_rx)
    assert case.summary["can"]["rejected"]["counter_skip"] == skips  # one rejection per long gap
    assert case.summary["node_faults"]["frames_lost_total"] == accepted_gap  # the short gaps, counted
    assert missing <= lost_node, (missing, lost_node)  # every gap is a counted loss (the rest: after stop)
    runs = check_verdict(case)
    worst = max(runs.values())
    print(
        f"{name}: {lost_node} node frames lost, {missing} missing in the host's counters ({accepted_gap} "
        f"before an accepted frame, {skips} skips); worst node missed {worst} cycles -> exit "
        f"{case.figures['exit_code']}"
    )
    assert lost_node > 0 and accepted_gap > 0


def test_corrupted_status_is_counted_exactly(cases: CaseRunner) -> None:
    case = cases("corrupt_status")
    flips, repeats = count(case, "bitflip NODE_STATUS_12"), count(case, "counter repeat NODE_STATUS_20")
    nodes = case.summary["nodes"]
    rej = case.summary["can"]["rejected"]
    print(
        f"corrupt status: {flips} bit flips -> host CRC errors {nodes[11]['crc_errors']}; {repeats} replays "
        f"-> counter errors {nodes[19]['counter_errors']}"
    )
    assert flips > 0 and repeats > 0
    assert nodes[11]["crc_errors"] == flips  # a bit flip anywhere breaks the CRC
    assert rej["counter_repeat"] == repeats
    check_verdict(case)


def test_corrupted_targets_are_flagged_by_exactly_their_nodes(cases: CaseRunner) -> None:
    """HOST_TARGETS_2 carries muscles 5..9 = nodes 06..10: they report e2e_errors, no other node does."""
    case = cases("corrupt_targets")
    flagged = {
        f.node
        for f in case.frames
        if f.rx and f.kind == "NODE_HEARTBEAT" and f.accepted and int(f.signals["fault_flags"]) & (1 << 6)
    }
    assert count(case, "crc HOST_TARGETS_2") > 0
    assert flagged == {6, 7, 8, 9, 10}, flagged


@pytest.mark.parametrize(
    "name, prefix, latency_ms", [("latency_to_nodes", "HOST_", 3.0), ("latency_to_host", "NODE_STATUS", 5.0)]
)
def test_latency_delays_exactly_the_frames_of_its_direction(
    cases: CaseRunner, name: str, prefix: str, latency_ms: float
) -> None:
    """The fault adds latency_ms + U(0, latency_ms) to every frame of its direction, and nothing to the
    other; the host carries on (its expectations) since every cycle still gets its frames."""
    case = cases(name)
    before, during = delay_ms(case, prefix, 0.4, 0.95), delay_ms(case, prefix, 1.2, 2.8)
    after = delay_ms(case, prefix, 3.2, 3.9)
    other = "NODE_STATUS" if prefix == "HOST_" else "HOST_"
    print(f"{name}: {prefix}* delay {before:.3f} ms before, {during:.3f} during, {after:.3f} after")
    assert abs(after - before) < 0.1
    # U(L, 2L) on top; spread-out ready times queue less behind each other than a burst of 24 does, so
    # the median shift is not L * 1.5 exactly, but within [L, 2L]
    assert latency_ms <= during - before <= 2 * latency_ms
    assert abs(delay_ms(case, other, 1.2, 2.8) - delay_ms(case, other, 0.4, 0.95)) < 0.5
    assert count(case, "delayed") > 0


# -- hardware, mocap, host -----------------------------------------------------------------------------------
def test_stuck_valve_is_found_from_the_nodes_fault_state(cases: CaseRunner) -> None:
    """The node detects the frozen spool (valve_fault) and reports FAULT; the host stops in the cycle that
    counts that status."""
    case = cases("stuck_valve")
    fault = [
        f.t
        for f in case.frames
        if f.rx
        and f.kind in ("NODE_STATUS", "NODE_HEARTBEAT")
        and f.node == 3
        and f.accepted
        and int(f.signals["state"]) == NodeState.FAULT
    ]
    assert fault, case.describe()
    assert case.summary["stop_cycle"] == run_cycle_deadline(case, fault[0]), case.describe()
    print(
        f"stuck valve: node 3 FAULT {(fault[0] - 1.0) * 1e3:.0f} ms after the spool froze, host stop "
        f"{(case.summary['stop_at_s'] - fault[0]) * 1e3:.2f} ms later"
    )


# -- model-based fault detection (host/residuals.py) ------------------------------------------------------
@pytest.mark.parametrize(("name", "pair", "suspect", "kind"), [
    ("residual_bias_low60", 1, 3, "sensor bias"),
    ("residual_bias_low20", 1, 3, "sensor bias"),
    ("residual_bias_high60", 5, 12, "sensor bias"),
    ("residual_drift_low", 1, None, "sensor drift"),
])
def test_a_sensor_offset_is_found_on_its_pair_before_the_chamber_leaves_its_limit(
        cases: CaseRunner, name: str, pair: int, suspect: int | None, kind: str) -> None:
    """One finding, on the faulted node's pair, named as the file says; the stop decided in the cycle of
    the finding; the faulted chamber's true pressure never above the muscle's limit (the arm file's)."""
    case = cases(name)
    res = case.figures["residuals"]
    assert [(f["pair"], f["suspect"], f["kind"]) for f in res["faults"]] == [(pair, suspect, kind)], \
        case.describe()
    f = res["faults"][0]
    assert case.summary["stop_at_s"] == pytest.approx(f["t_s"], abs=1e-6)
    node = case.result.scenario.faults[0].nodes[0]
    limit = float(load_arm("baseline").p_max[node - 1]) / 1e3
    true_max = case.figures["max_chamber_kpa"][node - 1]
    print(f"{name}: {f['cause']}; {res['detect_cycles']} cycles after the fault, true chamber of "
          f"VALVE_{node:02d} at most {true_max:.1f} kPa (limit {limit:g})")
    assert true_max < limit


@pytest.mark.parametrize("name", ["nominal_hold", "nominal_step", "nominal_compliance_switch",
                                  "nominal_figure8", "sensor_bias_drift", "stuck_valve"])
def test_no_residual_finding_without_a_sensor_offset_above_the_floor(cases: CaseRunner, name: str) -> None:
    """The nominal runs (goal: no false alarm), a 15 kPa bias and a 10 kPa drift (below the 20 kPa
    allowance) and a stuck valve (truthful sensors keep the balance) give no finding."""
    res = cases(name).figures["residuals"]
    allowance = cases(name).summary["residuals"]["allowance_kpa"]
    print(f"{name}: largest filtered residual {max(res['peak_kpa']):.1f} kPa (allowance {allowance:g})")
    assert res["enabled"] and res["faults"] == []
    assert max(res["peak_kpa"]) < (allowance if name == "sensor_bias_drift" else 0.6 * allowance)


def test_residual_isolate_takes_the_pair_out_and_the_run_goes_on(cases: CaseRunner) -> None:
    """policy isolate: pair 1 ramps to the safe pressure over stop_ramp_s from the deciding cycle and stays
    there; no other pair is isolated; the task runs to its end."""
    case = cases("residual_isolate")
    assert case.figures["exit_code"] == 0 and len(case.figures["residuals"]["faults"]) == 1
    st = case_state(case)
    t_dec = case.figures["residuals"]["faults"][0]["t_s"] - case.summary["startup_s"]
    ramp = SupervisionConfig().stop_ramp_s  # the case's host config leaves [supervision] at the defaults
    after = st["t_s"] > t_dec + ramp + 1.5 / RATE_HZ
    assert after.any()
    for i in (2, 3):
        assert np.all(st[f"p_cmd{i:02d}_kpa"][after] == 0.0), i
    others = [i for i in range(24) if i not in (2, 3)]
    assert all(np.any(st[f"p_cmd{i:02d}_kpa"][after] > 50.0) for i in others)
    isolated = [e for e in case.summary["events"] if "isolate " in e]
    assert len(isolated) == 1 and "pair 1: VALVE_03/VALVE_04" in isolated[0]


def test_mocap_long_dropout_stops_at_the_timeout(cases: CaseRunner) -> None:
    case = cases("mocap_long")
    cause = case.summary["stop_cause"]
    age = float(cause.split("no sample for ")[1].split(" s")[0])
    assert 0.25 < age <= 0.25 + 1.0 / RATE_HZ, cause


def test_mocap_short_dropout_is_counted(cases: CaseRunner) -> None:
    case = cases("mocap_short")
    pose = case.summary["pose"]
    lost, delayed = count(case, "mocap frames lost"), count(case, "mocap frames delayed")
    print(
        f"mocap: {lost} lost, {delayed} delayed; host saw {pose['missing']} missing, "
        f"{pose['stale_datagrams']} stale"
    )
    assert lost > 0 and delayed > 0
    assert pose["missing"] >= lost


def test_host_stall_short_is_absorbed(cases: CaseRunner) -> None:
    """60 ms off the core: every node's watchdog holds (WATCHDOG_HOLD, after 50 ms) and says so by EMCY;
    the host wakes 60 ms late, skips the 8 stale slots, finds every status waiting and carries on."""
    case = cases("host_stall")
    emcy = [
        f
        for f in case.frames
        if f.rx and f.kind == "NODE_EMCY" and int(f.signals["error_code"]) == EmcyErrorCode.WATCHDOG_HOLD
    ]
    assert sorted(f.node for f in emcy) == list(range(1, 25))
    assert case.summary["timing"]["skipped_cycles"] == 8 and case.figures["deadline_misses"] == 9
    assert case.bench["cosim"]["stalls"] == [{"at_s": 1.5, "duration_s": pytest.approx(0.06)}]


def test_host_stall_long_finds_every_node_safe(cases: CaseRunner) -> None:
    """0.6 s off the core: the nodes' watchdogs vent (SAFE after 0.5 s); the host wakes to 24 SAFE nodes."""
    case = cases("host_stall_long")
    assert all(f"VALVE_{n:02d}" in case.summary["stop_cause"] for n in range(1, 25))
    assert set(node_states_at_end(case).values()) == {"SAFE"}


def test_sporadic_transmit_refusals_are_lost_frames_not_a_stop(cases: CaseRunner) -> None:
    """A full transmit queue now and then: the refused frames are counted on the host and on the bench,
    the nodes absorb them as lost frames (E2E), and the run finishes with no node lost."""
    case = cases("host_tx_sporadic")
    refused = case.bench["cosim"]["host_frames_refused"]
    assert set(refused) == {"queue_full"} and refused["queue_full"] > 0
    assert case.summary["can"]["send_refused"] == refused["queue_full"]
    assert case.summary["can"]["stop_frames_refused"] == []
    assert "transmit  the bus refused" in case.events and "transmit  recovered" in case.events


@pytest.mark.parametrize("name", ["host_tx_failure", "host_bus_off"])
def test_a_bus_refusing_the_host_stops_it_in_three_cycles(cases: CaseRunner, name: str) -> None:
    """Every frame refused from 1.5 s (a slot of the cycle grid): the host stops in the third cycle of
    refusals (deployed tx_fail_after_cycles), knows its HOST_ESTOP and ENTER_SAFE did not go out, and every
    node vents on its own watchdog (SAFE at the end)."""
    case = cases(name)
    after = SupervisionConfig().tx_fail_after_cycles
    assert after == 3
    assert case.summary["stop_at_s"] == pytest.approx(1.5 + (after - 1) / RATE_HZ, abs=1e-6)
    assert case.summary["can"]["stop_frames_refused"] == ["HOST_ESTOP", "NMT ENTER_SAFE"]
    assert "HOST_ESTOP NOT sent" in case.events
    assert set(node_states_at_end(case).values()) == {"SAFE"}
    bus_off = name == "host_bus_off"
    assert (case.bench["cosim"]["dropped_host_bus_off"] > 0) is bus_off  # and every one counted
    assert set(case.bench["cosim"]["host_frames_refused"]) == {"bus_off" if bus_off else "raise"}


def test_a_leak_is_made_up_or_flagged_and_stopped(cases: CaseRunner) -> None:
    """A leak smaller than the valve is made up by the node's regulator (the posture holds); one larger
    than the valve leaves the chamber short of its target: the residual monitor stops the arm on that
    pair before the node's own SUPPLY_LOW (0.5 s) comes up, naming the leaking node's air path (its
    reading sank under its target and stayed), not a low-reading sensor."""
    small, large = cases("leak_small"), cases("leak_large")
    assert small.figures["tip_rmse_mm"] < 10.0 and small.summary["node_faults"]["degraded"] == []
    assert {"fault": "faults[0] leak", "event": "start"}.items() <= large.bench["faults"]["events"][0].items()
    assert large.figures["max_chamber_kpa"][9] < 200.0  # a leak only lowers the pressure
    assert [(f["pair"], f["suspect"], f["kind"]) for f in large.summary["residuals"]["faults"]] == [
        (4, 10, "air path")]
    assert "SUPPLY_LOW" not in large.summary["nodes"][9]["faults"]


def test_skipped_counters_are_accepted_and_counted_lost(cases: CaseRunner) -> None:
    """Each skip (a gap within E2EMaxDeltaCounter) is one frame counted lost, exactly as many as the bench
    skipped; the frame after each repeats the counter and is rejected, never more than one per skip."""
    case = cases("counter_skip")
    skips = count(case, "counter skip")
    nf = case.summary["node_faults"]
    assert skips > 0 and nf["frames_lost_total"] == skips
    assert 0 < nf["counter_errors_total"] <= skips
    assert case.summary["nodes"][4]["frames_lost"] == skips


@pytest.mark.parametrize(("name", "unconfirmed"), [("stop_frames_lost", 23), ("estop_lost", 0)])
def test_the_host_knows_whether_its_stop_arrived(cases: CaseRunner, name: str, unconfirmed: int) -> None:
    """HOST_ESTOP and NMT lost on the wire: every node still heard reports OPERATIONAL after ENTER_SAFE and
    the host names them all; HOST_ESTOP alone lost: ENTER_SAFE arrives and confirms the stop. Either way
    every node ends SAFE (the rest by their own watchdogs) and the lost frames are the fault's count."""
    case = cases(name)
    nodes = case.summary["stop_unconfirmed"]
    assert len(nodes) == unconfirmed and 7 not in nodes
    assert ("stop not confirmed" in case.events) is bool(unconfirmed)
    assert count(case, "lost HOST_ESTOP") == 1
    assert set(node_states_at_end(case).values()) == {"SAFE"}


def test_lost_nmt_start_is_repeated_until_the_nodes_run(cases: CaseRunner) -> None:
    case = cases("nmt_lost_startup")
    lost = count(case, "lost HOST_NMT")
    sent = [f for f in case.frames if not f.rx and f.kind == "HOST_NMT"]
    assert lost == 3 and len(sent) >= lost + 1  # the ones lost, then the one that started the nodes
    assert case.summary["startup_s"] > 0.45  # not before the fault ended


def test_a_periodic_babbler_is_counted_and_starves_nobody(cases: CaseRunner) -> None:
    case = cases("babbler_periodic")
    babbled = count(case, "babbled NODE_EMCY_02")
    assert babbled == 501 and case.summary["nodes"][1]["emcy"] == babbled


def test_a_node_rebooting_past_the_stop_waits_in_pre_operational(cases: CaseRunner) -> None:
    states = node_states_at_end(cases("reboot_long"))
    assert states.pop("14") == "PRE_OPERATIONAL" and set(states.values()) == {"SAFE"}
