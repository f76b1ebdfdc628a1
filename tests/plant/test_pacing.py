"""Lock-step and real-time pacing, with an injected clock so nothing depends on machine speed."""

import pytest

from plant.pacing import run_lockstep, run_realtime
from umarm_errors import UmarmError


class FakeClock:
    def __init__(self, cost_per_step: float) -> None:
        self.t = 0.0
        self.cost = cost_per_step
        self.slept = 0.0

    def now(self) -> float:
        return self.t

    def step(self) -> None:
        self.t += self.cost

    def sleep(self, s: float) -> None:
        self.slept += s
        self.t += s


def test_lockstep_reports_factor() -> None:
    c = FakeClock(1e-4)
    rep = run_lockstep(c.step, 1e-3, 1000, clock=c.now)
    assert rep.steps == 1000 and rep.sim_time_s == pytest.approx(1.0)
    assert rep.real_time_factor == pytest.approx(10.0)


def test_realtime_sleeps_when_fast() -> None:
    c = FakeClock(1e-4)
    rep = run_realtime(c.step, 1e-3, 1.0, chunk_s=0.01, clock=c.now, sleep=c.sleep)
    assert rep.real_time_factor == pytest.approx(1.0)
    assert rep.headroom == pytest.approx(10.0)
    assert c.slept == pytest.approx(0.9)
    assert rep.late_chunks == 0 and rep.max_lag_s == 0.0


def test_realtime_reports_lag_when_slow() -> None:
    c = FakeClock(2e-3)
    chunks = []
    rep = run_realtime(c.step, 1e-3, 0.1, chunk_s=0.01, clock=c.now, sleep=c.sleep, on_chunk=chunks.append)
    assert rep.real_time_factor == pytest.approx(0.5)
    assert rep.late_chunks == 10 and rep.max_lag_s == pytest.approx(0.1)
    assert chunks[-1] == pytest.approx(0.1) and len(chunks) == 10


def test_bad_arguments() -> None:
    with pytest.raises(UmarmError, match="chunk"):
        run_realtime(lambda: None, 1e-3, 1.0, chunk_s=1e-4)
