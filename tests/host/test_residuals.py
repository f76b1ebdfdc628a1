"""The residual monitor (host/residuals.py) on scripted measurements built from the model itself: an
exact static equilibrium is silent, a sensor offset on one node is found on its pair only, named by
its onset, and the kinds of fault the signature cannot tell apart are reported as such."""

from __future__ import annotations

import numpy as np
import pytest

from host.config import load_host_config
from host.model.arm import LEADING_MUSCLES, load_arm
from host.residuals import ResidualConfig, ResidualMonitor
from umarm_errors import ConfigError

DT = 1.0 / 150.0
ARM = load_arm("baseline")
Q = np.array([0.05, -0.08, 0.1, 0.03, -0.06, 0.02, 0.04, -0.1, 0.0, 0.07, -0.03, 0.05])
U = np.linspace(150e3, 250e3, 12)
P_TRUE = ARM.trailing_pressures(Q, U)  # a static equilibrium at Q: what the chambers hold
ALL = np.ones(24, bool)


def run(readings, commands=None, usable=ALL, cfg: ResidualConfig | None = None, q=Q):
    """Feed one measurement per cycle; returns (monitor, [(cycle, fault)])."""
    mon = ResidualMonitor(ARM, cfg or ResidualConfig(), DT)
    found = []
    prev = np.full(24, np.nan)
    for k, p in enumerate(readings):
        for f in mon.update(k * DT, q, p, prev, usable):
            found.append((k, f))
        prev = p if commands is None else commands[k]
    return mon, found


def biased(node: int, bias_kpa: float, onset: int = 30, n: int = 300, lag: int = 3):
    """Node ``node`` reads ``bias_kpa`` off from cycle ``onset``: its reading jumps away from its target,
    then (after ``lag`` cycles) the node has regulated the reading back onto the target -- the chamber
    holds target - bias, the host sees the target. Returns (readings, commands)."""
    k = node - 1
    readings, commands = [], []
    for c in range(n):
        p = P_TRUE.copy()
        cmd = P_TRUE.copy()
        if c >= onset:
            p[k] += bias_kpa * 1e3  # the reading the host gets; for the balance the chamber is P_TRUE
            if c >= onset + lag:
                cmd[k] = p[k]  # the node tracks its target on its own (wrong) reading
        readings.append(p)
        commands.append(cmd)
    return readings, commands


def test_an_exact_equilibrium_is_silent() -> None:
    mon, found = run([P_TRUE] * 300)
    assert found == []
    assert np.abs(mon.raw).max() < 1e-6  # the model predicts its own trailing pressures exactly
    assert mon.s_pos.max() == 0.0 and mon.s_neg.max() == 0.0


@pytest.mark.parametrize(("node", "bias", "reads"), [(3, -60.0, "low"), (3, 60.0, "high"), (12, 60.0, "high"),
                                                     (12, -60.0, "low")])
def test_a_bias_on_one_node_is_found_on_its_pair_and_names_it(node: int, bias: float, reads: str) -> None:
    readings, commands = biased(node, bias)
    mon, found = run(readings, commands)
    assert len(found) == 1
    k, f = found[0]
    assert f.pair == (node - 1) // 2
    assert f.suspect == node and f.kind == "sensor bias" and f.reads == reads
    assert f"VALVE_{node:02d} sensor bias: sensor reads {reads}" in f.cause
    # a 60 kPa step through the 30 ms filter: the allowance is crossed in 3 cycles, the decision follows
    assert 30 + 3 <= k <= 30 + 10
    # the sign of the residual: leading reads low or trailing reads high -> positive
    assert (f.residual_kpa > 0) == ((node % 2 == 1) == (bias < 0))
    assert mon.faulted.sum() == 1 and mon.faulted[f.pair]


def test_a_steady_tracking_offset_on_the_other_node_does_not_take_the_name() -> None:
    """Holding nodes sit about 10 kPa under their targets (the bench's +40 kPa case on node 3); node 3's
    step is named. Summing the tracking errors themselves over the onset window, node 4's steady
    offset outweighed node 3's regulated-away step and the pair was reported as "cannot tell"."""
    readings, commands = biased(3, 40.0, lag=4)
    for cmd in commands:
        cmd[2:4] += 10e3  # nodes 3 and 4 read 10 kPa under what they were sent, all along
    _mon, found = run(readings, commands)
    assert [(f.suspect, f.kind, f.reads) for _k, f in found] == [(3, "sensor bias", "high")]


