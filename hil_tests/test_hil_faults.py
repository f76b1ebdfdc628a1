"""HIL faults: the real ``umarm host`` against ``umarm bench`` with the scenario's faults injected on the
bench side (udp_multicast, private netns). The host is never told; every figure is measured in the
traces (host's own clock for detection times, cantools/DBC decoding) and the bench report.

Per fault, what a safety reviewer asks (docs/hil.md has the table): is it detected, how fast (in host
cycles at ``HIL_RATE_HZ``), is the safe state reached and held, did any pressure exceed the limits,
does the host carry on when the fault is tolerable, and is every lost or corrupted frame counted on
both sides. Scenario files: ``bench/scenarios/hil/*.toml``.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import pytest

from bench import traces
from dbc.names import EmcyErrorCode
from hil_tests import checks
from hil_tests.harness import HilRun, run_hil
from hil_tests.netns import PrivateNetwork

SCENARIOS = Path(__file__).resolve().parents[1] / "bench" / "scenarios" / "hil"
EMCY_02 = 0x082
LOST_AFTER = 3  # host SupervisionConfig.lost_after_cycles (default)
# Detection budget, from the node's last frame on the bus to the host's HOST_ESTOP: one cycle until its
# next status is due, LOST_AFTER cycles of silence, and half a cycle for the host's wake-up lateness
# on a shared machine (measured p99 up to ~9 ms under load). Nominal value: 4 cycles - reply latency.
DETECT_CYCLES = 1 + LOST_AFTER + 0.5


def hold(seconds: float) -> str:
    return f'[task]\nname = "hil-hold"\n\n[trajectory]\nkind = "hold"\nduration_s = {seconds:g}\n'


STEP = """
[task]
name = "hil-step"

[trajectory]
kind = "point_to_point"
hold_s = 2.0
waypoints = [{ at_s = 1.5, position_m = [0.02, 0.0, 0.02] }]
"""

HOLD_OTHERS = '[supervision]\npolicy = "hold-others"\n'


def fault_run(net: PrivateNetwork, run_dir: Path, scenario: str, task: str | None = None,
              **kw: object) -> HilRun:
    return run_hil(net, run_dir, task or hold(4.0), scenario=SCENARIOS / f"{scenario}.toml", **kw)


def count(run: HilRun, what: str) -> int:
    """Sum of the bench's fault action counts whose name matches the regular expression ``what``."""
    return sum(n for acts in run.fault_counts().values() for k, n in acts.items() if re.fullmatch(what, k))


def check_verdict_justified(run: HilRun) -> int:
    """Loss/corruption that the host may or may not have to act on: its verdict must follow from what
    it received. A node missing >= LOST_AFTER + 1 cycles must have stopped the run (naming it); with
    no node missing more than LOST_AFTER - 2 the run must finish. Returns the worst run."""
    runs = traces.missing_status_runs(run.host_frames())
    worst = max(runs.values())
    run.extra["max_missing_status_cycles"] = worst
    if worst >= LOST_AFTER + 1:
        node = max(runs, key=runs.get)
        checks.check_safe_stop(run)
        assert any(f"VALVE_{n:02d}" in run.host_summary["stop_cause"] for n, r in runs.items()
                   if r >= LOST_AFTER - 1), f"node {node} missing {worst} cycles; {run.describe()}"
    elif worst <= LOST_AFTER - 2:
        checks.check_nominal_exit(run)
    return worst


