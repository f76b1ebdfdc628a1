"""Every target is clamped to the node's limits; the regulator never sees anything outside them."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc.names import EmcyErrorCode, FaultFlag, NmtCommand


def test_over_limit_target_is_clamped_and_flagged(operational, cfg):
    h = operational
    h.received.clear()
    targets = np.full(24, 100.0)
    targets[3] = 511.5
    h.run(0.6, targets=targets)
    assert h.bank.targets_kpa[3] == cfg.limits.max_kpa
    assert abs(h.chamber.gauge_kpa[3] - cfg.limits.max_kpa) < 3.0
    n = h.bank.node(4)
    assert n.flags & FaultFlag.TARGET_CLAMPED
    assert [f.signals["error_code"] for f in h.frames("NODE_EMCY", node=4)] == [EmcyErrorCode.TARGET_CLAMPED]
    h.run(0.05, targets=100.0)
    assert not n.flags & FaultFlag.TARGET_CLAMPED


def test_tighter_configured_limits_are_enforced(make_host, cfg):
    tight = cfg.with_overrides(limits={"min_kpa": 20.0, "max_kpa": 150.0},
                               watchdog={"safe_pressure_kpa": 20.0})
    h = make_host(tight)
    h.run(0.06)
    h.nmt(NmtCommand.START)
    h.run(0.05, targets=np.linspace(0.0, 511.5, 24))
    assert h.bank.targets_kpa.min() == 20.0 and h.bank.targets_kpa.max() == 150.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 511.5), min_size=24, max_size=24))
def test_any_representable_target_lands_inside_limits(make_host, cfg, values):
    h = make_host(cfg)
    h.bank.advance(0.06, np.zeros(24))
    h.nmt(NmtCommand.START)
    h.targets(values)
    t = h.bank.targets_kpa
    assert np.all((t >= cfg.limits.min_kpa) & (t <= cfg.limits.max_kpa))
