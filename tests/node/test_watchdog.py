"""Watchdog: hold the last target after hold_after_s without a valid target, SAFE after safe_after_s."""

from __future__ import annotations

import numpy as np

from dbc.names import EmcyErrorCode, FaultFlag, NmtCommand, NodeState


def _silence(h, seconds: float) -> None:
    """SYNC keeps coming (the host is alive) but no targets: only targets feed the watchdog."""
    h.run(seconds, targets=None)


def test_hold_then_safe_timeline(operational, cfg):
    h = operational
    w = cfg.watchdog
    h.run(0.2, targets=150.0)
    h.received.clear()
    _silence(h, w.hold_after_s * 0.8)
    assert set(h.bank.states) == {NodeState.OPERATIONAL}
    assert not any(n.flags & FaultFlag.WATCHDOG_HOLD for n in h.bank.nodes)
    _silence(h, w.hold_after_s * 0.4)
    # Hold: still OPERATIONAL, flag + EMCY, regulating the last target.
    assert set(h.bank.states) == {NodeState.OPERATIONAL}
    assert all(n.flags & FaultFlag.WATCHDOG_HOLD for n in h.bank.nodes)
    assert np.all(h.bank.targets_kpa == 150.0)
    codes = {f.signals["error_code"] for f in h.frames("NODE_EMCY")}
    assert codes == {EmcyErrorCode.WATCHDOG_HOLD}
    _silence(h, w.safe_after_s - w.hold_after_s * 1.3)
    assert set(h.bank.states) == {NodeState.OPERATIONAL}
    assert np.all(np.abs(h.chamber.gauge_kpa - 150.0) < 3.0)  # held
    _silence(h, w.hold_after_s * 0.3)
    assert set(h.bank.states) == {NodeState.SAFE}
    assert all(n.flags & FaultFlag.WATCHDOG_SAFE for n in h.bank.nodes)
    assert np.all(h.bank.targets_kpa == w.safe_pressure_kpa)
    _silence(h, 0.1)  # the EMCY inhibit time (DBC, 500 ms) may delay the second EMCY
    assert {f.signals["error_code"] for f in h.frames("NODE_EMCY")} == {
        EmcyErrorCode.WATCHDOG_HOLD, EmcyErrorCode.WATCHDOG_SAFE}


def test_valid_target_clears_hold(operational, cfg):
    h = operational
    _silence(h, cfg.watchdog.hold_after_s * 1.5)
    assert all(n.flags & FaultFlag.WATCHDOG_HOLD for n in h.bank.nodes)
    h.run(0.05, targets=120.0)
    assert not any(n.flags & FaultFlag.WATCHDOG_HOLD for n in h.bank.nodes)
    assert np.all(h.bank.targets_kpa == 120.0)


def test_targets_do_not_leave_watchdog_safe(operational, cfg):
    h = operational
    _silence(h, cfg.watchdog.safe_after_s * 1.1)
    assert set(h.bank.states) == {NodeState.SAFE}
    h.run(0.5, targets=250.0)  # the host comes back but sends no NMT: SAFE stays
    assert set(h.bank.states) == {NodeState.SAFE}
    assert np.all(h.bank.targets_kpa == 0.0)
    h.nmt(NmtCommand.START)
    assert set(h.bank.states) == {NodeState.OPERATIONAL}
    assert not any(n.flags & FaultFlag.WATCHDOG_SAFE for n in h.bank.nodes)


def test_corrupted_targets_do_not_feed_the_watchdog(operational, cfg):
    h = operational
    steps = round(cfg.watchdog.safe_after_s * 1.2 / 0.005)
    for _ in range(steps):
        for frame in h.targets_tx.encode(np.full(24, 200.0)):
            frame.data[2] ^= 0x01  # a bit flip in a target: the CRC no longer matches
            h.bank.receive(frame)
        h.run(0.005, sync=True)
    assert set(h.bank.states) == {NodeState.SAFE}
    assert all(n.rx.rejected_by_reason()["crc"] == steps for n in h.bank.nodes)
    assert all(n.flags & FaultFlag.E2E_ERRORS for n in h.bank.nodes)


def test_watchdog_runs_on_each_nodes_own_clock(cfg, make_host):
    fast = cfg.with_overrides(clock={"drift_ppm_sigma": 1000.0})
    h = make_host(fast)
    h.run(0.06)
    h.nmt(NmtCommand.START)
    h.run(0.05, targets=50.0)
    _silence(h, cfg.watchdog.safe_after_s - 0.0013)
    rates = h.bank.hardware.clocks.rate
    states = np.array([s == NodeState.SAFE for s in h.bank.states])
    # Nodes with a fast crystal time out first: every SAFE node runs faster than every OPERATIONAL one.
    assert states.any() and not states.all()
    assert rates[states].min() > rates[~states].max()