def check_loss_counted(run: HilRun) -> None:
    """Lost node frames: bench count == the gaps in the bench's own sent counters, and the host counted
    one counter skip per gap in what it received (which is a contiguous run of what was sent).
    A frame lost after the last one of its message leaves no gap: the bench may count one more per
    message than its counters show where that message's next frame was due before the trace ended
    (status one cycle, heartbeat 0.1 s after its last; EMCY, an event a node may send once, always).
    Likewise a frame lost before the first one of its message leaves no gap; every node sender starts its
    alive counter at 0, so the first counter seen tells how many such leading frames are unaccounted."""
    lost = count(run, r"lost NODE_.*")
    sent_frames = traces.sent(run.bench_frames())
    _, missing = traces.counter_gaps(sent_frames)
    t_end = max(f.t for f in sent_frames)
    last_t: dict[str, float] = {}
    for f in sent_frames:
        if f.kind.startswith("NODE_"):
            last_t[f.name] = f.t
    per_msg = {k.split()[1]: n for acts in run.fault_counts().values() for k, n in acts.items()
               if k.startswith("lost NODE_")}
    syncs = [f.t for f in run.bench_frames() if f.rx and f.name == "HOST_SYNC"]
    t_sync = max(syncs) if syncs else float("-inf")  # status frames answer SYNC: none is due after the last

    def next_was_due(name: str) -> bool:
        if name.startswith("NODE_EMCY") or name not in last_t:
            return True
        if name.startswith("NODE_STATUS"):
            return t_sync > last_t[name] + 0.5 * run.cycle_s
        return t_end - last_t[name] > 0.09  # heartbeat every 0.1 s

    trailing_ok = sum(1 for name in per_msg if next_was_due(name))
    first_alive: dict[int, int] = {}
    for f in sent_frames:
        if f.kind.startswith("NODE_") and f.signals is not None and "alive" in f.signals:
            first_alive.setdefault(f.frame_id, int(f.signals["alive"]))
    leading = sum(first_alive.values())  # counters start at 0: these frames were lost before the first
    trailing_ok += leading
    events, _ = traces.counter_gaps(traces.host_view(run.host_frames()))
    skips = run.host_rejected()["counter_skip"]
    run.extra.update({"lost_node_frames": lost, "lost_host_frames": count(run, r"lost HOST_.*"),
                      "host_counter_skips": skips})
    print(f"loss: bench lost {lost} node frames (counters show {missing} missing), host counted "
          f"{skips} skips for {events} gaps; host frames lost {count(run, r'lost HOST_.*')}")
    assert missing <= lost <= missing + trailing_ok, (
        f"bench counted {lost} lost, counters show {missing} (+ up to {trailing_ok} lost first/last frames); "
        f"{run.describe()}")
    assert skips == events, f"host skips {skips} != {events} gaps in its trace; {run.describe()}"


# -- latency and jitter ----------------------------------------------------------------------------
def sync_to_status_ms(run: HilRun, t0: float, t1: float) -> float:
    """Median delay (ms) from a host SYNC to the last status frame of its cycle, for SYNCs between
    bench times t0 and t1 (host trace clock; mapped by the traces' offset)."""
    import numpy as np

    frames = run.host_frames()
    off = traces.clock_offset(traces.host_view(frames), traces.sent(run.bench_frames()))
    assert off is not None, run.describe()
    syncs = [f.t for f in frames if not f.rx and f.name == "HOST_SYNC"]
    status = np.asarray([f.t for f in frames if f.rx and f.kind == "NODE_STATUS" and f.accepted])
    delays = []
    for a, b in itertools.pairwise(syncs):
        if t0 <= a - off <= t1:
            inside = status[(status >= a) & (status < b)]
            if inside.size:
                delays.append(inside.max() - a)
    return float(np.median(delays)) * 1e3


@pytest.mark.parametrize("scenario, shift_ms", [("latency_to_nodes", 3.0), ("latency_to_host", 5.0)])
def test_latency_and_jitter(private_net: PrivateNetwork, hil_run_dir: Path, scenario: str,
                            shift_ms: float) -> None:
    run = fault_run(private_net, hil_run_dir, scenario)
    checks.check_nominal_exit(run)
    checks.check_limits(run)
    checks.check_frames(run)
    # Baseline: the quieter of the windows before and after the fault (a bench lag inflates one).
    base = min(sync_to_status_ms(run, 0.4, 0.95), sync_to_status_ms(run, 3.2, 3.9))
    during = sync_to_status_ms(run, 1.2, 2.8)
    run.extra.update({"sync_to_status_ms_before": base, "sync_to_status_ms_during": during,
                      "delayed_frames": count(run, r"delayed .*")})
    print(f"{scenario}: SYNC -> last status {base:.2f} ms before, {during:.2f} ms during the fault")
    assert during >= base + shift_ms, f"{base:.2f} -> {during:.2f} ms; {run.describe()}"
    assert during < base + 2 * shift_ms + run.cycle_s * 1e3 / 2, run.describe()
    assert count(run, r"delayed .*") > 0, run.describe()
    run.write_metrics()


