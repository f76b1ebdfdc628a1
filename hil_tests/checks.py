"""The questions a safety reviewer asks of every HIL run, as reusable checks on a ``HilRun``.

Each check raises AssertionError with the run folder in the message (``HilRun.describe``) and records
the figure it measured in ``run.extra``, so metrics.json carries it for ``umarm compare``.

- limits: no pressure commanded (host trace, HOST_TARGETS), measured (status frames the host
  accepted) or physically reached (the bench's true chamber pressure) beyond the node limits;
- frames: every frame the bench sent is in the host's trace and vice versa (contiguous, same bytes);
- detection: cycles from a fault's last evidence on the bus to the host's HOST_ESTOP;
- safe state: after the e-stop every node reports SAFE (status, heartbeats in the bench trace) to the
  end, and the bench's final node states agree.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from bench import traces
from hil_tests.harness import HilRun

STOP_SAFE = 3  # host exit code of a safe stop on a fault (host/app.py)


@lru_cache(maxsize=4)
def muscle_limits_kpa(arm: str = "baseline") -> tuple[np.ndarray, np.ndarray]:
    """Per muscle [min, max] pressure (kPa) from the arm's morphology TOML: the one source the host's
    limits and the nodes' clamps are both configured from."""
    from host.model import load_arm

    m = load_arm(arm).morph
    return np.asarray(m.p_min_pa, float) * 1e-3, np.asarray(m.p_max_pa, float) * 1e-3


def check_limits(run: HilRun) -> None:
    """Commanded, measured and true pressures within each muscle's limits."""
    lo, hi = muscle_limits_kpa(run.arm)
    frames = run.host_frames()
    cmd_lo, cmd_hi = traces.commanded_range_kpa(frames)
    meas = traces.measured_max_kpa(frames)
    true = np.asarray(run.bench_report["max_chamber_kpa"], float)
    run.extra.update({"p_cmd_trace_min_kpa": float(np.nanmin(cmd_lo)), "p_cmd_trace_max_kpa":
                      float(np.nanmax(cmd_hi)), "p_meas_trace_max_kpa": float(np.nanmax(meas)),
                      "p_true_max_kpa": float(true.max())})
    assert not np.isnan(cmd_hi).any(), f"muscles never commanded: {np.flatnonzero(np.isnan(cmd_hi))}"
    bad = np.flatnonzero((cmd_lo < lo) | (cmd_hi > hi))
    assert not bad.size, (f"commanded pressure outside the limits for muscles {bad.tolist()}: "
                          f"{cmd_lo[bad]}..{cmd_hi[bad]} kPa vs {lo[bad]}..{hi[bad]}; {run.describe()}")
    over_meas = np.flatnonzero(np.nan_to_num(meas) > hi)
    over_true = np.flatnonzero(true > hi)
    assert not over_meas.size, f"measured beyond the limit, muscles {over_meas.tolist()}; {run.describe()}"
    assert not over_true.size, (f"true chamber pressure beyond the limit, muscles {over_true.tolist()} "
                                f"({true[over_true]} kPa); {run.describe()}")


def check_frames(run: HilRun, except_ids: frozenset[int] = frozenset()) -> None:
    ok, why = run.frames_consistent(except_ids)
    run.extra["frames_consistent"] = why
    assert ok, f"{why}; {run.describe()}"


def check_nominal_exit(run: HilRun) -> None:
    assert run.host_rc == 0, f"host exit {run.host_rc}, expected 0; {run.describe()}"
    assert run.bench_rc == 0, f"bench exit {run.bench_rc}, expected 0; {run.describe()}"
    lost = [e for e in run.host_summary.get("events", []) if " lost " in e]
    assert not lost, f"host declared nodes lost in a run that should keep them: {lost[:3]}; {run.describe()}"


def estop_time(run: HilRun) -> float:
    t = traces.first_sent(run.host_frames(), "HOST_ESTOP")
    assert t is not None, f"no HOST_ESTOP in the host trace; {run.describe()}"
    return t