def test_a_chamber_that_falls_away_from_its_target_and_stays_is_an_air_path_fault() -> None:
    """A leak larger than the valve can fill: node 10's reading (the truth) sinks under its unchanged
    target over ten cycles and stays there; no one-cycle step as a bias makes, not regulated away."""
    readings = []
    for c in range(300):
        p = P_TRUE.copy()
        p[9] -= 6e3 * min(10, max(0, c - 30))  # 60 kPa short after 10 cycles
        readings.append(p)
    _mon, found = run(readings, [P_TRUE] * 300)
    assert len(found) == 1
    _k, f = found[0]
    assert (f.pair, f.suspect, f.kind, f.reads) == (4, 10, "air path", "low")
    assert "VALVE_10 air path: its chamber stays below its target, the sensor agrees" in f.cause


def test_a_drift_is_reported_without_naming_one_node() -> None:
    """-5 kPa/s on node 3, the node tracking its reading all along: no onset step to tell which node."""
    readings = []
    for c in range(1500):
        p = P_TRUE.copy()
        p[2] += -5e3 * max(0.0, c - 30) * DT
        readings.append(p)
    _mon, found = run(readings)  # commands = readings: the node tracks them exactly
    assert len(found) == 1
    k, f = found[0]
    assert f.pair == 1 and f.kind == "sensor drift" and f.suspect is None
    assert "VALVE_03 reads low or VALVE_04 reads high, the balance cannot tell which" in f.cause
    t_alarm = (k - 30) * DT
    assert 4.0 < t_alarm < 5.0  # 20 kPa allowance reached at 4 s, then the CUSUM accumulates


def test_below_the_allowance_or_a_single_spike_is_no_fault() -> None:
    readings, commands = biased(3, -15.0, n=1500)
    _mon, found = run(readings, commands)
    assert found == []
    spike = [P_TRUE.copy() for _ in range(200)]
    spike[100] = P_TRUE.copy()
    spike[100][3] += 100e3  # one status frame 100 kPa off
    mon, found = run(spike)
    assert found == [] and mon.peak[1] > 10.0  # seen, filtered below the allowance, never accumulated


def test_a_pair_not_usable_is_not_judged_and_a_fault_is_reported_once() -> None:
    readings, commands = biased(3, -60.0)
    usable = ALL.copy()
    usable[3] = False  # the antagonist stale (lost): pair 1 cannot be checked
    mon, found = run(readings, commands, usable=usable)
    assert found == [] and mon.filtered[1] == 0.0
    readings = readings + readings  # the bias persists: still one finding
    _mon, found = run(readings, commands + commands)
    assert len(found) == 1


def test_a_larger_allowance_detects_later_or_not_at_all() -> None:
    readings, commands = biased(3, -60.0)
    _m, found = run(readings, commands, cfg=ResidualConfig(allowance_kpa=40.0))
    _m, base = run(readings, commands)
    assert found and base and found[0][0] > base[0][0]
    _m, none = run(readings, commands, cfg=ResidualConfig(allowance_kpa=70.0))
    assert none == []


def test_host_config_reads_the_residuals_table(tmp_path) -> None:
    d = load_host_config(None).residuals
    assert d.enabled and d.policy == "stop"  # on by default: the deployed host runs it
    f = tmp_path / "host.toml"
    f.write_text('[residuals]\npolicy = "isolate"\nallowance_kpa = 25.0\n', encoding="utf-8")
    c = load_host_config(f).residuals
    assert c.policy == "isolate" and c.allowance_kpa == 25.0 and c.enabled
    for bad, what in (('policy = "ignore"', "residuals.policy = 'ignore', expected one of 'stop', 'isolate'"),
                      ("allowance_kpa = 0.0", "residuals.allowance_kpa = 0.0, expected > 0"),
                      ("enabled = 1", "residuals.enabled = 1, expected true or false"),
                      ("threshold = 3", "unknown field 'residuals.threshold'")):
        f.write_text(f"[residuals]\n{bad}\n", encoding="utf-8")
        with pytest.raises(ConfigError) as exc:
            load_host_config(f)
        assert what in str(exc.value) and "\n" not in str(exc.value)


def test_predicted_pressures_are_the_models_torque_balance() -> None:
    mon = ResidualMonitor(ARM, ResidualConfig(), DT)
    p = P_TRUE.copy()
    p[LEADING_MUSCLES] += 10e3  # other leading pressures: the trailing ones follow the model
    np.testing.assert_allclose(mon.predicted(Q, p), ARM.trailing_pressures(Q, p[LEADING_MUSCLES]), atol=1e-3)