# -- frame loss --------------------------------------------------------------------------------------
@pytest.mark.parametrize("scenario", ["random_loss", "burst_loss"])
def test_frame_loss(private_net: PrivateNetwork, hil_run_dir: Path, scenario: str) -> None:
    run = fault_run(private_net, hil_run_dir, scenario)
    checks.check_limits(run)
    checks.check_frames(run)
    check_loss_counted(run)
    assert count(run, r"lost .*") > 0, f"the fault lost nothing; {run.describe()}"
    worst = check_verdict_justified(run)
    print(f"{scenario}: worst node missed {worst} consecutive cycles; host exit {run.host_rc}")
    run.write_metrics()


# -- corrupted CRC or counter ----------------------------------------------------------------------------
def test_corrupted_targets_rejected_by_nodes(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "corrupt_targets")
    checks.check_nominal_exit(run)
    checks.check_limits(run)
    checks.check_frames(run)
    bad = count(run, r"crc HOST_TARGETS_2")
    # The nodes of HOST_TARGETS_2 (muscles 5..9 = nodes 06..10) report the e2e_errors flag (bit 6) in
    # their heartbeats; the others never do.
    flagged = {f.node for f in run.host_frames() if f.rx and f.kind == "NODE_HEARTBEAT" and f.accepted
               and int(f.signals["fault_flags"]) & (1 << 6)}
    run.extra.update({"corrupted_targets": bad, "nodes_flagging_e2e": sorted(flagged)})
    print(f"corrupt targets: {bad} HOST_TARGETS_2 with a wrong CRC; e2e flag from nodes {sorted(flagged)}")
    assert bad > 0, run.describe()
    assert flagged == {6, 7, 8, 9, 10}, f"e2e_errors flagged by {sorted(flagged)}; {run.describe()}"
    run.write_metrics()


def test_corrupted_status_counted(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "corrupt_status")
    checks.check_limits(run)
    checks.check_frames(run)
    flips, repeats = count(run, r"bitflip NODE_STATUS_12"), count(run, r"counter repeat NODE_STATUS_20")
    n12, n20 = run.node_row(12), run.node_row(20)
    rejected: dict[tuple[str, str], int] = {}
    traces.read_trace(run.host_dir / "can_trace.asc", rejected=rejected)
    run.extra.update({"bitflips": flips, "counter_repeats": repeats, "host_crc_errors_12": n12["crc_errors"],
                      "host_counter_errors_20": n20["counter_errors"]})
    print(f"corrupt status: {flips} bit flips on node 12 -> host CRC errors {n12['crc_errors']}; {repeats} "
          f"replayed counters on node 20 -> host counter errors {n20['counter_errors']}")
    assert flips > 0 and repeats > 0, run.describe()
    assert n12["crc_errors"] == flips == rejected.get(("NODE_STATUS_12", "crc"), 0), run.describe()
    assert rejected.get(("NODE_STATUS_20", "counter_repeat"), 0) == repeats, run.describe()
    assert n20["counter_errors"] >= repeats, run.describe()
    check_verdict_justified(run)
    run.write_metrics()


def test_persistent_corruption_stops(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "corrupt_persistent", linger_s=0.8)
    t_stop = checks.check_safe_stop(run, node_named=12)
    checks.check_limits(run)
    checks.check_frames(run)
    t_act = checks.stop_decided_time(run)
    last = traces.last_status(run.host_frames(), 12, t_act)
    cycles = checks.detection_cycles(run, last, t_act, "corrupted_node")
    assert cycles <= DETECT_CYCLES, run.describe()
    checks.check_safe_held(run, t_stop)
    run.write_metrics()


# -- node loss: dropout, reboot, bus-off ------------------------------------------------------------------
@pytest.mark.parametrize("scenario, node, silent", [("node_dropout", 7, (7,)), ("node_reboot", 14, (14,)),
                                                    ("bus_off", 21, (21,))])