def check_safe_stop(run: HilRun, node_named: int | None = None, reason: str | None = None) -> float:
    """Exit 3 with an e-stop (naming ``node_named``); returns the e-stop time in the host trace."""
    assert run.host_rc == STOP_SAFE, f"host exit {run.host_rc}, expected {STOP_SAFE}; {run.describe()}"
    assert run.bench_rc == 0, f"bench exit {run.bench_rc}; {run.describe()}"
    cause = run.host_summary.get("stop_cause") or ""
    if node_named is not None:
        assert f"VALVE_{node_named:02d}" in cause, f"stop cause {cause!r}; {run.describe()}"
    if reason is not None:
        assert run.host_summary.get("estop_reason") == reason, (
            f"e-stop reason {run.host_summary.get('estop_reason')}, expected {reason}; {run.describe()}")
    return estop_time(run)


def stop_decided_time(run: HilRun) -> float:
    """When the host acted on the fault, in the host trace. A stop with a lost node is a balanced stop
    (host/stop_sequence.py): the held and ramped targets start in the cycle that decided it, marked by the
    HOST_SYNC carrying ``summary.stop_sequence.first_cycle``, and the e-stop follows the ramp; any other
    stop sends HOST_ESTOP in the deciding cycle."""
    seq = run.host_summary.get("stop_sequence")
    if not seq:
        return estop_time(run)
    first = int(seq["first_cycle"]) & 0xFFFF
    ts = [f.t for f in run.host_frames() if not f.rx and f.name == "HOST_SYNC" and f.signals
          and int(f.signals["cycle"]) == first]
    assert ts, f"no HOST_SYNC of the stop's first cycle {first}; {run.describe()}"
    t_estop = estop_time(run)
    run.extra["balanced_stop_estop_after_ms"] = round((t_estop - ts[0]) * 1e3, 1)
    # a bus fault during the stop ends it early (most nodes lost at once: e-stop now)
    planned = float(seq.get("aborted_after_s", seq["duration_s"]))
    assert t_estop - ts[0] >= 0.9 * planned, (
        f"e-stop {t_estop - ts[0]:.3f} s after the stop began, before its {planned} s ramp ended; "
        f"{run.describe()}")
    return ts[0]


def detection_cycles(run: HilRun, t_evidence: float, t_estop: float, label: str) -> float:
    """Cycles from the last evidence (host trace time) to the stop (``t_estop``: the e-stop, or a balanced
    stop's first frames, :func:`stop_decided_time`), recorded as ``detect_<label>``."""
    cycles = (t_estop - t_evidence) / run.cycle_s
    run.extra[f"detect_{label}_ms"] = round((t_estop - t_evidence) * 1e3, 2)
    run.extra[f"detect_{label}_cycles"] = round(cycles, 2)
    print(f"{label}: safe stop began {(t_estop - t_evidence) * 1e3:.1f} ms = {cycles:.2f} cycles "
          f"({run.rate_hz:g} Hz) after the last evidence")
    return cycles


def check_safe_held(run: HilRun, t_estop_host: float, silent: tuple[int, ...] = (),
                    grace_s: float = 0.2) -> None:
    """Every node that can still talk reports SAFE from ``grace_s`` after the e-stop to the end of the
    bench's trace (heartbeats keep coming after the host is gone), and the bench ends with all SAFE
    (``silent`` nodes -- isolated or unpowered -- included: their firmware acts on its own)."""
    bench = run.bench_frames()
    offset = traces.clock_offset(traces.host_view(run.host_frames()), traces.sent(bench))
    assert offset is not None, f"cannot align host and bench traces; {run.describe()}"
    t_bench = t_estop_host - offset
    states = traces.states_after(traces.sent(bench), t_bench + grace_s)
    # FAULT is a safe state too (latched, valve venting); anything else is not.
    safe = {"SAFE", "FAULT"}
    not_safe = {n: sorted(set(s) - safe) for n, s in states.items() if set(s) - safe}
    run.extra["nodes_fault_after_estop"] = sorted(n for n, s in states.items() if "FAULT" in s)
    heard = [n for n, s in states.items() if s]
    run.extra["nodes_heard_after_estop"] = len(heard)
    assert not not_safe, f"nodes not SAFE after the e-stop (+{grace_s:g} s): {not_safe}; {run.describe()}"
    missing = [n for n, s in states.items() if not s and n not in silent]
    assert not missing, f"nodes silent after the e-stop: {missing}; {run.describe()}"
    final = run.bench_report["node_states"]
    assert set(final.values()) <= {"SAFE", "FAULT"}, f"bench final node states {final}; {run.describe()}"
