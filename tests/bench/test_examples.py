"""Every shipped scenario runs end to end on the real node bank, time-compressed 10x, and every fault acts."""

from __future__ import annotations

import dataclasses

import pytest

from bench.scenario import CAN, example_scenarios, load_scenario

SETTLED = 0.4  # BenchHost.start(): boot, NMT START, settle
SCALE = 0.1


def _compressed(path):
    """Start and duration x 0.1 after settling; probabilities raised to >= 0.5 so a short window acts."""
    sc = load_scenario(path)
    boost = {"probability", "enter_probability"}
    faults = tuple(dataclasses.replace(f, start_s=SETTLED + SCALE * f.start_s,
                                       duration_s=None if f.duration_s is None else
                                       max(SCALE * f.duration_s, 0.03),
                                       params={k: max(v, 0.5) if k in boost else v
                                               for k, v in f.params.items()})
                   for f in sc.faults)
    return dataclasses.replace(sc, faults=faults)


@pytest.mark.parametrize("path", example_scenarios(), ids=lambda p: p.stem)
def test_example_scenario_runs_and_every_fault_acts(make_bench, path) -> None:
    sc = _compressed(path)
    h = make_bench(sc)
    h.start()
    h.run_until(SETTLED + SCALE * (sc.duration_s or 5.0) + 0.05)
    log = h.bench.faults.log
    started = {label for _, label, what in log.events if what == "start"}
    for f in sc.faults:
        assert f.label in started, f"{path.name}: {f.label} never started"
        if f.layer == CAN and f.type != "latency":
            assert sum(log.counts.get(f.label, {}).values()) > 0, f"{path.name}: {f.label} did nothing"
    report = h.bench.report()
    assert h.rx.received == report["frames"]["to_host"]  # the host side got every delivered frame
