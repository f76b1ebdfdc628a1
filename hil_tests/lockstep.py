"""Helpers of the virtual-time HIL suite: run a scenario's test case once per session, and the checks that
lock-step makes exact.

In virtual time the deployed host (150 Hz, a node lost after 3 silent cycles) meets every deadline and
sees every frame at the instant the wire model delivers it, so the checks here are equalities, not
windows: the host's received frames are the wire's deliveries, in order, byte for byte; the liveness rule
decides in a known cycle; a verdict follows from the host's own trace in every band.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.hil_case import CaseResult, run_case
from bench.traces import TraceFrame, missing_status_runs, read_trace

SCENARIOS = Path(__file__).resolve().parents[1] / "bench" / "scenarios" / "hil"
RATE_HZ = 150.0
LOST_AFTER = 3  # the deployed host's SupervisionConfig.lost_after_cycles
EPS = 2e-6  # ASC traces keep microseconds: host times compared with a trace's are equal within this


@dataclass
class Case:
    """A finished case with its decoded host trace (cached: several tests read one run)."""

    result: CaseResult
    frames: list[TraceFrame]

    @property
    def figures(self) -> dict[str, Any]:
        return self.result.figures

    @property
    def summary(self) -> dict[str, Any]:
        return self.result.run.summary

    @property
    def bench(self) -> dict[str, Any]:
        import json

        return json.loads(Path(self.result.run.bench_report).read_text(encoding="utf-8"))

    @property
    def events(self) -> str:
        """The run's events.log (what the operator reads)."""
        return (Path(self.result.run.run_dir) / "events.log").read_text(encoding="utf-8")

    @property
    def transmissions(self) -> list[Any]:
        return self.result.run.transmissions

    def describe(self) -> str:
        f = self.figures
        return (
            f"run folder {f['run_dir']} (exit {f['exit_code']}: {f['stop_cause']}; failed "
            f"{[e['name'] for e in self.result.failed]})"
        )


@dataclass
class SpeedTally:
    """Simulated and wall seconds of every case the session ran (the suite's speed figure, issue 11:
    printed at the end of the session by hil_tests/conftest.py; a figure, never an assertion)."""

    cases: int = 0
    sim_s: float = 0.0
    wall_s: float = 0.0

    def line(self) -> str:
        return (f"virtual-time HIL cases: {self.cases} runs, {self.sim_s:.1f} simulated s in "
                f"{self.wall_s:.1f} wall s, {self.sim_s / self.wall_s:.2f}x real time (start-up, report and "
                f"trace analysis included)")


TALLY = SpeedTally()


class CaseRunner:
    def __init__(self, base: Path) -> None:
        self.base = base
        self._done: dict[tuple[str, int | None], Case] = {}

    def __call__(self, name: str, seed: int | None = None, again: bool = False) -> Case:
        key = (name, seed)
        if again or key not in self._done:
            n = sum(1 for k in self._done if k[0] == name)
            res = run_case(SCENARIOS / f"{name}.toml", self.base / f"{name}-{n}", seed=seed)
            TALLY.cases += 1
            TALLY.sim_s += float(res.figures["sim_time_s"])
            TALLY.wall_s += float(res.figures["wall_time_s"])
            case = Case(res, read_trace(res.run.trace))
            if again:
                return case
            self._done[key] = case
        return self._done[key]