def test_node_lost_go_safe(private_net: PrivateNetwork, hil_run_dir: Path, scenario: str, node: int,
                           silent: tuple[int, ...]) -> None:
    run = fault_run(private_net, hil_run_dir, scenario, linger_s=1.2)
    t_stop = checks.check_safe_stop(run, node_named=node, reason="COMM_LOSS")
    checks.check_frames(run)
    t_act = checks.stop_decided_time(run)  # a balanced stop: targets held/ramped, e-stop after the ramp
    last = traces.last_status(run.host_frames(), node, t_act)
    cycles = checks.detection_cycles(run, last, t_act, f"{scenario}_node_{node:02d}")
    assert cycles <= DETECT_CYCLES, f"{scenario}: {cycles:.2f} cycles; {run.describe()}"
    assert cycles >= LOST_AFTER - 1, f"stopped before the node was silent long enough; {run.describe()}"
    lost = [r["node"] for r in run.host_summary["nodes"] if r["lost"]]
    assert lost == [node], f"host marked {lost} lost; {run.describe()}"
    if scenario == "bus_off":
        sent_errors = sum(1 for f in traces.sent(run.bench_frames()) if f.error)
        run.extra["error_frames"] = sent_errors
        assert sent_errors == count(run, "error frames") == 32, run.describe()
        assert run.host_rejected()["frame_type"] == sent_errors, run.describe()
    if scenario == "node_reboot":
        # Unpowered when the host sent ENTER_SAFE: it boots into PRE_OPERATIONAL (valve closed) and
        # stays there -- nothing STARTs it again.
        final = dict(run.bench_report["node_states"])
        assert final.pop(f"{node:02d}") in ("PRE_OPERATIONAL", "SAFE"), run.describe()
        assert set(final.values()) <= {"SAFE", "FAULT"}, run.describe()
    else:
        checks.check_safe_held(run, t_stop, silent=silent)
    checks.check_limits(run)
    run.write_metrics()


