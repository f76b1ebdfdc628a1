"""The balanced stop profile (host.stop_sequence): lost pairs held for the node's vent time, every pair's
pressure difference only shrinking, every target within the limits, all at the safe pressure at the end."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.stop_sequence import balanced_targets, pair_mask, ramp_scale, stop_duration_s

LO, HI = np.zeros(24), np.full(24, 400e3)


def test_pair_mask_marks_both_muscles_of_a_lost_node() -> None:
    lost = np.zeros(24, bool)
    lost[[4, 11]] = True  # node 05 (pair 2, "+") and node 12 (pair 5, "-")
    assert np.flatnonzero(pair_mask(lost)).tolist() == [4, 5, 10, 11]


def test_ramp_scale() -> None:
    assert ramp_scale(0.2, 0.5, 0.3) == 1.0
    assert ramp_scale(0.65, 0.5, 0.3) == pytest.approx(0.5)
    assert ramp_scale(0.9, 0.5, 0.3) == 0.0
    assert ramp_scale(0.49, 0.5, 0.0) == 1.0 and ramp_scale(0.5, 0.5, 0.0) == 0.0


def test_lost_pair_holds_for_the_vent_time_while_the_others_ramp() -> None:
    p_last = np.linspace(50e3, 300e3, 24)
    lost = pair_mask(np.eye(24, dtype=bool)[4])  # node 05 lost: pair 2 = muscles 4, 5
    safe = np.zeros(24)
    for t in (0.0, 0.1, 0.49):
        p = balanced_targets(p_last, safe, lost, t, 0.5, 0.3, LO, HI)
        np.testing.assert_array_equal(p[4:6], p_last[4:6])  # held: the lost muscle may still be full
    p = balanced_targets(p_last, safe, lost, 0.15, 0.5, 0.3, LO, HI)
    np.testing.assert_allclose(p[~lost], 0.5 * p_last[~lost])  # the others halfway down together
    p = balanced_targets(p_last, safe, lost, 0.65, 0.5, 0.3, LO, HI)
    np.testing.assert_allclose(p[4:6], 0.5 * p_last[4:6])
    assert not balanced_targets(p_last, safe, lost, stop_duration_s(True, 0.5, 0.3), 0.5, 0.3, LO, HI).any()
    assert stop_duration_s(False, 0.5, 0.3) == pytest.approx(0.3)


@settings(max_examples=200, deadline=None)
@given(
    p=st.lists(st.floats(0.0, 400e3), min_size=24, max_size=24),
    lost=st.lists(st.booleans(), min_size=24, max_size=24),
    safe_kpa=st.floats(0.0, 100.0),
    vent=st.floats(0.0, 1.0),
    ramp=st.floats(0.0, 1.0),
)
def test_no_pair_difference_grows_and_limits_hold(p, lost, safe_kpa, vent, ramp) -> None:
    lo, hi = np.full(24, 20e3), np.full(24, 350e3)  # tighter than p: the clip must hold them in
    pairs = pair_mask(np.asarray(lost))
    safe = np.full(24, safe_kpa * 1e3)
    prev = None
    for t in np.linspace(0.0, vent + ramp + 0.05, 40):
        x = balanced_targets(np.asarray(p), safe, pairs, float(t), vent, ramp, lo, hi)
        assert (x >= lo).all() and (x <= hi).all()
        diff = np.abs(x[0::2] - x[1::2])
        if prev is not None:
            assert (diff <= prev + 1e-6).all()
        prev = diff
    np.testing.assert_allclose(x, np.clip(safe, lo, hi))


def test_vent_time_is_a_host_config_parameter() -> None:
    from host.config import parse_host_config
    from umarm_errors import ConfigError

    assert parse_host_config({}, "t.toml").supervision.node_vent_s == 0.5  # the node's safe_after_s
    cfg = parse_host_config({"supervision": {"node_vent_s": 0.8, "stop_ramp_s": 0.0}}, "t.toml")
    assert (cfg.supervision.node_vent_s, cfg.supervision.stop_ramp_s) == (0.8, 0.0)
    with pytest.raises(ConfigError, match="node_vent_s"):
        parse_host_config({"supervision": {"node_vent_s": -1.0}}, "t.toml")