# -- checks ----------------------------------------------------------------------------------------------
def frames_match_the_wire(case: Case) -> str:
    """The host received exactly what the wire delivered to it while it ran (same order, bytes, instant --
    or, for a host off its core, the instant it was back);
    everything it sent is on the wire or counted lost by a fault. Returns a description for messages."""
    run_dir = case.figures["run_dir"]
    bus_off = case.bench["cosim"]["host_bus_off"]  # the host's controller off the bus: it hears nothing
    delivered = [tx for tx in case.transmissions
                 if tx.source != "host" and not any(a <= tx.end < b for a, b in bus_off)]
    got = [f for f in case.frames if f.rx]
    stalls = [(st["at_s"], st["at_s"] + st["duration_s"]) for st in case.bench["cosim"]["stalls"]]

    def arrival(t: float) -> float:  # a host off its core handles what came meanwhile when it is back
        return next((b for a, b in stalls if a <= t < b), t)

    assert len(got) <= len(delivered), (
        f"host received {len(got)} > wire delivered {len(delivered)}; {run_dir}"
    )
    for f, tx in zip(got, delivered, strict=False):
        m = tx.msg
        same = f.error == m.is_error_frame and (
            f.error or (f.frame_id == m.arbitration_id and f.data == bytes(m.data))
        )
        assert same and abs(f.t - arrival(tx.end)) <= EPS, (
            f"host frame at {f.t:.6f} s ({f.name or 'error'}) is not the wire's delivery at {tx.end:.6f} s; "
            f"{run_dir}"
        )
    stop_s = case.summary["stop_at_s"]
    assert all(tx.end > stop_s for tx in delivered[len(got) :]), (
        f"frames the host missed while running; {run_dir}"
    )
    sent = [f for f in case.frames if not f.rx]
    on_wire = [tx for tx in case.transmissions if tx.source == "host"]
    lost = sum(
        n for acts in case.figures["faults"].values() for k, n in acts.items() if k.startswith("lost HOST_")
    )
    assert len(sent) == len(on_wire) + lost, (
        f"host sent {len(sent)}, wire {len(on_wire)} + lost {lost}; {run_dir}"
    )
    return (
        f"{len(got)} frames received = the wire's deliveries; {len(sent)} sent = {len(on_wire)} + {lost} lost"
    )


def run_cycle_deadline(case: Case, t: float) -> int:
    """The run-phase cycle whose deadline is the first at or after host time ``t`` (the cycle whose
    verdict counts a frame that arrived at ``t``)."""
    return math.ceil(round((t - case.summary["startup_s"]) * RATE_HZ, 3))


def loss_cycle(case: Case, node: int) -> int:
    """The cycle in which the liveness rule must find ``node`` lost: LOST_AFTER cycles after the one that
    counted its last accepted status."""
    stop = case.summary["stop_at_s"]
    t_last = max(
        f.t
        for f in case.frames
        if f.rx and f.kind == "NODE_STATUS" and f.node == node and f.accepted and f.t <= stop + EPS
    )
    return run_cycle_deadline(case, t_last) + LOST_AFTER


def missing_runs_until_stop(case: Case) -> dict[int, int]:
    """Per node, the longest run of host cycles without an accepted status, up to the stop decision."""
    stop = case.summary["stop_at_s"]
    return missing_status_runs([f for f in case.frames if f.t <= stop + EPS])


def check_verdict(case: Case) -> dict[int, int]:
    """The loss verdict follows from the host's own trace, in every band: exactly the nodes that missed
    LOST_AFTER or more cycles in a row by the deciding cycle were named in the stop, and a run where
    none did finished. (Nodes lost during the balanced stop that follows are latched on top.)"""
    import re

    runs = missing_runs_until_stop(case)
    should = sorted(n for n, r in runs.items() if r >= LOST_AFTER)
    cause = case.figures["stop_cause"] or ""
    named = (
        sorted(int(n) for n in re.findall(r"VALVE_(\d\d)", cause)) if case.figures["exit_code"] == 3 else []
    )
    assert named == should, (
        f"stop named {named}, nodes that missed >= {LOST_AFTER} cycles {should}; {case.describe()}"
    )
    if not should:
        assert case.figures["exit_code"] == 0, f"stopped with every run below {LOST_AFTER}; {case.describe()}"
    return runs


def node_states_at_end(case: Case) -> dict[str, str]:
    return dict(case.bench["node_states"])


def delay_ms(case: Case, prefix: str, t0: float, t1: float) -> float:
    """Median time (ms) from a sender handing a frame over to its delivery, for the frames whose name
    starts with ``prefix`` handed over between host times t0 and t1 (queueing, transmission and any
    injected delay: the wire's own record, ``Transmission.delay``)."""
    d = [tx.delay for tx in case.transmissions if tx.name.startswith(prefix) and t0 <= tx.offered <= t1]
    return float(np.median(d)) * 1e3


def control_phase_load(case: Case) -> float:
    """Measured bus load (worst-case-stuffed bits the wire carried / capacity) between the end of the
    start-up and the stop: the steady cycle the budget describes."""
    s = case.summary
    t0, t1 = s["startup_s"] + 0.1, s["stop_at_s"]
    bits = sum(tx.bits for tx in case.transmissions if t0 <= tx.start < t1)
    return bits / case.bench["wire"]["bitrate"] / (t1 - t0)