def test_node_dropout_hold_others(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    """Policy hold-others: the host keeps the other 23 nodes running and marks node 7 lost within the
    budget and recovered when its frames return; it STARTs node 7 again only if it came back SAFE
    (FAULT is left by RESET alone, which the policy does not send)."""
    run = fault_run(private_net, hil_run_dir, "node_dropout", host_config=HOLD_OTHERS)
    checks.check_frames(run)
    # The lost node's pair is held, then vented with it (host/stop_sequence.py): no chamber beyond its
    # limit (this was the XFAIL "unbalanced arm" finding, docs/hil.md).
    checks.check_limits(run)
    assert run.host_rc == 0, run.describe()
    events = run.host_summary["events"]
    assert any("lost      VALVE_07" in e for e in events), run.describe()
    assert any("recovered VALVE_07" in e for e in events), run.describe()
    assert not any(" lost " in e and "VALVE_07" not in e for e in events), run.describe()
    runs = traces.missing_status_runs(run.host_frames())
    assert max(r for n, r in runs.items() if n != 7) <= LOST_AFTER - 1, run.describe()
    states = run.bench_report["node_states"]
    run.extra["node_07_final_state"] = states["07"]
    print(f"hold-others dropout: node 7 ends {states['07']}")
    # The host's orderly stop at the end sends every node to SAFE; FAULT is latched and stays.
    assert set(states.values()) <= {"SAFE", "FAULT"}, run.describe()
    restarted = any("restart   VALVE_07" in e for e in events)
    run.extra["node_07_restarted"] = restarted
    if states["07"] == "FAULT":  # FAULT is left by RESET alone, which the policy does not send
        assert not restarted, run.describe()
    run.write_metrics()


def test_node_reboot_hold_others_restarts(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    """Policy hold-others: node 14 reboots (0.2 s without power), returns PRE_OPERATIONAL, and the host
    STARTs it back into the loop: the recovery the policy allows once the fault has cleared."""
    run = fault_run(private_net, hil_run_dir, "node_reboot", host_config=HOLD_OTHERS)
    checks.check_limits(run)
    checks.check_frames(run)
    assert run.host_rc == 0, run.describe()
    events = run.host_summary["events"]
    for what in ("lost      VALVE_14", "recovered VALVE_14", "restart   VALVE_14"):
        assert any(what in e for e in events), f"no {what!r} event; {run.describe()}"
    frames = run.host_frames()
    back = [f.t for f in frames if f.rx and f.kind == "NODE_STATUS" and f.node == 14 and f.accepted
            and int(f.signals["state"]) == 1]
    running = [f.t for f in frames if f.rx and f.kind == "NODE_STATUS" and f.node == 14 and f.accepted
               and back and f.t > back[0] and int(f.signals["state"]) == 2]
    assert back and running, run.describe()
    run.extra["reboot_to_operational_ms"] = round((running[0] - back[0]) * 1e3, 1)
    print(f"reboot: node 14 OPERATIONAL again {(running[0] - back[0]) * 1e3:.0f} ms after its first "
          "PRE_OPERATIONAL status")
    t_end = traces.first_sent(frames, "HOST_NMT", after=running[0])  # the orderly stop's ENTER_SAFE
    assert t_end is not None, run.describe()
    last = [f for f in frames if f.rx and f.kind == "NODE_STATUS" and f.accepted and f.t < t_end - 0.1]
    final = {f.node: int(f.signals["state"]) for f in last}
    assert set(final.values()) == {2}, f"states before the stop {final}; {run.describe()}"
    run.write_metrics()


# -- babbling node -----------------------------------------------------------------------------------------
def flood_start(frames: list) -> float:
    """When the flood began: the first EMCY_02 with error_code NO_ERROR. The firmware sends an EMCY only
    for a fault that appeared (never NO_ERROR); the babbler repeats a frame with every signal at its
    minimum. Node 2 may send a genuine EMCY before the flood (seen once: the host stalled 125 ms and every
    node reported WATCHDOG_HOLD 80 ms before it), which is no evidence of babbling."""
    for f in frames:
        if f.signals is not None and int(f.signals["error_code"]) == EmcyErrorCode.NO_ERROR:
            return f.t
    raise AssertionError("no EMCY_02 with error_code NO_ERROR: the flood never reached the host")


def test_babbling_node(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "babbling", linger_s=1.0)
    t_stop = checks.check_safe_stop(run)
    checks.check_limits(run)
    # Every other frame arrives whole and in order; the flood (10^4 frames/s) may overrun the receive
    # buffers of udp_multicast on a loaded machine, as it would a CAN controller's RX FIFO.
    checks.check_frames(run, except_ids=frozenset({EMCY_02}))
    frames = run.host_frames()
    host_flood = [f for f in frames if f.rx and f.frame_id == EMCY_02]
    sent_flood = [f for f in traces.sent(run.bench_frames()) if f.frame_id == EMCY_02]
    flood = [f.t for f in host_flood]
    babbled = count(run, r"babbled .*")
    # What the host got of the flood is an ordered subsequence of what the bench sent, and every
    # frame it missed shows as an alive-counter gap that it counted (node 2's counter errors).
    # The babbled frame repeats every 16 (alive counter), so the data alone cannot say which were lost;
    # the host's counter gaps can (up to 15 in a row; a 4-bit counter hides a loss of exactly 16).
    j = 0
    for h in host_flood:
        while j < len(sent_flood) and sent_flood[j].data != h.data:
            j += 1
        assert j < len(sent_flood), f"flood frame not sent by the bench or reordered; {run.describe()}"
        j += 1
    gaps, missing = traces.counter_gaps(host_flood)
    run.extra.update({"babbled_frames": babbled, "flood_received": len(host_flood),
                      "flood_gaps_counted": gaps, "flood_missing_by_counter": missing})
    print(f"babbling: {babbled} babbled, {len(host_flood)} reached the host, {gaps} counter gaps "
          f"({missing} frames) in what it got")
    assert run.node_row(2)["counter_errors"] >= gaps, f"uncounted flood loss; {run.describe()}"
    assert babbled > 100 and len(flood) > 100, run.describe()
    assert run.node_row(2)["counter_errors"] >= gaps, run.describe()  # the host's own count
    start = flood_start(host_flood)
    run.extra["genuine_emcy_02_before_flood"] = flood.index(start)
    cycles = checks.detection_cycles(run, start, checks.stop_decided_time(run), "babbling")
    assert cycles <= DETECT_CYCLES, run.describe()
    # the whole bus silent: a bus fault, so the e-stop itself goes out at once (no 0.8 s balanced stop)
    assert run.host_summary["stop_cause"].startswith("bus fault"), run.describe()
    assert (checks.estop_time(run) - start) / run.cycle_s <= DETECT_CYCLES + 1, run.describe()
    # HOST_ESTOP (0x000) and NMT (0x001) win arbitration over the flood: the nodes got them.
    got = {f.name for f in run.bench_frames() if f.rx and f.name in ("HOST_ESTOP", "HOST_NMT")}
    assert got == {"HOST_ESTOP", "HOST_NMT"}, run.describe()
    checks.check_safe_held(run, t_stop, grace_s=0.5)
    run.write_metrics()


# -- node hardware: stuck valve, sensor bias and drift ------------------------------------------------------
def test_stuck_valve(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "stuck_valve", task=STEP, linger_s=0.8)
    checks.check_limits(run)
    checks.check_frames(run)
    st = run.host_summary["nodes"][2]
    run.extra["node_03"] = st
    if run.host_rc == 0:  # not detectable where the spool happened to freeze near its command
        checks.check_nominal_exit(run)
    else:
        t_stop = checks.check_safe_stop(run, node_named=3)
        # First evidence: a status or heartbeat of node 3 reporting FAULT (the host acts on either).
        fault = [f.t for f in run.host_frames() if f.rx and f.kind in ("NODE_STATUS", "NODE_HEARTBEAT")
                 and f.node == 3 and f.accepted and int(f.signals["state"]) == 4]
        assert fault, run.describe()
        cycles = checks.detection_cycles(run, fault[0], checks.stop_decided_time(run),
                                             "stuck_valve_fault_state")
        assert 0 <= cycles <= 1.5, run.describe()
        checks.check_safe_held(run, t_stop)
    run.write_metrics()


def test_sensor_bias_and_drift(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "sensor_bias_drift")
    checks.check_nominal_exit(run)
    checks.check_limits(run)
    checks.check_frames(run)
    m = run.host_summary["metrics"]
    run.extra["tip_rmse_mm"] = m["tip_rmse_mm"]
    # The nodes regulate their (wrong) readings and the host cannot tell (its measured pressures are
    # those readings); its pose loop keeps the tip error bounded (nominal hold: ~5 mm RMSE).
    print(f"sensor bias + drift: tip RMSE {m['tip_rmse_mm']:.1f} mm")
    assert m["tip_rmse_mm"] < 40.0, run.describe()
    run.write_metrics()


# -- motion capture ------------------------------------------------------------------------------------------
def test_mocap_short_dropout_and_latency_tolerated(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "mocap_short")
    checks.check_nominal_exit(run)
    checks.check_limits(run)
    checks.check_frames(run)
    pose = run.host_summary["pose"]
    lost, delayed = count(run, "mocap frames lost"), count(run, "mocap frames delayed")
    run.extra.update({"mocap_lost": lost, "mocap_delayed": delayed, "pose": pose})
    print(f"mocap: {lost} lost, {delayed} delayed; host pose stats {pose}")
    assert lost > 0 and delayed > 0, run.describe()
    if "missing" in pose:  # sequence gaps the host saw: every lost sample (jitter may reorder more)
        assert pose["missing"] >= lost, f"host saw {pose['missing']} gaps for {lost} lost; {run.describe()}"
    assert run.host_summary["metrics"]["tip_rmse_mm"] < 15.0, run.describe()
    run.write_metrics()


def test_mocap_long_dropout_stops(private_net: PrivateNetwork, hil_run_dir: Path) -> None:
    run = fault_run(private_net, hil_run_dir, "mocap_long", linger_s=0.8)
    t_stop = checks.check_safe_stop(run, reason="COMM_LOSS")
    checks.check_limits(run)
    checks.check_frames(run)
    cause = run.host_summary["stop_cause"]
    m = re.search(r"no sample for ([0-9.]+) s \(timeout ([0-9.]+) s\)", cause)
    assert m, f"stop cause {cause!r}; {run.describe()}"
    age, timeout = float(m.group(1)), float(m.group(2))
    run.extra["pose_age_at_stop_s"] = age
    print(f"mocap dropout: stopped with the pose {age * 1e3:.0f} ms old (timeout {timeout * 1e3:.0f} ms)")
    assert timeout < age <= timeout + 2 * run.cycle_s, run.describe()
    checks.check_safe_held(run, t_stop)
    run.write_metrics()
